"""Evaluation: metrics of a trace, and forward runs on the real environment."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from htssac.channels import CHANNEL_NAMES
from htssac.evaluation import (
    Trace,
    evaluate_policy,
    evaluate_run,
    evaluation_settings,
    parse_terrains,
    summarize,
)
from htssac.layout import HistoryLayout


def _trace(xs, ys, yaws, steps, fell, dt=0.01):
    n = len(xs)
    pos = np.zeros((n, 3))
    pos[:, 0], pos[:, 1] = xs, ys
    rpy = np.zeros((n, 3))
    rpy[:, 2] = yaws
    z = np.zeros((n, 12))
    return Trace(
        "flat",
        0,
        steps,
        dt,
        pos,
        np.zeros((n, 3)),
        rpy,
        np.zeros((n, 4), bool),
        z,
        z,
        z,
        np.full(n, 0.5),
        np.r_[0.0, np.diff(xs)],
        fell,
    )


def test_speed_over_full_duration_after_a_fall():
    # lunges 1 m in 100 steps (1 s) then falls: over a 1000-step run that is 0.1 m/s
    xs = np.linspace(0, 1.0, 101)
    m = _trace(xs, np.zeros(101), np.zeros(101), steps=1000, fell=True).metrics()
    assert m["speed"] == pytest.approx(0.1)
    assert m["speed_until_end"] == pytest.approx(1.0)
    assert m["steps_survived"] == 100 and m["fell"]
    assert m["return"] == pytest.approx(1.0)


def test_falls_say_where_and_how_and_body_contacts_count_steps():
    xs = np.linspace(0, 2.0, 101)
    pitched = _trace(xs, np.zeros(101), np.zeros(101), steps=1000, fell=True)
    pitched.rpy[-1, 1] = -0.9  # nose down past the tilt limit at the end
    sunk = _trace(xs / 2, np.zeros(101), np.zeros(101), steps=1000, fell=True)
    walked = _trace(np.linspace(0, 5.0, 1001), np.zeros(1001), np.zeros(1001), 1000, False)
    walked.body_contact = np.r_[np.nan, np.zeros(800), np.ones(200)]  # a knee down 20 %
    rows = [t.metrics() for t in (pitched, sunk, walked)]
    assert [r["fall_cause"] for r in rows] == ["pitch", "height", ""]
    assert rows[0]["fall_x"] == pytest.approx(2.0) and np.isnan(rows[2]["fall_x"])
    assert rows[2]["body_contact_share"] == pytest.approx(0.2)
    assert np.isnan(rows[0]["body_contact_share"])  # not recorded
    summary = summarize("stairs", rows)
    assert summary["fall_x_mean"] == pytest.approx(1.5)
    assert summary["fall_causes"] in ("pitch 1, height 1", "height 1, pitch 1")
    assert np.isnan(summarize("flat", rows[2:])["fall_x_mean"])
    assert summarize("flat", rows[2:])["fall_causes"] == ""


def test_a_fall_soon_after_a_foot_on_an_edge_is_counted():
    xs = np.linspace(0, 2.0, 101)
    caught, plain, walked = (
        _trace(xs, np.zeros(101), np.zeros(101), steps=1000, fell=fell)
        for fell in (True, True, False)
    )
    caught.edge_contact = np.r_[np.zeros(80), np.ones(2), np.zeros(19)]  # 0.19 s before
    plain.edge_contact = np.r_[np.ones(2), np.zeros(99)]  # a second before: not this fall
    walked.edge_contact = np.r_[np.zeros(91), np.ones(10)]  # no fall to blame it for
    rows = [t.metrics() for t in (caught, plain, walked)]
    assert [r["fall_after_edge"] for r in rows] == [True, False, False]
    assert rows[0]["edge_contact_share"] == pytest.approx(0.02)
    assert rows[2]["edge_contact_share"] == pytest.approx(0.1)
    assert rows[0]["after_edge_share"] == pytest.approx(0.21)  # steps 80-100 of 100
    assert rows[2]["after_edge_share"] == pytest.approx(0.1)
    assert summarize("stairs", rows)["falls_after_edge"] == 1
    assert summarize("stairs", rows)["edge_contact_share"] == pytest.approx(
        (0.02 + 0.01 + 0.1) / 3
    )  # index 0 is the reset
    unrecorded = _trace(xs, np.zeros(101), np.zeros(101), steps=1000, fell=True).metrics()
    assert unrecorded["fall_after_edge"] is False and np.isnan(unrecorded["edge_contact_share"])
    assert np.isnan(unrecorded["after_edge_share"])


def test_yaw_and_y_metrics():
    n = 11
    yaws = np.r_[0.2, np.full(n - 1, 0.3)]  # 0.1 rad off the initial heading
    ys = np.r_[1.0, np.full(n - 1, 1.2)]
    m = _trace(np.linspace(0, 1, n), ys, yaws, steps=10, fell=False).metrics()
    assert m["yaw_mse"] == pytest.approx(0.01)
    assert m["y_dev"] == pytest.approx(0.2)
    assert m["y_dev_final"] == pytest.approx(0.2)
    assert m["y_var"] == pytest.approx(np.var(ys))
    assert m["energy"] == pytest.approx(0.5 * n)
    assert m["speed"] == pytest.approx(1.0 / (10 * 0.01))


def test_peak_tilt_is_the_largest_of_the_survived_steps():
    n = 6
    trace = _trace(np.linspace(0, 0.1, n), np.zeros(n), np.zeros(n), steps=10, fell=True)
    trace.rpy[0, :2] = 1.5  # the state at reset is not a step of the run
    trace.rpy[1:, 0] = [0.1, -0.5, 0.2, 0.0, 0.3]
    trace.rpy[1:, 1] = [0.0, 0.1, -0.2, -0.81, 0.4]
    m = trace.metrics()
    assert m["peak_roll"] == pytest.approx(0.5)
    assert m["peak_pitch"] == pytest.approx(0.81)
    other = _trace(np.zeros(n), np.zeros(n), np.zeros(n), steps=10, fell=False).metrics()
    assert other["peak_roll"] == other["peak_pitch"] == 0.0
    row = summarize("flat", [m, other])
    assert row["peak_roll"] == pytest.approx(0.25)
    assert row["peak_pitch"] == pytest.approx(0.405)


def test_parse_terrains():
    assert parse_terrains("all") == ["flat", "slope", "stairs", "rough"]
    assert parse_terrains("flat, rough") == ["flat", "rough"]
    with pytest.raises(ValueError):
        parse_terrains("moon")


def test_evaluation_settings_fill_defaults_and_refuse_bad_values():
    assert evaluation_settings() == {
        "terrains": ["flat", "slope", "stairs", "rough"],
        "steps": 1000,
        "episodes": 1,
        "checkpoint": "latest",
    }
    assert evaluation_settings("rough,flat", 50, 3, "best") == {
        "terrains": ["rough", "flat"],
        "steps": 50,
        "episodes": 3,
        "checkpoint": "best",
    }
    for bad, named in (
        ({"steps": 0}, "evaluation steps"),
        ({"episodes": 2.0}, "evaluation episodes"),
        ({"steps": True}, "evaluation steps"),
        ({"checkpoint": "final"}, "evaluation checkpoint"),
        ({"terrains": "moon"}, "evaluation terrains: unknown terrain"),
        ({"terrains": 5}, "evaluation terrains: terrains must be"),
        ({"gif": True}, r"unknown evaluation setting\(s\) \['gif'\]"),
    ):
        with pytest.raises(ValueError, match=named):
            evaluation_settings(**bad)
    assert evaluation_settings("flat", np.int64(20), np.int32(2))["steps"] == 20
    with pytest.raises(ValueError, match="eval_steps"):
        evaluation_settings(steps=-1, prefix="eval_")


class StandStill:
    """A policy that holds the standing pose, over a 2-step history of all channels."""

    algo = "sac"
    env_id = "htssac/Laikago-v0"
    env_kwargs = {"sensor_noise": False, "terrain": "flat"}
    layout = HistoryLayout.uniform(CHANNEL_NAMES, 2)

    def __call__(self, obs):
        assert obs.shape == (self.layout.width,)
        return np.zeros(12, dtype=np.float32)


def test_evaluate_real_env(tmp_path):
    pytest.importorskip("pybullet")
    out = tmp_path / "run" / "eval"
    (tmp_path / "run").mkdir()
    res = evaluate_run(
        tmp_path / "run",
        terrains="flat,stairs",
        steps=25,
        episodes=2,
        gif=True,
        policy=StandStill(),
        log=None,
    )
    assert res["terrains"] == ["flat", "stairs"] and res["layout_width"] == 74
    for name in [
        "summary.csv",
        "summary.md",
        "episodes.csv",
        "eval.json",
        "speed_by_terrain.png",
        "speed_curves.png",
    ]:
        assert (out / name).is_file(), name
    for terrain in ("flat", "stairs"):
        for name in [
            "speed.png",
            "trajectory.png",
            "rpy.png",
            "contacts.png",
            "joints.png",
            "energy.png",
            "trace_ep0.npz",
            "trace_ep1.npz",
        ]:
            assert (out / terrain / name).is_file(), (terrain, name)
    assert (out / "flat" / "rollout.gif").read_bytes()[:3] == b"GIF"
    with (out / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["terrain"] for r in rows] == ["flat", "stairs"]
    for r in rows:
        assert int(r["episodes"]) == 2 and int(r["steps"]) == 25
        assert 0.0 <= float(r["fall_rate"]) <= 1.0
        assert abs(float(r["speed_mean"])) < 1.0  # standing still
    with (out / "episodes.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 4
    data = json.loads((out / "eval.json").read_text())
    assert data["dt"] == pytest.approx(0.01)
    tr = np.load(out / "flat" / "trace_ep0.npz")
    assert tr["position"].shape[1] == 3 and tr["contacts"].shape[1] == 4


def test_evaluate_with_fake_env(tmp_path):
    class Walker:
        """Moves 1 cm per step along x, falls at step 30."""

        unwrapped = property(lambda self: self)
        dt = 0.02

        def reset(self, seed=None):
            self.k = 0
            return np.zeros(3), self._info()

        def _info(self):
            return {
                "base_position": np.array([0.01 * self.k, 0.0, 0.4]),
                "rpy": np.zeros(3),
                "fell": self.k >= 30,
                "energy": 1.0,
            }

        def step(self, action):
            self.k += 1
            info = self._info()
            return np.zeros(3), 0.01, info["fell"], False, info

        def close(self):
            pass

    res = evaluate_policy(
        lambda o: np.zeros(12),
        tmp_path,
        terrains=["flat"],
        steps=100,
        env_factory=lambda t, r: Walker(),
        log=None,
    )
    row = res["summary"][0]
    assert row["fall_rate"] == 1.0 and row["steps_survived_mean"] == 30
    assert row["speed_mean"] == pytest.approx(0.30 / (100 * 0.02))
    # 1 J a step over 30 steps and 0.30 m: the cost of transport, J per metre
    assert row["energy"] == pytest.approx(30.0) and row["energy_per_m"] == pytest.approx(100.0)


def test_a_trace_file_reads_back_and_a_damaged_one_is_named(tmp_path):
    xs = np.linspace(0.0, 2.0, 51)
    trace = _trace(xs, 0.1 * xs, 0.01 * xs, steps=100, fell=True)
    trace.contacts[::2, 1] = True
    path = tmp_path / "trace_ep0.npz"
    path.write_bytes(trace.to_npz_bytes())
    back = Trace.read_npz(path, "flat", 0)
    assert back.metrics() == trace.metrics()
    assert back.contacts.dtype == bool and back.contacts[::2, 1].all() and back.fell

    # a results store's copy: what the reports draw, in float32; the rest reads as NaN
    path.write_bytes(trace.to_npz_bytes(stored=True))
    stored = Trace.read_npz(path, "flat", 0)
    assert stored.position.dtype == np.float64 and stored.contacts[::2, 1].all()
    assert np.allclose(stored.position, trace.position, rtol=1e-6, atol=1e-7)
    assert np.isnan(stored.joint_angles).all() and stored.joint_angles.shape == (51, 12)
    kept = stored.metrics()
    assert kept["speed"] == pytest.approx(trace.metrics()["speed"], rel=1e-6)
    assert kept["yaw_mse"] == pytest.approx(trace.metrics()["yaw_mse"], rel=1e-5)
    assert math.isnan(kept["energy"]) and math.isnan(kept["return"])

    arrays = dict(np.load(path))
    del arrays["rpy"]
    np.savez(tmp_path / "partial.npz", **arrays)
    with pytest.raises(ValueError, match=r"partial\.npz is not a trace: it lacks rpy"):
        Trace.read_npz(tmp_path / "partial.npz", "flat", 0)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match=r"junk\.npz is not a readable trace"):
        Trace.read_npz(tmp_path / "junk.npz", "flat", 0)
