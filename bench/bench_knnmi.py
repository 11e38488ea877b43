"""Benchmark knnmi against scikit-learn and a scipy cKDTree KSG, in one run.

Measures, on this machine:
  1. per-estimate time at N = 10,000 for a 1-D pair and a 2-D × 1-D set
     (knnmi on one thread and on all threads, scikit-learn's mutual_info_regression,
     a KSG-1 written on scipy's cKDTree);
  2. the whole four-condition selection (37 channels + reward, max delay 10) with
     knnmi.select against the same estimates computed through the cKDTree KSG;
  3. scaling of a 1-D pair from N = 1e3 to 1e6 (knnmi one thread; sklearn up to 1e5);
  4. peak memory of a 1-D pair at N = 1e6.

Usage:  python bench/bench_knnmi.py [--repeats 5] [--skip-full-scipy] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import digamma
from sklearn.feature_selection import mutual_info_regression

from htssac import knnmi


def ksg1_ckdtree(x: np.ndarray, y: np.ndarray, k: int = 3) -> float:
    """KSG algorithm 1 on scipy's cKDTree (max-norm), the usual Python way."""
    x = (x - x.mean(0)) / x.std(0, ddof=1)
    y = (y - y.mean(0)) / y.std(0, ddof=1)
    joint = np.column_stack([x, y])
    n = len(joint)
    eps = cKDTree(joint).query(joint, k=k + 1, p=np.inf)[0][:, -1]
    r = np.nextafter(eps, 0)  # strict inequality
    nx = cKDTree(x).query_ball_point(x, r, p=np.inf, return_length=True) - 1
    ny = cKDTree(y).query_ball_point(y, r, p=np.inf, return_length=True) - 1
    return float(digamma(k) + digamma(n) - np.mean(digamma(nx + 1) + digamma(ny + 1)))


def best_of(fn, repeats: int, *args, **kwargs) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - t)
    return min(times)


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--skip-full-scipy",
        action="store_true",
        help="time 10%% of the cKDTree selection estimates and scale up (marked as extrapolated)",
    )
    ap.add_argument("--markdown", help="append the results as Markdown to this file")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    out(f"machine: {os.cpu_count()} cores, {cpu_model()}; numpy {np.__version__}")
    n = 10_000
    x = rng.normal(size=n)
    y = 0.6 * x + 0.8 * rng.normal(size=n)
    x2 = rng.normal(size=(n, 2))
    y2 = x2[:, 0] - x2[:, 1] + rng.normal(size=n)

    out(f"\n## 1. Per estimate, N = 10,000, k = 3 (best of {args.repeats})")
    out(
        "| estimate | knnmi 1 thread | knnmi all threads | scikit-learn | scipy cKDTree KSG | vs sklearn (1 thread) | vs cKDTree (1 thread) |"
    )
    out("|---|---|---|---|---|---|---|")
    for label, a, b in (("1-D pair", x, y), ("2-D × 1-D", x2, y2)):
        t1 = best_of(knnmi.mutual_info, args.repeats, a, b, threads=1)
        ta = best_of(knnmi.mutual_info, args.repeats, a, b)
        a2 = a[:, None] if a.ndim == 1 else a
        if label == "1-D pair":
            ts = best_of(mutual_info_regression, args.repeats, a2, b, n_neighbors=3, random_state=0)
            ts_txt, ratio_s = f"{ts * 1e3:.2f} ms", f"{ts / t1:.0f}×"
        else:  # sklearn estimates each feature separately: no joint 2-D estimate exists
            ts_txt, ratio_s = "n/a", "n/a"
        tk = best_of(ksg1_ckdtree, args.repeats, a2, b[:, None])
        out(
            f"| {label} | {t1 * 1e3:.3f} ms | {ta * 1e3:.3f} ms | {ts_txt} | {tk * 1e3:.2f} ms | {ratio_s} | {tk / t1:.0f}× |"
        )

    out("\n## 2. Whole selection: 37 channels + reward, N = 10,000, max delay 10, k = 3")
    d, max_delay = 37, 10
    X = rng.normal(size=(n, d))
    X[:, 1] = X[:, 0] + 0.05 * rng.normal(size=n)
    r = X[:, 0] + np.roll(X[:, 2], 3) + 0.5 * rng.normal(size=n)
    ep = np.arange(n) // 1000
    t_sel_all = best_of(
        lambda: knnmi.select(X, r, episode=ep, max_delay=max_delay), 1 if args.repeats < 3 else 2
    )
    t_sel_1 = best_of(lambda: knnmi.select(X, r, episode=ep, max_delay=max_delay, threads=1), 1)
    n_est = d * (max_delay + 1) + (d - 1) + 1 + d * (d - 1) // 2
    # the same estimates through cKDTree
    jobs = []
    seg_ok = {
        lag: np.array([t for t in range(lag, n) if ep[t - lag] == ep[t]])
        for lag in range(max_delay + 1)
    }
    for lag in range(max_delay + 1):
        rows = seg_ok[lag]
        for i in range(d):
            jobs.append((X[rows - lag, i][:, None], r[rows][:, None]))
    ref = 0
    for j in range(d):
        if j != ref:
            jobs.append((X[:, [ref, j]], r[:, None]))
    jobs.append((X[:, [ref]], r[:, None]))
    for i in range(d):
        for j in range(i + 1, d):
            jobs.append((X[:, [i]], X[:, [j]]))
    assert len(jobs) == n_est
    if args.skip_full_scipy:
        sample = jobs[::10]
        t = time.perf_counter()
        for a, b in sample:
            ksg1_ckdtree(a, b)
        t_ck = (time.perf_counter() - t) * len(jobs) / len(sample)
        note = " (extrapolated from every 10th estimate)"
    else:
        t = time.perf_counter()
        for a, b in jobs:
            ksg1_ckdtree(a, b)
        t_ck = time.perf_counter() - t
        note = ""
    out(
        f"{n_est} estimates. knnmi.select: {t_sel_all:.3f} s (all threads), {t_sel_1:.3f} s (1 thread); "
        f"cKDTree KSG, one after another: {t_ck:.1f} s{note}"
    )
    out(f"speed-up: {t_ck / t_sel_all:.0f}× (all threads), {t_ck / t_sel_1:.0f}× (1 thread)")

    out("\n## 3. Scaling, 1-D pair, k = 3")
    out("| N | knnmi 1 thread | knnmi all threads | scikit-learn | ratio sklearn / knnmi(1) |")
    out("|---|---|---|---|---|")
    for n_s in (1_000, 10_000, 100_000, 1_000_000):
        xs = rng.normal(size=n_s)
        ys = xs + rng.normal(size=n_s)
        # best of 3 at 10⁶ too: the first call of a process at that size pays for
        # faulting in ~160 MiB of fresh memory (2–3× the steady time on this machine)
        reps = args.repeats if n_s <= 100_000 else min(args.repeats, 3)
        t1 = best_of(knnmi.mutual_info, reps, xs, ys, threads=1)
        ta = best_of(knnmi.mutual_info, reps, xs, ys)
        if n_s <= 100_000:
            ts = best_of(
                mutual_info_regression,
                1 if n_s == 100_000 else reps,
                xs[:, None],
                ys,
                n_neighbors=3,
                random_state=0,
            )
            out(
                f"| {n_s:,} | {t1 * 1e3:.2f} ms | {ta * 1e3:.2f} ms | {ts * 1e3:.1f} ms | {ts / t1:.0f}× |"
            )
        else:
            out(f"| {n_s:,} | {t1 * 1e3:.1f} ms | {ta * 1e3:.1f} ms | (not run) | |")

    out("\n## 4. Memory, 1-D pair at N = 1,000,000")
    # a fresh process and its own peak (VmHWM, in kB): ru_maxrss is a lifetime peak that
    # a forked child even inherits from this large process
    probe = (
        "import numpy as np\n"
        "from htssac import knnmi\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return int(line.split()[1])\n"
        "big = np.random.default_rng(0).normal(size=(2, 1_000_000))\n"
        "knnmi.mutual_info(big[0][:1000], big[1][:1000])\n"
        "mid = hwm()\n"
        "knnmi.mutual_info(big[0], big[1])\n"
        "print(mid, hwm())\n"
    )
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    mid, after = (int(v) for v in res.stdout.split())
    out(
        f"peak RSS grew by {(after - mid) / 1024:.0f} MiB over the inputs and the imports "
        f"({mid / 1024:.0f} MiB): {(after - mid) * 1024 / 1e6:.0f} bytes per sample — linear in N·d"
    )

    if args.markdown:
        with open(args.markdown, "a") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
