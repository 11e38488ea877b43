"""End to end on a CI budget: pipeline → evaluate → compare, artefacts and widths agree."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import pytest

from htssac import cli
from htssac.layout import HistoryLayout
from htssac.pipeline import STAGES, profile_settings, run_pipeline, settings_from_args

pytest.importorskip("torch")
pytest.importorskip("pybullet")

TINY_TRAIN = {
    "hidden_sizes": (16, 16),
    "batch_size": 32,
    "steps_per_epoch": 100,
    "start_steps": 100,
    "update_after": 100,
    "replay_size": 5000,
    "eval_steps": 20,
    "progress": False,
    "env_options.sensor_noise": True,  # on top of the recipe's options
}


def _select_fn():
    try:
        from htssac import knnmi

        return knnmi.select
    except ImportError:
        from test_selection import fake_select

        return fake_select


def _tiny(tmp_path):
    return replace(
        profile_settings("quick"),
        buffer_steps=300,
        hts_steps=200,
        eval_steps=20,
        max_delay=4,
        thresholds={"theta_a": 0.01, "theta_b": -1.0, "theta_c": 0.01, "theta_d": 1.0},
        train_overrides=dict(TINY_TRAIN),
    )


def test_profiles_and_overrides():
    q = profile_settings("quick")
    assert q.buffer_steps > 0 and q.terrains == ("flat", "slope", "stairs", "rough")
    s = settings_from_args(
        "quick", {"hts_steps": 10, "terrains": "flat", "seed": None}, ["gamma=0.999"]
    )
    assert s.hts_steps == 10 and s.terrains == ("flat",) and s.seed == 0
    assert s.train_overrides["gamma"] == "0.999"
    with pytest.raises(ValueError):
        profile_settings("huge")
    with pytest.raises(ValueError):
        settings_from_args("quick", {}, ["nokeyvalue"])


def test_the_help_describes_each_profile_from_its_table():
    from htssac.commands.pipeline import DESCRIPTION
    from htssac.pipeline import PROFILES, describe_profile

    assert describe_profile("paper") == (
        "'paper': --buffer-steps 10000 --eval-steps 1000 --eval-episodes 3 --gif; "
        "the recipe as it is"
    )
    assert "of the recipe: hidden_sizes = (64, 64)" in describe_profile("quick")
    for name in PROFILES:
        assert describe_profile(name) in DESCRIPTION


@pytest.mark.parametrize("profile", ["quick", "paper"])
def test_profiles_train_the_recipe_with_only_their_changes(profile, tmp_path):
    """Every run's config is the recipe `paper` with the profile's listed changes and what
    the stage fixes (steps, layout; algo, start steps, PPO's policy average), nothing else."""
    from htssac.pipeline import PROFILES, collect_config, run_config
    from htssac.training import TrainConfig

    recipe = TrainConfig.from_toml("paper")
    settings = profile_settings(profile)
    listed = PROFILES[profile].get("train_overrides", {})
    assert settings.train_overrides == listed and settings.config_path == "paper"

    def check(config, stage):
        # outside what the stage fixes, exactly the listed keys differ, by the listed values
        differing = {k for k in recipe.field_names() if getattr(config, k) != getattr(recipe, k)}
        assert differing - stage == set(listed) - stage
        for key in set(listed) - stage:
            assert getattr(config, key) == listed[key], key
        return config

    layout = tmp_path / "layout.json"
    hts = check(run_config(settings, "hts-sac", layout), {"total_steps", "layout"})
    assert hts.steps == (settings.hts_steps or recipe.steps)  # 'paper': the recipe's
    assert hts.layout == str(layout.resolve())
    assert hts.encoder == "grouped" and hts.policy_average == 0.999  # the recipe's
    sac = check(run_config(settings, "sac", layout), {"algo", "total_steps"})
    assert sac.algo == "sac" and sac.layout is None
    ppo = check(run_config(settings, "ppo", layout), {"algo", "total_steps", "policy_average"})
    assert ppo.validate().policy_average == 0.0
    collect = check(collect_config(settings), {"algo", "total_steps", "start_steps"})
    assert collect.validate().algo == "sac" and collect.save_replay
    assert collect.start_steps == collect.total_steps == settings.buffer_steps
    if profile == "paper":
        assert not listed  # the paper profile trains the recipe as it is


def test_recipe_and_encoder_options():
    """--config names another recipe; --encoder changes HTS-SAC's network only."""
    from htssac.pipeline import run_config

    flat = settings_from_args("quick", {"config_path": "flat-walking"})
    assert run_config(flat, "hts-sac", "l.json").policy_average == 0.0
    s = settings_from_args("quick", {"encoder": "flat"})
    assert run_config(s, "hts-sac", "l.json").encoder == "flat"
    assert run_config(s, "td-sac", "l.json").encoder == "grouped"


def test_end_to_end(tmp_path):
    run = tmp_path / "pipe"
    settings = _tiny(tmp_path)
    logs: list[str] = []
    manifest = run_pipeline(run, settings, select_fn=_select_fn(), log=logs.append)

    # every stage ran and left its marker; progress was printed per stage
    for i, name in enumerate(STAGES, 1):
        assert (run / "stages" / f"{name}.json").is_file()
        assert any(line.startswith(f"[{i}/5] {name}") for line in logs)
    # artefacts
    assert (run / "collect" / "replay.npz").is_file()
    for name in [
        "selection.json",
        "layout.json",
        "fig4.png",
        "delay_mi.png",
        "redundancy.png",
        "threshold_grid.md",
        "threshold_grid.csv",
        "summary.md",
    ]:
        assert (run / "selection" / name).is_file(), name
    hts = run / "hts-sac"
    for name in ["config.json", "metrics.csv", "status.json", "layout.json"]:
        assert (hts / name).is_file(), name
    for name in ["summary.csv", "summary.md", "episodes.csv", "speed_by_terrain.png"]:
        assert (hts / "eval" / name).is_file(), name
    for terrain in ("flat", "slope", "stairs", "rough"):
        assert (hts / "eval" / terrain / "contacts.png").is_file()
    for name in ["report.md", "report.html", "reward_curves.png", "speed_per_terrain.png"]:
        assert (run / "report" / name).is_file(), name
    assert (run / "pipeline.md").is_file()

    # widths agree: selection = layout = run layout = network input
    sel = json.loads((run / "selection" / "selection.json").read_text())
    layout = HistoryLayout.from_json(run / "selection" / "layout.json")
    w = manifest["widths"]
    assert w["consistent"] and w["network_input_width"] == layout.width
    assert layout.width == sum(sel["history_lengths"].values()) == w["selection_width"]
    assert HistoryLayout.from_json(hts / "layout.json") == layout
    cfg = json.loads((hts / "config.json").read_text())
    assert cfg["algo"] == "hts-sac" and cfg["total_steps"] == 200
    from htssac.training import load_policy

    pol = load_policy(hts)
    assert pol.layout.width == layout.width

    # a re-run skips every stage; other settings are refused
    logs.clear()
    run_pipeline(run, settings, select_fn=_select_fn(), log=logs.append)
    assert sum("skipped" in line for line in logs) == 5
    with pytest.raises(ValueError, match="other settings"):
        run_pipeline(run, replace(settings, hts_steps=300), select_fn=_select_fn(), log=None)

    # evaluate and compare through the command line
    assert (
        cli.main(
            [
                "evaluate",
                str(hts),
                "--terrains",
                "flat",
                "--steps",
                "15",
                "--out",
                str(tmp_path / "ev"),
            ]
        )
        == 0
    )
    assert (tmp_path / "ev" / "summary.csv").is_file()
    rep = tmp_path / "rep"
    assert cli.main(["compare", str(hts), str(run / "collect"), "--out", str(rep)]) == 0
    text = (rep / "report.md").read_text()
    assert "hts-sac" in text and "collect" in text
    with (rep / "runs.csv").open() as fh:
        assert {r["run"] for r in csv.DictReader(fh)} == {"hts-sac", "collect"}


def test_train_or_resume(tmp_path):
    from htssac.training.run_folder import train_or_resume

    calls = []

    def fake_train(config, run_dir, resume=False):
        calls.append((run_dir.name, resume))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text("{}")
        (run_dir / "status.json").write_text(json.dumps({"state": "finished"}))

    assert train_or_resume(None, tmp_path / "a", fake_train) == "trained"
    assert train_or_resume(None, tmp_path / "a", fake_train) == "skipped"
    # interrupted after a checkpoint: resumed
    b = tmp_path / "b"
    (b / "checkpoints").mkdir(parents=True)
    (b / "checkpoints" / "latest.pt").write_bytes(b"x")
    (b / "config.json").write_text("{}")
    (b / "status.json").write_text(json.dumps({"state": "running"}))
    assert train_or_resume(None, b, fake_train) == "resumed"
    # killed before the first checkpoint: cleared and trained afresh
    c = tmp_path / "c"
    c.mkdir()
    (c / "config.json").write_text("{}")
    (c / "junk").write_text("x")
    assert train_or_resume(None, c, fake_train) == "trained" and not (c / "junk").exists()
    assert calls == [("a", False), ("b", True), ("c", False)]


def test_pipeline_command_errors(tmp_path, capsys):
    assert cli.main(["pipeline", "--out", str(tmp_path / "p"), "--theta-a", "0.1"]) == 2
    assert "give all four thresholds" in capsys.readouterr().err
    assert cli.main(["pipeline", "--out", str(tmp_path / "p"), "--terrains", "moon"]) == 2
    assert cli.main(["pipeline", "--out", str(tmp_path / "p"), "--baselines", "sac,a2c"]) == 2
    assert "a2c" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()  # a refused start leaves no folder behind
    (tmp_path / "afile").write_text("x")
    assert cli.main(["pipeline", "--out", str(tmp_path / "afile" / "p")]) == 2
    assert "afile is a file" in capsys.readouterr().err
    # the select stage's settings are refused before the collect stage runs
    for bad, match in (
        (["--grid", "theta_c=nan"], "finite"),
        (["--max-delay", "-2"], "max_delay"),
        (["--permutations", "0", "--auto"], "permutations"),
        (["--auto", "--alpha", "2"], "alpha"),
    ):
        assert cli.main(["pipeline", "--out", str(tmp_path / "g"), *bad]) == 2
        assert match in capsys.readouterr().err
        assert not (tmp_path / "g" / "collect").exists()
    # a start refused before any work (here: a missing config file) does not bind the
    # folder to its settings; the corrected command gets the next, real error
    out = str(tmp_path / "q")
    assert cli.main(["pipeline", "--out", out, "--config", str(tmp_path / "no.toml")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["pipeline", "--out", out, "--config", str(tmp_path / "no2.toml")]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "other settings" not in err


def test_pipeline_with_baselines_fake_training(tmp_path):
    """Baselines train with the same budget and land in the report (training faked)."""
    import numpy as np

    from htssac.channels import CHANNEL_NAMES

    calls = []

    def fake_train(config, run_dir, resume=False):
        calls.append((config.algo, config.total_steps, run_dir.name))
        run_dir.mkdir(parents=True, exist_ok=True)
        config.to_json(run_dir / "config.json")
        if config.layout:
            layout = HistoryLayout.from_json(config.layout)
        else:
            layout = HistoryLayout.uniform(CHANNEL_NAMES, 10 if config.algo == "td-sac" else 1)
        layout.to_json(run_dir / "layout.json")
        rng = np.random.default_rng(0)
        n = config.total_steps
        obs = rng.normal(size=(n, len(CHANNEL_NAMES)))
        np.savez(
            run_dir / "replay.npz",
            obs=obs,
            act=np.zeros((n, 12)),
            rew=obs[:, 0] + 0.1 * rng.normal(size=n),
            next_obs=obs,
            terminated=np.zeros(n, bool),
            truncated=np.zeros(n, bool),
            episode=np.repeat(np.arange(2), n // 2),
            channel_names=np.array(CHANNEL_NAMES),
        )
        (run_dir / "metrics.csv").write_text("epoch,step,eval_return\n1,50,1.0\n2,100,2.0\n")
        (run_dir / "status.json").write_text(
            json.dumps({"state": "finished", "step": n, "total_steps": n})
        )

    class Still:
        def __init__(self, run_dir):
            self.layout = HistoryLayout.from_json(run_dir / "layout.json")
            self.algo = json.loads((run_dir / "config.json").read_text())["algo"]
            self.env_kwargs = {"sensor_noise": False}

        def __call__(self, obs):
            return np.zeros(12, np.float32)

    settings = replace(
        _tiny(tmp_path),
        baselines=("sac", "td-sac"),
        terrains=("flat",),
        eval_steps=10,
        buffer_steps=200,
    )
    manifest = run_pipeline(
        tmp_path / "p",
        settings,
        train_fn=fake_train,
        select_fn=_select_fn(),
        policy_loader=Still,
        log=None,
    )
    assert [c[0] for c in calls] == ["sac", "hts-sac", "sac", "td-sac"]
    assert calls[0][1] == 200 and all(c[1] == 200 for c in calls[1:])
    assert manifest["widths"]["consistent"]
    md = (tmp_path / "p" / "report" / "report.md").read_text()
    for name in ("HTS-SAC", "SAC", "TD-SAC"):
        assert f"| {name} |" in md
