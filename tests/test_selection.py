"""Selection glue: replay → four conditions → report, plots, grid table, layout."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from htssac import _knnmi, knnmi
from htssac.knnmi import selection as S
from htssac.knnmi.grid import grid_tag, parse_grid
from htssac.layout import HistoryLayout


def _knnmi_select():
    try:
        from htssac import knnmi
    except ImportError:
        return None
    return getattr(knnmi, "select", None)


def fake_select(X, r, names=None, episode=None, max_delay=10, thresholds=None, **_):
    """A stand-in for knnmi.select: |correlation|-based tables, decided by knnmi.decide."""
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
    tables = knnmi.SelectionTables(tuple(names), rel, cr, dm, red, names[ref])
    dec = knnmi.decide(tables, th)
    return knnmi.Selection(
        channel_names=names,
        history_lengths=dec.history_lengths,
        key_channels=dec.key_channels,
        dropped_channels=dec.dropped_channels,
        redundant_with=dec.redundant_with,
        reference=names[ref],
        thresholds=knnmi.threshold_values(th),
        threshold_mode="manual",
        relevance=rel,
        change_rate=cr,
        delay_mi=dm,
        redundancy=red,
        k=3,
        algorithm=1,
        max_delay=max_delay,
        n_samples=len(r),
    )


def reference_rule(names, relevance, change_rate, delay_mi, redundancy, reference, th, tiers=None):
    """docs/design.md's decision rule written out in plain Python: the tests' oracle (the
    package calls knnmi's one rule in Rust).  Returns per-channel lists like
    ``_knnmi.decide``.  Non-finite entries compare as numbers (NaN meets nothing); the
    redundancy visit goes by decreasing relevance, NaN last, ties in column order."""
    d = len(names)
    ref = list(names).index(reference)
    rel = [float(v) for v in relevance]
    relevant = [v >= th["theta_a"] for v in rel]
    related = [i == ref or float(change_rate[i]) > th["theta_b"] for i in range(d)]
    reaching = [
        [lag for lag in range(len(delay_mi)) if float(delay_mi[lag][i]) >= th["theta_c"]]
        for i in range(d)
    ]
    delayed = [bool(lags) for lags in reaching]
    order = sorted(
        range(d),
        key=lambda i: (not math.isnan(rel[i]), 0.0 if math.isnan(rel[i]) else rel[i]),
        reverse=True,  # stable: equal keys keep column order
    )
    kept, redundant_with = [], [None] * d
    for i in order:
        partner = next((j for j in kept if float(redundancy[i][j]) >= th["theta_d"]), None)
        if partner is None:
            kept.append(i)
        else:
            redundant_with[i] = partner
    lengths = []
    for i in range(d):
        length = 1 + max(reaching[i]) if reaching[i] else 1
        if tiers:
            length = min((t for t in tiers if t >= length), default=tiers[-1])
        lengths.append(0 if redundant_with[i] is not None else length)
    key = [
        redundant_with[i] is None and relevant[i] and related[i] and delayed[i] for i in range(d)
    ]
    return {
        "history_lengths": lengths,
        "key": key,
        "relevant": relevant,
        "related": related,
        "delayed": delayed,
        "redundant_with": redundant_with,
    }


def oracle(tables: knnmi.SelectionTables, th) -> knnmi.Decision:
    """:func:`reference_rule` on ``tables``, named like :func:`knnmi.decide`'s result."""
    names = list(tables.channel_names)
    raw = reference_rule(
        names,
        tables.relevance,
        tables.change_rate,
        tables.delay_mi,
        tables.redundancy,
        tables.reference,
        th,
        tables.tiers,
    )

    def having(flags):
        return [n for n, f in zip(names, flags, strict=True) if f]

    red = raw["redundant_with"]
    return knnmi.Decision(
        history_lengths=dict(zip(names, raw["history_lengths"], strict=True)),
        key_channels=having(raw["key"]),
        dropped_channels=having([w is not None for w in red]),
        relevant=having(raw["relevant"]),
        related=having(raw["related"]),
        delayed=having(raw["delayed"]),
        redundant_with={n: names[w] for n, w in zip(names, red, strict=True) if w is not None},
    )


def assert_rule_reproduces(selection_json: Path) -> None:
    """The written selection is its tables decided by knnmi.decide under its own thresholds,
    and the oracle decides them the same way."""
    sel = knnmi.Selection.from_json(selection_json)
    tables = knnmi.SelectionTables.from_selection(sel)
    dec = knnmi.decide(tables, sel.thresholds)
    assert dec.history_lengths == sel.history_lengths
    assert dec.key_channels == sel.key_channels
    assert dec.dropped_channels == sel.dropped_channels
    assert dec.redundant_with == sel.redundant_with
    assert oracle(tables, sel.thresholds) == dec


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
    tables = knnmi.SelectionTables(names, rel, cr, dm, red, "a")
    th = dict(theta_a=0.2, theta_b=0.1, theta_c=0.3, theta_d=0.8)
    dec = knnmi.decide(tables, th)
    assert dec.history_lengths == {"a": 3, "b": 1, "c": 5, "d": 0}
    assert dec.dropped_channels == ["d"]
    assert dec.redundant_with == {"d": "a"}
    assert dec.key_channels == ["a", "b"]  # c fails (a) and (b)
    assert dec.width == 9
    assert (dec.relevant, dec.related, dec.delayed) == (["a", "b", "d"], ["a", "b"], list(names))
    assert knnmi.apply_thresholds(tables, th) == dec.history_lengths
    assert oracle(tables, th) == dec  # the oracle gets the hand-computed answer too
    # a lower θ_c lengthens histories, a higher θ_d keeps d
    assert knnmi.decide(tables, {**th, "theta_c": 0.05}).history_lengths["b"] == 2
    assert knnmi.decide(tables, {**th, "theta_d": 0.95}).history_lengths["d"] == 2
    # tiers round lengths up (the last tier caps them)
    tiered = knnmi.SelectionTables(names, rel, cr, dm, red, "a", tiers=(1, 4))
    assert knnmi.decide(tiered, th).history_lengths == {"a": 4, "b": 1, "c": 4, "d": 0}
    assert oracle(tiered, th).history_lengths == {"a": 4, "b": 1, "c": 4, "d": 0}


TABLE_VALUES = st.one_of(
    st.sampled_from([0.0, -0.0, 0.1, 0.3, 0.5, 1.0, math.nan, math.inf, -math.inf]),
    st.floats(-2, 2),
)
THRESHOLD_VALUES = st.one_of(st.sampled_from([0.0, 0.1, 0.3, 0.5, 1.0]), st.floats(-1, 2))


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_decide_agrees_with_the_reference_rule(data) -> None:
    """Random tables (ties in relevance, NaN and ±inf entries) and thresholds: the
    extension's rule and the oracle give identical decisions."""
    d = data.draw(st.integers(1, 5), label="channels")
    lags = data.draw(st.integers(1, 4), label="delays")

    def table(shape):
        return data.draw(arrays(np.float64, shape, elements=TABLE_VALUES))

    rel, cr, dm, red = table((d,)), table((d,)), table((lags, d)), table((d, d))
    if data.draw(st.booleans()):
        np.fill_diagonal(red, np.nan)
    ref = data.draw(st.integers(0, d - 1), label="reference")
    th = {k: data.draw(THRESHOLD_VALUES, label=k) for k in knnmi.THRESHOLD_KEYS}
    tiers = data.draw(
        st.none() | st.lists(st.integers(1, 6), min_size=1, max_size=3, unique=True).map(sorted)
    )
    got = _knnmi.decide(rel, cr, dm, red, ref, tuple(th.values()), tiers)
    names = [f"c{i}" for i in range(d)]
    assert got == reference_rule(names, rel, cr, dm, red, names[ref], th, tiers)
    tables = knnmi.SelectionTables(
        tuple(names), rel, cr, dm, red, names[ref], None if tiers is None else tuple(tiers)
    )
    assert knnmi.decide(tables, th) == oracle(tables, th)


def test_parse_grid():
    g = parse_grid("theta_c=0.1,0.2;d=0.5")
    assert g == {"theta_c": [0.1, 0.2], "theta_d": [0.5]}
    with pytest.raises(ValueError):
        parse_grid("theta_x=1")
    with pytest.raises(ValueError):
        parse_grid("theta_c")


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
        knnmi.load_replay(tmp_path / "missing.npz")
    np.savez(tmp_path / "bad.npz", obs=np.zeros((20, 3)))
    with pytest.raises(ValueError, match="rew"):
        knnmi.load_replay(tmp_path / "bad.npz")


def test_a_selection_that_knnmi_refuses_leaves_no_folder(tmp_path):
    buf = synthetic_replay(tmp_path / "replay.npz")  # episodes of 200 steps
    out = tmp_path / "sel"
    with pytest.raises(ValueError, match="max_delay = 1000"):
        S.run_selection(buf, out, max_delay=1000, log=None)
    assert not out.exists()
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="afile is a file"):
        S.run_selection(buf, tmp_path / "afile" / "sel", log=None)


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
    assert "python_rule_agrees" not in summary
    assert_rule_reproduces(out / "selection.json")  # the rule, checked against the oracle
    # the lagged driver needs its past, the near-duplicate is dropped
    assert layout.history_lengths["lagged"] >= 4
    assert "dup" in layout.dropped_channels or "current" in layout.dropped_channels

    # grid rows: width = sum of the rule's lengths for that setting
    tables = knnmi.SelectionTables.from_mapping(sel_json)
    with (out / "threshold_grid.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    for row in rows:
        setting = {k: float(row[k]) for k in knnmi.THRESHOLD_KEYS}
        lengths = knnmi.apply_thresholds(tables, setting)
        assert int(row["width"]) == sum(lengths.values())
        # each setting's layout is written, ready to train (the paper's Table 6)
        grid_layout = HistoryLayout.from_json(out / "grid" / f"{grid_tag(setting)}.json")
        assert grid_layout.history_lengths == lengths and grid_layout.width == int(row["width"])
    assert len(list((out / "grid").glob("*.json"))) == 6
    assert grid_tag({"theta_a": 0.05, "theta_b": 0.0, "theta_c": 0.15, "theta_d": 1.0}) == (
        "a0.05-b0-c0.15-d1"
    )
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
    assert summary["mode"] == "auto" and set(summary["thresholds"]) == set(knnmi.THRESHOLD_KEYS)
    assert_rule_reproduces(tmp_path / "auto" / "selection.json")
    with (tmp_path / "auto" / "channels.csv").open() as fh:
        rows = {r["channel"]: r for r in csv.DictReader(fh)}
    assert "relevance_p" in rows["noise"]
    assert rows["noise"]["key"] == ""  # pure noise is not called key
