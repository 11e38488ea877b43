"""A stored run keeps the actor it was evaluated with, and its evaluation runs again."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("pybullet")

from htssac.cli import main  # noqa: E402
from htssac.evaluation import (  # noqa: E402
    check_terrain_params,
    default_env_factory,
    evaluate_policy,
    evaluate_run,
    harder_terrain_params,
)
from htssac.experiments.store import ResultsStore  # noqa: E402
from htssac.rollout import rollout  # noqa: E402
from htssac.training import TrainConfig, load_policy, train  # noqa: E402


@pytest.fixture(scope="module")
def stored_run(tmp_path_factory):
    """A tiny Laikago SAC run, evaluated on two terrains, then kept in a results store
    and its run folder (with the checkpoints) removed, as a fresh clone has it."""
    root = tmp_path_factory.mktemp("recheck")
    run = root / "run"
    config = TrainConfig(
        env_id="htssac/Laikago-v0",
        terrain="curriculum",
        env_options={"episode_steps": 60, "curriculum": {"levels": 2}},
        total_steps=200,
        steps_per_epoch=100,
        start_steps=100,
        update_after=100,
        update_every=50,
        batch_size=16,
        hidden_sizes=(16, 16),
        eval_episodes=0,
        save_replay=False,
        progress=False,
    )
    train(config, run)
    evaluate_run(run, terrains="flat,rough", steps=40, episodes=2, log=None)
    stored = ResultsStore(root / "store").publish("sac-curriculum-s0", run)
    shutil.rmtree(run)
    return stored


def test_a_stored_run_keeps_its_actor_and_provenance(stored_run):
    assert (stored_run / "eval" / "policy.pt").is_file()
    assert not (stored_run / "checkpoints").exists()
    policy = load_policy(stored_run, checkpoint="stored")
    assert policy.checkpoint == "latest" and policy.step == 200  # what the evaluation ran
    meta = json.loads((stored_run / "eval" / "eval.json").read_text())
    prov = meta["provenance"]
    assert prov["machine"]["logical_cpus"] >= 1 and "command" in prov and "utc" in prov
    assert prov["source"] is None or len(prov["source"]["commit"]) == 40


def test_recheck_reproduces_a_stored_evaluation(stored_run, tmp_path, capsys):
    assert main(["evaluate", str(stored_run), "--recheck", "--out", str(tmp_path / "re")]) == 0
    assert "is reproduced" in capsys.readouterr().out
    with (
        open(tmp_path / "re" / "episodes.csv") as a,
        open(stored_run / "eval" / "episodes.csv") as b,
    ):
        assert list(csv.DictReader(a)) == list(csv.DictReader(b))
    # without --recheck a stored run (no checkpoints/) is evaluated from its stored actor
    assert main(["evaluate", str(stored_run), "--terrains", "flat", "--steps", "10",
                 "--out", str(tmp_path / "again")]) == 0  # fmt: skip


def test_recheck_names_a_number_that_differs(stored_run, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(stored_run, copy)
    meta_path = copy / "eval" / "eval.json"
    meta = json.loads(meta_path.read_text())
    meta["summary"][1]["speed_mean"] += 0.01
    meta_path.write_text(json.dumps(meta))
    assert main(["evaluate", str(copy), "--recheck"]) == 1
    out = capsys.readouterr().out
    assert "1 number(s) differ" in out and "rough speed_mean: stored" in out


@pytest.mark.parametrize("damage", ["policy", "eval"])
def test_a_damaged_stored_file_is_one_line(stored_run, tmp_path, capsys, damage):
    copy = tmp_path / "copy"
    shutil.copytree(stored_run, copy)
    name = {"policy": "policy.pt", "eval": "eval.json"}[damage]
    target = copy / "eval" / name
    target.write_bytes(target.read_bytes()[:50])
    assert main(["evaluate", str(copy), "--recheck"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and name in err


def test_harder_evaluation_sizes_the_terrains_and_rechecks(stored_run, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(stored_run, copy)
    normal = (copy / "eval" / "eval.json").read_bytes()
    args = ["evaluate", str(copy), "--terrains", "slope,rough", "--steps", "30", "--harder"]
    assert main(args) == 0
    harder = json.loads((copy / "eval-harder" / "eval.json").read_text())
    assert harder["terrain_params"] == harder_terrain_params()
    assert harder["terrain_params"]["slope"] == {"slope_deg": 15.0}
    assert "slope_deg = 15.0" in (copy / "eval-harder" / "summary.md").read_text()
    assert (copy / "eval" / "eval.json").read_bytes() == normal  # the evaluation stays
    capsys.readouterr()
    assert main(["evaluate", str(copy), "--recheck", "--harder"]) == 0
    assert "(eval-harder/) is reproduced" in capsys.readouterr().out
    kept = ResultsStore(tmp_path / "store").publish("harder", copy)  # a store keeps it too
    assert (kept / "eval-harder" / "policy.pt").is_file()
    assert (kept / "eval-harder" / "slope" / "trace_ep0.npz").is_file()


def test_the_harder_sizes_reach_the_environment(stored_run):
    policy = load_policy(stored_run, checkpoint="stored")
    make = default_env_factory(policy, 10, terrain_params=harder_terrain_params())
    for terrain, params in [("slope", {"slope_deg": 15.0}), ("flat", {})]:
        env = make(terrain, False)
        try:
            assert dict(env.unwrapped.options.terrain_params) == params
        finally:
            env.close()


@pytest.mark.parametrize(
    ("params", "match"),
    [({"mud": {"depth": 1}}, "unknown terrain.*mud"), ({"slope": 15}, "slope"), ([1], "table")],
)
def test_bad_terrain_params_are_a_readable_error(params, match):
    with pytest.raises(ValueError, match=match):
        check_terrain_params(params)


def test_terrain_params_and_an_own_env_factory_are_refused(stored_run, tmp_path):
    policy = load_policy(stored_run, checkpoint="stored")
    with pytest.raises(ValueError, match="env_factory"):
        evaluate_policy(
            policy, tmp_path, env_factory=lambda t, r: None, terrain_params={"slope": {}}
        )


def test_render_animates_a_stored_run_across_terrains(stored_run, tmp_path, capsys):
    import imageio.v2 as imageio

    out = tmp_path / "crossing.gif"
    args = ["render", str(stored_run), "--terrains", "flat,stairs", "--steps", "20"]
    assert main([*args, "--every", "5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "render flat:" in printed and "render stairs:" in printed
    frames = imageio.mimread(out)
    assert len(frames) == 2 * (20 // 5 + 1)  # each terrain from its start, every 5th step
    assert frames[0].shape[:2] == (240, 320)
    assert frames[0][:16].mean() < frames[0][16:].mean()  # the caption's dark band
    assert main([*args, "--out", str(tmp_path / "crossing.png")]) == 2
    assert ".gif or .mp4" in capsys.readouterr().err


ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "experiments" / "terrain-curriculum" / "runs" / "sac-curriculum-s0"


def test_a_foot_on_a_step_edge_is_seen_on_the_stairs_only():
    """The committed HTS-SAC policy that crosses both stair waves: on the stairs its feet
    touch risers or step noses now and then, on flat ground never."""
    policy = load_policy(COMMITTED.with_name("hts-sac-curriculum-s0"), checkpoint="stored")
    make = default_env_factory(policy, 400)
    shares = {}
    for terrain in ("flat", "stairs"):
        env = make(terrain, False)
        try:
            shares[terrain] = rollout(env, policy, 400, terrain, 0, 0).metrics()
        finally:
            env.close()
    assert shares["flat"]["edge_contact_share"] == 0.0
    assert shares["stairs"]["edge_contact_share"] > 0.0


def test_a_committed_run_reevaluates_to_its_stored_numbers(tmp_path):
    """A run of the results store, as a fresh clone has it: its stored actor's first
    evaluation run on each terrain gives the stored numbers again (the whole evaluation,
    10 runs per terrain, is `htssac evaluate RUN --recheck`)."""
    stored = json.loads((COMMITTED / "eval" / "eval.json").read_text())
    result = evaluate_run(
        COMMITTED,
        terrains=stored["terrains"],
        steps=stored["steps"],
        episodes=1,
        seed=stored["seed"],
        out_dir=tmp_path / "again",
        log=None,
        checkpoint="stored",
    )
    first = {r["terrain"]: r for r in stored["episodes_detail"] if r["episode"] == 0}
    for row in result["episodes_detail"]:
        old = first[row["terrain"]]
        for key in ("distance", "steps_survived", "fell", "yaw_mse", "energy", "return"):
            assert row[key] == pytest.approx(old[key], rel=1e-6), (row["terrain"], key)
