"""The ``knnmi`` command installed by pip (the Rust CLI through the extension)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from htssac.channels import CHANNEL_NAMES


def knnmi(*args: str) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("knnmi")
    cmd = [exe] if exe else [sys.executable, "-c", "from htssac.knnmi import cli_main; cli_main()"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=120)


@pytest.fixture()
def csv_file(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=3000)
    y = 0.8 * x + 0.6 * rng.normal(size=3000)
    path = tmp_path / "data.csv"
    np.savetxt(
        path,
        np.column_stack([x, y, rng.normal(size=3000)]),
        delimiter=",",
        header="x,y,z",
        comments="",
    )
    return path


@pytest.fixture()
def replay_file(tmp_path):
    rng = np.random.default_rng(1)
    n = 2000
    obs = rng.normal(size=(n, 37)).astype(np.float32)
    rew = obs[:, 0] + 0.3 * rng.normal(size=n)
    path = tmp_path / "replay.npz"
    np.savez(
        path,
        obs=obs,
        act=np.zeros((n, 12), np.float32),
        rew=rew.astype(np.float32),
        next_obs=obs,
        terminated=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
        episode=np.arange(n) // 500,
        channel_names=np.array(CHANNEL_NAMES),
    )
    return path


def test_mi_on_csv(csv_file) -> None:
    res = knnmi("mi", str(csv_file), "--x", "x", "--y", "y", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert abs(out["mi"] - (-0.5 * np.log(1 - 0.64))) < 0.05
    text = knnmi("mi", str(csv_file), "--x", "x", "--y", "y")
    assert text.returncode == 0 and "nats" in text.stdout


def test_select_on_replay_npz(replay_file, tmp_path) -> None:
    out = tmp_path / "sel.json"
    res = knnmi("select", str(replay_file), "--max-delay", "3", "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "base_x" in res.stdout and "width" in res.stdout
    sel = json.loads(out.read_text())
    assert sel["channel_names"] == list(CHANNEL_NAMES)
    assert sel["reference"] == "base_x"
    from htssac import HistoryLayout

    assert HistoryLayout.from_json(out).width == sel["width"]


@pytest.mark.parametrize(
    "args",
    [
        ("mi", "/nonexistent.csv", "--x", "x", "--y", "y"),
        ("mi", "{csv}", "--x", "nope", "--y", "y"),
        ("mi", "{csv}", "--x", "x", "--y", "y", "--k", "0"),
        ("mi", "{bad}", "--x", "x", "--y", "y"),
        ("select", "{csv}"),
        ("select", "{csv}", "--target", "y", "--json", "{csv}"),  # would overwrite the input
        ("frobnicate",),
    ],
)
def test_errors_exit_non_zero_with_one_line(args, csv_file, tmp_path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\nthree,4\n")
    args = [a.format(csv=csv_file, bad=bad) for a in args]
    res = knnmi(*args)
    assert res.returncode == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("knnmi: error:"), res.stderr


def test_help_exits_zero() -> None:
    res = knnmi("--help")
    assert res.returncode == 0 and "select" in res.stdout


def _typed(value):
    """A JSON value with the type of every leaf, so that 1 and 1.0 differ."""
    if isinstance(value, dict):
        return {k: _typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v) for v in value]
    return (type(value).__name__, value)


@pytest.mark.parametrize(
    "extra",
    [("--tiers", "3,1"), ("--channels", "0:6", "--auto", "--permutations", "19")],
    ids=["manual-tiers", "auto"],
)
def test_selection_schema_is_the_same_in_rust_and_python(replay_file, tmp_path, extra) -> None:
    """Python reads the CLI's selection JSON and writes it back with exactly the same keys
    and values; Rust reads Python's JSON and renders the table the CLI printed."""
    from htssac.knnmi import Selection

    out = tmp_path / "sel.json"
    res = knnmi("select", str(replay_file), "--max-delay", "3", *extra, "--json", str(out))
    assert res.returncode == 0, res.stderr
    rust = json.loads(out.read_text())
    sel = Selection.from_json(out)
    python = json.loads(sel.to_json())
    assert list(python) == list(rust)  # the same keys, in the same order
    assert _typed(python) == _typed(rust)  # the same values, of the same JSON types
    if "--auto" in extra:
        assert rust["threshold_mode"] == "auto" and len(rust["auto"]["relevance_p"]) == 6
    else:
        assert rust["tiers"] == [1, 3] and rust["auto"] is None
    table = res.stdout.split("\n\n", 1)[1].removesuffix(f"selection written to {out}\n")
    assert sel.summary() == table
