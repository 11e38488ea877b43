"""htssac.knnmi through Python: accuracy, agreement with scikit-learn, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from htssac import HistoryLayout, _knnmi, knnmi


def gaussian_pair(n: int, rho: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n)
    y = rho * x + np.sqrt(1 - rho**2) * rng.normal(size=n)
    return x, y


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
@pytest.mark.parametrize("algorithm", [1, 2])
def test_gaussian_closed_form(rho: float, algorithm: int) -> None:
    x, y = gaussian_pair(10_000, rho, 1)
    truth = -0.5 * np.log(1 - rho**2)
    assert abs(knnmi.mutual_info(x, y, algorithm=algorithm) - truth) < 0.03


def test_two_by_two_gaussian() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(10_000, 2))
    y = np.column_stack([0.5 * x[:, 0], 0.7 * x[:, 1]]) + rng.normal(size=(10_000, 2)) * [
        np.sqrt(0.75),
        np.sqrt(0.51),
    ]
    truth = -0.5 * np.log(0.75) - 0.5 * np.log(0.51)
    assert abs(knnmi.mutual_info(x, y) - truth) < 0.03


def test_agrees_with_scikit_learn() -> None:
    sklearn = pytest.importorskip("sklearn.feature_selection")
    rng = np.random.default_rng(3)
    n = 5000
    for f in (lambda x: x, np.sin, lambda x: x**2):
        x = rng.normal(size=n)
        y = f(x) + 0.5 * rng.normal(size=n)
        ref = sklearn.mutual_info_regression(x[:, None], y, n_neighbors=3, random_state=0)[0]
        ours = knnmi.mutual_info(x, y, k=3)
        assert abs(ours - ref) < 0.02, (ours, ref)


def test_dtypes_and_memory_order_give_the_same_value() -> None:
    x, y = gaussian_pair(2000, 0.6, 4)
    base = knnmi.mutual_info(x, y)
    xf = np.asfortranarray(np.column_stack([x, x]))[:, :1]
    assert knnmi.mutual_info(xf, y) == base
    assert knnmi.mutual_info(x[::-1][::-1], y.tolist()) == base
    assert abs(knnmi.mutual_info(x.astype(np.float32), y.astype(np.float32)) - base) < 1e-3


def test_conditions_shapes_and_values() -> None:
    rng = np.random.default_rng(5)
    n = 3000
    X = rng.normal(size=(n, 4))
    r = X[:, 0] + 0.3 * rng.normal(size=n)
    rel = knnmi.relevance(X, r)
    assert rel.shape == (4,) and rel.argmax() == 0 and abs(rel[1]) < 0.05
    cr = knnmi.change_rate(X, r)
    assert cr.shape == (4,) and cr[0] == 0.0
    D = knnmi.delay_mi(X, r, 3, episode=np.repeat(np.arange(3), n // 3))
    assert D.shape == (4, 4)
    assert np.allclose(D[0], rel)
    R = knnmi.redundancy(X)
    assert R.shape == (4, 4) and np.allclose(R, R.T, equal_nan=True)
    assert np.all(np.isnan(np.diag(R)))


def test_delay_curve_peaks_at_planted_lag() -> None:
    rng = np.random.default_rng(6)
    n, lag = 6000, 3
    x = rng.normal(size=n)
    r = np.roll(x, lag) + 0.5 * rng.normal(size=n)
    ep = np.repeat(np.arange(4), n // 4)
    D = knnmi.delay_mi(x, r, 6, episode=ep)
    assert int(np.argmax(D[:, 0])) == lag


def test_select_layout_and_json_roundtrip(tmp_path) -> None:
    rng = np.random.default_rng(7)
    n = 4000
    x0 = rng.normal(size=n)
    lagged = rng.normal(size=n)
    X = np.column_stack([x0, x0 + 0.01 * rng.normal(size=n), rng.normal(size=n), lagged])
    r = x0 + np.roll(lagged, 2) + 0.2 * rng.normal(size=n)
    ep = np.repeat(np.arange(4), n // 4)
    names = ["signal", "copy", "noise", "past"]
    sel = knnmi.select(X, r, names=names, episode=ep, max_delay=4, thresholds={"theta_c": 0.1})
    assert sel.history_lengths["copy"] == 0 and sel.redundant_with["copy"] == "signal"
    assert sel.history_lengths["past"] >= 3  # matters only through its past
    assert sel.history_lengths["noise"] == 1
    assert "signal" in sel.key_channels and "noise" not in sel.key_channels
    path = tmp_path / "sel.json"
    sel.to_json(path)
    back = knnmi.Selection.from_json(path)
    assert back.history_lengths == sel.history_lengths
    assert np.allclose(back.redundancy, sel.redundancy, equal_nan=True)
    layout = HistoryLayout.from_json(path)
    assert layout.width == sel.width == sum(sel.history_lengths.values())
    assert json.loads(path.read_text())["format"] == "htssac.selection/1"
    assert "width" in sel.summary()


def test_auto_thresholds_give_noise_no_history() -> None:
    rng = np.random.default_rng(8)
    n = 2000
    X = rng.normal(size=(n, 5))
    r = X[:, 0] + 0.5 * rng.normal(size=n)
    ep = np.repeat(np.arange(4), n // 4)
    sel = knnmi.select(
        X, r, episode=ep, max_delay=3, thresholds="auto", permutations=40, alpha=0.05
    )
    assert sel.threshold_mode == "auto" and sel.relevance_p is not None
    assert sel.key_channels == ["x0"]
    for name in ["x1", "x2", "x3", "x4"]:
        assert sel.history_lengths[name] == 1
    # the same seed gives the same thresholds
    again = knnmi.select(X, r, episode=ep, max_delay=3, thresholds="auto", permutations=40)
    assert again.thresholds == sel.thresholds


def test_permutation_test() -> None:
    x, y = gaussian_pair(1500, 0.5, 9)
    res = knnmi.permutation_test(x, y, permutations=30, seed=1)
    assert res.p_value == pytest.approx(1 / 31)
    noise = np.random.default_rng(10).normal(size=1500)
    res0 = knnmi.permutation_test(x, noise, permutations=30, seed=1, block_length=10)
    assert res0.p_value > 0.05 and len(res0.null) == 30 and 0.95 in res0.null_quantiles


def test_conditional_mutual_info() -> None:
    rng = np.random.default_rng(11)
    n = 4000
    x = rng.normal(size=n)
    z = x + 0.5 * rng.normal(size=n)
    y = z + 0.5 * rng.normal(size=n)
    assert abs(knnmi.conditional_mutual_info(x, y, z)) < 0.03
    assert knnmi.mutual_info(x, y) > 0.3


BAD_CALLS = [
    ("NaN", lambda: knnmi.mutual_info([1.0, np.nan, 3, 4, 5], [1.0, 2, 3, 4, 5])),
    ("non-finite", lambda: knnmi.mutual_info([1.0, np.inf, 3, 4, 5], [1.0, 2, 3, 4, 5])),
    ("N <= k", lambda: knnmi.mutual_info([1.0, 2, 3], [1.0, 2, 3], k=3)),
    ("k = 0", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), k=0)),
    ("rows", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(11.0))),
    ("empty", lambda: knnmi.mutual_info([], [])),
    ("3-D", lambda: knnmi.mutual_info(np.zeros((4, 2, 2)), np.zeros(4))),
    ("strings", lambda: knnmi.mutual_info(["a", "b"], [1, 2])),
    ("algorithm", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), algorithm=3)),
    (
        "max_delay",
        lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 10, episode=[0] * 10 + [1] * 10),
    ),
    ("max_delay", lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 20)),
    ("episode", lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 2, episode=[0, 1])),
    ("names", lambda: knnmi.select(np.zeros((50, 2)), np.arange(50.0), names=["a"], max_delay=1)),
    (
        "dup names",
        lambda: knnmi.select(np.random.rand(50, 2), np.arange(50.0), names=["a", "a"], max_delay=1),
    ),
    (
        "threshold",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds={"theta_x": 1}
        ),
    ),
    (
        "threshold",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds={"theta_a": np.nan}
        ),
    ),
    (
        "threshold",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds="manual"
        ),
    ),
    (
        "alpha",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds="auto", alpha=1.5
        ),
    ),
    (
        "permutations",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds="auto", permutations=5
        ),
    ),
    ("threads", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), threads=0)),
    ("threads", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), threads=1.5)),
    ("threads", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), threads=2**70)),
    ("k", lambda: knnmi.mutual_info(np.arange(10.0), np.arange(10.0), k=True)),
    ("max_delay", lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 2.5)),
    ("max_delay", lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 2**64)),
    ("seed", lambda: knnmi.permutation_test(np.arange(20.0), np.arange(20.0), seed=2**64)),
    ("seed", lambda: knnmi.permutation_test(np.arange(20.0), np.arange(20.0), seed=-1)),
    (
        "permutations",
        lambda: knnmi.permutation_test(np.arange(20.0), np.arange(20.0), permutations="9"),
    ),
    ("block", lambda: knnmi.permutation_test(np.arange(20.0), np.arange(20.0), block_length=2**80)),
    (
        "tiers",
        lambda: knnmi.select(np.random.rand(50, 2), np.arange(50.0), max_delay=1, tiers=[1, 2.5]),
    ),
    (
        "alpha",
        lambda: knnmi.select(
            np.random.rand(50, 2), np.arange(50.0), max_delay=1, thresholds="auto", alpha="x"
        ),
    ),
    ("reference", lambda: knnmi.change_rate(np.random.rand(50, 2), np.arange(50.0), reference=5)),
    (
        "episode",
        lambda: knnmi.delay_mi(
            np.arange(20.0), np.arange(20.0), 2, episode=np.array(["e0"] * 10 + ["e1"] * 10)
        ),
    ),
    (
        "episode",
        lambda: knnmi.delay_mi(np.arange(20.0), np.arange(20.0), 2, episode=np.full(20, 1e20)),
    ),
    (
        "episode",
        lambda: knnmi.delay_mi(
            np.arange(20.0), np.arange(20.0), 2, episode=np.full(20, 2**64 - 1, dtype=np.uint64)
        ),
    ),
]


@pytest.mark.parametrize(
    "label,call", BAD_CALLS, ids=[f"{i}-{b[0]}" for i, b in enumerate(BAD_CALLS)]
)
def test_bad_input_raises_value_error(label: str, call) -> None:
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value)


def test_algorithm_2_refuses_tied_values_that_algorithm_1_takes() -> None:
    """A coin with itself: ln 2 under algorithm 1; algorithm 2 has no tie rule (it would
    read about -5.6 nats), so it refuses the input by name on every entry point."""
    coin = (np.random.default_rng(3).random(2000) < 0.5).astype(float)
    assert knnmi.mutual_info(coin, coin) == pytest.approx(np.log(2), abs=0.01)
    x = np.column_stack([np.random.default_rng(4).normal(size=2000), coin])
    smooth = x[:, 0] + 0.1 * np.random.default_rng(5).normal(size=2000)
    calls = [
        ("x", lambda: knnmi.mutual_info(coin, coin, algorithm=2)),
        ("y", lambda: knnmi.permutation_test(smooth, coin, permutations=9, algorithm=2)),
        ("X column 1", lambda: knnmi.relevance(x, smooth, algorithm=2)),
        ("r", lambda: knnmi.relevance(x[:, :1], coin, algorithm=2)),
        ("X column 1", lambda: knnmi.change_rate(x, smooth, algorithm=2)),
        ("X column 1", lambda: knnmi.delay_mi(x, smooth, 2, algorithm=2)),
        ("X column 1", lambda: knnmi.redundancy(x, algorithm=2)),
        (
            'channel "contact"',
            lambda: knnmi.select(x, smooth, names=["hip", "contact"], max_delay=1, algorithm=2),
        ),
    ]
    for what, call in calls:
        with pytest.raises(ValueError, match="algorithm 2 has no rule for tied values") as info:
            call()
        assert str(info.value).startswith(what + " has "), info.value
    # against a constant the estimate is exactly 0, ties or not
    assert knnmi.mutual_info(coin, np.ones(2000), algorithm=2) == 0.0
    assert np.all(knnmi.relevance(x, np.ones(2000), algorithm=2) == 0.0)


def test_constant_feature_is_zero_at_large_n() -> None:
    y = np.random.default_rng(12).normal(size=200_000)
    assert knnmi.mutual_info(np.full(200_000, 3.0), y) == 0.0


def test_gil_is_released_for_threads() -> None:
    """While one thread estimates, another runs Python all along (with the GIL held it
    would stall for the whole call), and the estimate equals the one made alone."""
    import threading
    import time

    rng = np.random.default_rng(13)
    x = rng.normal(size=(100_000, 3))
    y = x[:, 0] + rng.normal(size=100_000)
    alone = knnmi.mutual_info(x, y, threads=1)
    done, calls, out = threading.Event(), [], []

    def estimate() -> None:
        t0 = time.perf_counter()
        out.append(knnmi.mutual_info(x, y, threads=1))
        calls.append(time.perf_counter() - t0)
        done.set()

    worker = threading.Thread(target=estimate)
    longest_stall, last = 0.0, time.perf_counter()
    worker.start()
    while not done.is_set():  # the Python thread's heartbeat
        now = time.perf_counter()
        longest_stall, last = max(longest_stall, now - last), now
    worker.join()
    assert out == [alone]
    # the call takes ~0.5 s; a held GIL would stall this loop for about all of it
    assert longest_stall < 0.5 * calls[0], (longest_stall, calls[0])


def test_with_thresholds_matches_a_fresh_selection() -> None:
    rng = np.random.default_rng(14)
    n = 2000
    X = rng.normal(size=(n, 4))
    X[:, 1] = X[:, 0] + 0.05 * rng.normal(size=n)
    r = X[:, 0] + np.roll(X[:, 2], 2) + 0.3 * rng.normal(size=n)
    ep = np.repeat(np.arange(2), n // 2)
    base = knnmi.select(X, r, episode=ep, max_delay=3)
    for th in ({"theta_c": 0.05}, {"theta_d": 5.0}, {"theta_a": 0.5, "theta_c": 0.2}):
        fresh = knnmi.select(X, r, episode=ep, max_delay=3, thresholds=th)
        again = base.with_thresholds(th)
        assert again.history_lengths == fresh.history_lengths
        assert again.key_channels == fresh.key_channels
        assert knnmi.apply_thresholds(base, th) == fresh.history_lengths
    tiered = base.with_thresholds({"theta_c": 0.05}, tiers=[1, 5])
    assert set(tiered.history_lengths.values()) <= {0, 1, 5}
    with pytest.raises(ValueError):
        base.with_thresholds({"theta_q": 1.0})
    with pytest.raises(ValueError):
        base.with_thresholds({}, tiers=[5, 1])


def test_permutation_limits_and_huge_thread_counts():
    rng = np.random.default_rng(0)
    x = rng.normal(size=200)
    y = x + 0.5 * rng.normal(size=200)
    # any thread count gives the same estimate; absurd ones are capped, not started
    assert knnmi.mutual_info(x, y, threads=10**6) == knnmi.mutual_info(x, y, threads=1)
    with pytest.raises(ValueError, match="block_length"):
        knnmi.permutation_test(x, y, permutations=19, block_length=200)
    with pytest.raises(ValueError, match="permutations must be in"):
        knnmi.permutation_test(x, y, permutations=10**8)


@pytest.mark.parametrize("scale", [1e-300, 1e-170, 1e154, 1e300])
def test_estimates_do_not_depend_on_the_scale_at_the_float_limits(scale) -> None:
    """Standardising squares the values: at these scales that overflows or underflows,
    which once made a non-constant column look constant (MI 0.0)."""
    x, y = gaussian_pair(2000, 0.6, 21)
    base = knnmi.mutual_info(x, y)
    assert base > 0.1
    assert knnmi.mutual_info(x * scale, y * scale) == pytest.approx(base, rel=1e-9)
    assert knnmi.mutual_info(x * scale, y) == pytest.approx(base, rel=1e-9)


def _small_tables(**changes) -> knnmi.SelectionTables:
    names = ("a", "b", "c")
    red = np.array([[np.nan, 0.9, 0.1], [0.9, np.nan, 0.1], [0.1, 0.1, np.nan]])
    fields = dict(
        channel_names=names,
        relevance=np.array([0.5, 0.4, 0.1]),
        change_rate=np.array([0.0, 0.2, -0.1]),
        delay_mi=np.array([[0.5, 0.4, 0.0], [0.4, 0.0, 0.35]]),
        redundancy=red,
        reference="a",
    )
    return knnmi.SelectionTables(**{**fields, **changes})


def test_decide_returns_the_extension_decision() -> None:
    th = {"theta_a": 0.2, "theta_b": 0.1, "theta_c": 0.3, "theta_d": 0.8}
    dec = knnmi.decide(_small_tables(), th)
    assert dec.history_lengths == {"a": 2, "b": 0, "c": 2}
    assert dec.redundant_with == {"b": "a"} and dec.dropped_channels == ["b"]
    assert dec.key_channels == ["a"]  # c fails (a) and (b)
    assert (dec.relevant, dec.related, dec.delayed) == (["a", "b"], ["a", "b"], ["a", "b", "c"])
    raw = _knnmi.decide(
        np.array([0.5, 0.4, 0.1]),
        np.array([0.0, 0.2, -0.1]),
        np.array([[0.5, 0.4, 0.0], [0.4, 0.0, 0.35]]),
        _small_tables().redundancy,
        0,
        (0.2, 0.1, 0.3, 0.8),
    )
    assert raw["history_lengths"] == [2, 0, 2] and raw["redundant_with"] == [None, 0, None]


DECIDE_ERRORS = [
    (
        "theta_c",
        lambda: knnmi.decide(
            _small_tables(), {**dict.fromkeys(knnmi.THRESHOLD_KEYS, 0.1), "theta_c": np.nan}
        ),
    ),
    (
        "theta_b",
        lambda: knnmi.decide(
            _small_tables(), {**dict.fromkeys(knnmi.THRESHOLD_KEYS, 0.1), "theta_b": np.inf}
        ),
    ),
    ("missing", lambda: knnmi.decide(_small_tables(), {"theta_a": 0.1})),
    ("unknown", lambda: knnmi.decide(_small_tables(), {**knnmi.DEFAULT_THRESHOLDS, "theta_q": 1})),
    (
        "change_rate",
        lambda: knnmi.decide(_small_tables(change_rate=np.zeros(2)), knnmi.DEFAULT_THRESHOLDS),
    ),
    (
        "delay_mi",
        lambda: knnmi.decide(_small_tables(delay_mi=np.zeros(3)), knnmi.DEFAULT_THRESHOLDS),
    ),
    (
        "delay_mi",
        lambda: knnmi.decide(_small_tables(delay_mi=np.zeros((0, 3))), knnmi.DEFAULT_THRESHOLDS),
    ),
    (
        "redundancy",
        lambda: knnmi.decide(_small_tables(redundancy=np.zeros((3, 2))), knnmi.DEFAULT_THRESHOLDS),
    ),
    ("reference", lambda: knnmi.decide(_small_tables(reference="z"), knnmi.DEFAULT_THRESHOLDS)),
    (
        "names",
        lambda: knnmi.decide(_small_tables(channel_names=("a", "b")), knnmi.DEFAULT_THRESHOLDS),
    ),
    ("tiers", lambda: knnmi.decide(_small_tables(tiers=(5, 1)), knnmi.DEFAULT_THRESHOLDS)),
    ("tiers", lambda: knnmi.decide(_small_tables(tiers=(1.5,)), knnmi.DEFAULT_THRESHOLDS)),
    (
        "reference index 3",
        lambda: _knnmi.decide(
            np.zeros(3), np.zeros(3), np.zeros((1, 3)), np.zeros((3, 3)), 3, (0.1, 0.1, 0.1, 0.1)
        ),
    ),
    (
        "no channels",
        lambda: _knnmi.decide(
            np.zeros(0), np.zeros(0), np.zeros((1, 0)), np.zeros((0, 0)), 0, (0.1, 0.1, 0.1, 0.1)
        ),
    ),
]


@pytest.mark.parametrize(
    "match,call", DECIDE_ERRORS, ids=[f"{i}-{b[0]}" for i, b in enumerate(DECIDE_ERRORS)]
)
def test_decide_refuses_bad_tables_and_thresholds(match: str, call) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_with_thresholds_is_the_decision_of_the_same_tables() -> None:
    rng = np.random.default_rng(15)
    n = 1500
    X = rng.normal(size=(n, 3))
    X[:, 1] = X[:, 0] + 0.05 * rng.normal(size=n)
    r = X[:, 0] + np.roll(X[:, 2], 2) + 0.3 * rng.normal(size=n)
    ep = np.repeat(np.arange(3), n // 3)
    base = knnmi.select(X, r, episode=ep, max_delay=3, thresholds="auto", permutations=19)
    again = base.with_thresholds({"theta_c": 0.05}, tiers=[1, 4])
    th = {**base.thresholds, "theta_c": 0.05}
    tables = knnmi.SelectionTables.from_selection(again)
    assert tables.tiers == (1, 4)
    dec = knnmi.decide(tables, th)
    assert again.history_lengths == dec.history_lengths
    assert again.key_channels == dec.key_channels
    assert again.redundant_with == dec.redundant_with
    assert again.thresholds == th and again.threshold_mode == "manual" and again.auto is None
    assert again.n_samples == base.n_samples == n and again.k == base.k
    assert np.array_equal(again.delay_mi, base.delay_mi)  # nothing re-estimated
    assert (
        knnmi.apply_thresholds(base, {"theta_c": 0.05})
        == base.with_thresholds({"theta_c": 0.05}).history_lengths
    )
    with pytest.raises(ValueError, match="missing"):  # tables carry no thresholds
        knnmi.apply_thresholds(tables, {"theta_c": 0.05})
    # the one renderer shows the new decision; it is the CLI's table
    text = again.summary()
    assert text == _knnmi.render_selection(again.to_json())
    assert "theta_c=0.0500" in text and "thresholds (manual)" in text
    assert "p(a)" in base.summary() and "p(a)" not in text
