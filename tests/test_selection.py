"""Selection glue: replay → four conditions → report, plots, grid table, layout."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from htssac import selection as S
from htssac.layout import HistoryLayout


def _knnmi_select():
    try:
        from htssac import knnmi
    except ImportError:
        return None
    return getattr(knnmi, "select", None)


def fake_select(X, r, names=None, episode=None, max_delay=10, thresholds=None, **_):
    """A stand-in for knnmi.select: |correlation|-based tables + the Python rule."""
    X = np.asarray(X, float)
    r = np.asarray(r, float)
    d = X.shape[1]
    names = list(names or [f"x{i}" for i in range(d)])

    def dep(a, b):
        if a.std() == 0 or b.std() == 0:
            return 0.0
        c = np.corrcoef(a, b)[0, 1]
        return float(-0.5 * np.log(max(1 - c * c, 1e-12)))

    rel = np.array([dep(X[:, i], r) for i in range(d)])
    ref = int(np.argmax(rel))
    cr = np.array([0.0 if j == ref else 0.5 * rel[j] - 0.01 for j in range(d)])
    dm = np.zeros((max_delay + 1, d))
    for lag in range(max_delay + 1):
        ok = (
            np.ones(len(r) - lag, bool)
            if episode is None
            else episode[lag:] == episode[: len(r) - lag]
        )
        for i in range(d):
            dm[lag, i] = dep(X[: len(r) - lag, i][ok], r[lag:][ok])
    red = np.array([[dep(X[:, i], X[:, j]) for j in range(d)] for i in range(d)])
    th = dict(thresholds or dict(theta_a=0.1, theta_b=0.0, theta_c=0.1, theta_d=1.0))
    tables = S.SelectionTables(tuple(names), rel, cr, dm, red, names[ref])
    dec = S.decide(tables, th)
    return SimpleNamespace(
        channel_names=names,
        history_lengths=dec.history_lengths,
        key_channels=dec.key_channels,
        dropped_channels=dec.dropped_channels,
        reference=names[ref],
        relevance=rel,
        change_rate=cr,
        delay_mi=dm,
        redundancy=red,
        thresholds=th,
    )


def synthetic_replay(path: Path, n: int = 800, seed: int = 0) -> Path:
    """Reward depends on a lagged channel, a current channel; one duplicate, one noise."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=n)  # lag-3 driver
    b = rng.normal(size=n)  # current driver
    noise = rng.normal(size=n)
    dup = b + 0.01 * rng.normal(size=n)
    contact = (rng.random(n) > 0.5).astype(float)
    rew = 0.8 * b + np.concatenate([np.zeros(3), a[:-3]]) + 0.1 * rng.normal(size=n)
    obs = np.stack([a, b, noise, dup, contact], axis=1)
    episode = np.repeat(np.arange(4), n // 4)
    names = np.array(["lagged", "current", "noise", "dup", "contact"])
    np.savez(
        path,
        obs=obs,
        act=np.zeros((n, 2)),
        rew=rew,
        next_obs=obs,
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
        episode=episode,
        channel_names=names,
    )
    return path


@pytest.fixture
def select_fn():
    return _knnmi_select() or fake_select


def test_decide_rule_by_hand():
    names = ("a", "b", "c", "d")
    rel = np.array([0.5, 0.4, 0.05, 0.3])
    cr = np.array([0.0, 0.2, -0.1, 0.05])
    dm = np.zeros((6, 4))
    dm[:, 0] = [0.5, 0.4, 0.35, 0.1, 0.0, 0.0]  # L = 3
    dm[:, 1] = [0.4, 0.1, 0.0, 0.0, 0.0, 0.0]  # L = 1
    dm[:, 2] = [0.01, 0.0, 0.0, 0.0, 0.32, 0.0]  # past only: L = 5
    dm[:, 3] = [0.3, 0.3, 0.0, 0.0, 0.0, 0.0]  # redundant with a
    red = np.full((4, 4), 0.1)
    red[0, 3] = red[3, 0] = 0.9
    tables = S.SelectionTables(names, rel, cr, dm, red, "a")
    th = dict(theta_a=0.2, theta_b=0.1, theta_c=0.3, theta_d=0.8)
    dec = S.decide(tables, th)
    assert dec.history_lengths == {"a": 3, "b": 1, "c": 5, "d": 0}
    assert dec.dropped_channels == ["d"]
    assert dec.redundant_with == {"d": "a"}
    assert dec.key_channels == ["a", "b"]  # c fails (a) and (b)
    assert dec.width == 9
    assert S.apply_thresholds(tables, th) == dec.history_lengths
    # a lower θ_c lengthens histories, a higher θ_d keeps d
    assert S.decide(tables, {**th, "theta_c": 0.05}).history_lengths["b"] == 2
    assert S.decide(tables, {**th, "theta_d": 0.95}).history_lengths["d"] == 2
    # tiers round lengths up (the last tier caps them)
    tiered = S.SelectionTables(names, rel, cr, dm, red, "a", tiers=(1, 4))
    assert S.decide(tiered, th).history_lengths == {"a": 4, "b": 1, "c": 4, "d": 0}


def test_parse_grid():
    g = S.parse_grid("theta_c=0.1,0.2;d=0.5")
    assert g == {"theta_c": [0.1, 0.2], "theta_d": [0.5]}
    with pytest.raises(ValueError):
        S.parse_grid("theta_x=1")
    with pytest.raises(ValueError):
        S.parse_grid("theta_c")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"grid": "theta_c=nan"}, "finite"),
        ({"grid": "theta_d=0.5,inf"}, "finite"),
        ({"grid": {"theta_c": []}}, "no values"),
        ({"grid": "theta_c=0.1,x"}, "must be numbers"),
        ({"grid": {"theta_c": "0.1"}}, "must be numbers"),
        ({"grid": {"theta_q": [1]}}, "unknown threshold"),
        ({"grid": 5}, "grid must be"),
        ({"thresholds": {"theta_a": float("nan")}}, "finite"),
        ({"thresholds": {"theta_z": 1.0}}, "unknown threshold"),
        ({"thresholds": "auto", "alpha": 1.0}, "alpha"),
        ({"max_delay": -1}, "max_delay"),
        ({"max_delay": 2.5}, "max_delay"),
        ({"permutations": 0}, "permutations"),
        ({"seed": -3}, "seed"),
    ],
)
def test_bad_selection_settings_are_refused_before_any_work(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        S.check_selection_args(**kwargs)
    # run_selection refuses them before reading the buffer or creating the folder
    out = tmp_path / "sel"
    with pytest.raises(ValueError, match=match):
        S.run_selection(tmp_path / "missing.npz", out, **kwargs)
    assert not out.exists()


def test_load_replay_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        S.load_replay(tmp_path / "missing.npz")
    np.savez(tmp_path / "bad.npz", obs=np.zeros((20, 3)))
    with pytest.raises(ValueError, match="rew"):
        S.load_replay(tmp_path / "bad.npz")


def test_run_selection_report(tmp_path, select_fn):
    buf = synthetic_replay(tmp_path / "replay.npz")
    out = tmp_path / "sel"
    th = dict(theta_a=0.05, theta_b=-1.0, theta_c=0.05, theta_d=1.5)
    summary = S.run_selection(
        buf,
        out,
        thresholds=th,
        grid="theta_c=0.02,0.05,0.2;theta_d=0.5,1.5",
        max_delay=5,
        select_fn=select_fn,
        log=None,
    )
    for name in [
        "selection.json",
        "layout.json",
        "relevance.png",
        "change_rate.png",
        "redundancy.png",
        "fig4.png",
        "delay_mi.png",
        "channels.csv",
        "channels.md",
        "threshold_grid.csv",
        "threshold_grid.md",
        "summary.md",
        "summary.json",
    ]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for png in ("fig4.png", "delay_mi.png", "redundancy.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    layout = HistoryLayout.from_json(out / "layout.json")
    sel_json = json.loads((out / "selection.json").read_text())
    assert layout == HistoryLayout.from_json(out / "selection.json")
    assert layout.width == sum(sel_json["history_lengths"].values()) == summary["width"]
    assert summary["python_rule_agrees"]  # the Python rule reproduces the selection
    # the lagged driver needs its past, the near-duplicate is dropped
    assert layout.history_lengths["lagged"] >= 4
    assert "dup" in layout.dropped_channels or "current" in layout.dropped_channels

    # grid rows: width = sum of the rule's lengths for that setting
    tables = S.SelectionTables.from_mapping(sel_json)
    with (out / "threshold_grid.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    for row in rows:
        setting = {k: float(row[k]) for k in S.THRESHOLD_KEYS}
        lengths = S.apply_thresholds(tables, setting)
        assert int(row["width"]) == sum(lengths.values())
    widths = {(float(r["theta_c"]), float(r["theta_d"])): int(r["width"]) for r in rows}
    assert widths[(0.02, 1.5)] >= widths[(0.2, 1.5)]  # lower θ_c, longer histories
    assert widths[(0.05, 0.5)] <= widths[(0.05, 1.5)]  # lower θ_d, more dropped
    assert "Table 6" in (out / "threshold_grid.md").read_text()


def test_select_command(tmp_path, monkeypatch, select_fn):
    from htssac import cli

    monkeypatch.setattr(S, "_default_select", lambda: select_fn, raising=False)
    buf = synthetic_replay(tmp_path / "replay.npz", n=400)
    out = tmp_path / "cmd"
    rc = cli.main(
        [
            "select",
            str(buf),
            "--theta-a",
            "0.05",
            "--theta-b",
            "-1",
            "--theta-c",
            "0.05",
            "--theta-d",
            "1.5",
            "--max-delay",
            "4",
            "--grid",
            "theta_c=0.05,0.2",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    assert (out / "layout.json").is_file() and (out / "threshold_grid.md").is_file()
    assert cli.main(["select", str(tmp_path / "nope.npz"), "--out", str(out)]) == 2


def test_auto_thresholds_report_p_values(tmp_path):
    select = _knnmi_select()
    if select is None:
        pytest.skip("needs the knnmi extension")
    buf = synthetic_replay(tmp_path / "replay.npz", n=400)
    summary = S.run_selection(
        buf, tmp_path / "auto", thresholds="auto", permutations=19, max_delay=4, log=None
    )
    assert summary["mode"] == "auto" and set(summary["thresholds"]) == set(S.THRESHOLD_KEYS)
    assert summary["python_rule_agrees"]
    with (tmp_path / "auto" / "channels.csv").open() as fh:
        rows = {r["channel"]: r for r in csv.DictReader(fh)}
    assert "relevance_p" in rows["noise"]
    assert rows["noise"]["key"] == ""  # pure noise is not called key
