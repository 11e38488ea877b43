"""Method × seed × terrain sweeps on Ray.

Every run is one Ray remote task with its own CPU/GPU needs (``num_cpus``, ``num_gpus``),
training into ``OUT/<algo>-<terrain>-s<seed>/`` – the run folders ``htssac compare``
reads.  By default the sweep starts a Ray of its own (``ray.init(address="local",
num_cpus=...)``), even beside a Ray cluster that already runs on the machine (a plain
``ray.init()`` would join that one and refuse ``num_cpus``); ``address`` joins an
existing cluster instead (``"auto"``: the one running here, or ``"ray://host:10001"``;
the cluster's workers need ``htssac`` importable).  The log says which it did.

* A run that raises (or whose worker dies) is recorded as failed – ``status.json`` with
  ``state = "failed"`` and the error, plus ``error.txt`` with the traceback – and the
  other runs go on.
* A restarted sweep skips finished runs (``status.json`` says ``finished``) and resumes
  interrupted or failed runs from their last checkpoint (``train(config, dir,
  resume=True)``).  A run that another process is training now (it holds the run
  folder's lock) is left alone: ``"in use"``.
* ``sweep.json`` / ``sweep.md`` list every run and its outcome, updated as runs end.
* ``dry_run`` makes every one of these decisions and acts on none: it returns the plan
  (and logs it as a table) without training, starting Ray, or writing or removing a file.
* With a results store (``store``, :mod:`htssac.experiments.store`), each finished run's small results
  are published to ``STORE/runs/<run>/``; a run already done there is skipped even when
  ``OUT`` is empty (another machine, another day), a partial one is redone, and the
  store's report (``STORE/report/``) is rebuilt from every run it holds.  A finished
  campaign needs neither training nor Ray.
* A run that reuses another campaign's (``RunSpec.reuse``: the same settings and
  evaluation) is never trained here: it is adopted from that store once done there
  (``"adopted"``, checked by :meth:`htssac.experiments.store.ResultsStore.adopt`), and until then it
  is ``"waiting"``.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from htssac.fileio import atomic_write_json, atomic_write_text
from htssac.outputs import markdown_table
from htssac.training.run_folder import (
    EVAL_DIR,
    RUN_SPEC_FILE,
    STATUS_FILE,
    in_use,
    read_state,
    read_status,
    run_state,
    train_or_resume,
)

from .cluster import ray_in_use, start_ray
from .store import ResultsStore, evaluation_differs, settings_differ


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep."""

    algo: str
    terrain: str
    seed: int
    name: str
    config: Any  # a TrainConfig (or whatever the injected train function takes)
    tag: str = ""  # a campaign's variant, e.g. "h512" (part of the name and the label)
    # (store root, run name): the same run in another campaign's store, adopted from there
    # once it is done instead of trained twice (a campaign group's ``reuse``)
    reuse: tuple[str, str] | None = None

    def describe(self) -> dict[str, Any]:
        """The run's ``run.json``: how the sweep named it."""
        return {"name": self.name, "algo": self.algo, "terrain": self.terrain,
                "seed": self.seed, "tag": self.tag}  # fmt: skip


def run_name(algo: str, terrain: str, seed: int, tag: str = "") -> str:
    """``<algo>-<terrain>-s<seed>`` (``-<tag>`` appended when given), the run's folder."""
    return f"{algo}-{terrain}-s{seed}" + (f"-{tag}" if tag else "")


def check_tag(tag: str) -> str:
    """A tag is a short name: letters, digits, ``.``, ``_`` and ``-`` (no leading ``-``)."""
    tag = str(tag).strip()
    if tag and (tag[0] == "-" or not all(c.isalnum() or c in "._-" for c in tag)):
        raise ValueError(f"bad tag {tag!r}: use letters, digits, '.', '_' or '-', e.g. h512")
    return tag


def _split(value: str | int | Sequence[Any]) -> list[str]:
    """``"a,b"``, a list, or one int (a campaign file's ``seeds = 3``) as a list of names."""
    if isinstance(value, str):
        items = value.split(",")
    elif isinstance(value, int) and not isinstance(value, bool):
        items = [str(value)]
    elif isinstance(value, (list, tuple)):
        items = [str(v) for v in value]
    else:
        raise ValueError(f"expected a comma-separated string or a list, got {value!r}")
    return [v.strip() for v in items if v.strip()]


def parse_seeds(value: str | int | Sequence[Any]) -> list[int]:
    """``"0,1,2"``, ``"0-4"`` (inclusive range), one int or a list of ints."""
    out: list[int] = []
    for item in _split(value):
        try:
            if "-" in item[1:]:
                lo, hi = item.split("-", 1) if not item.startswith("-") else (item, item)
                if int(hi) < int(lo):
                    raise ValueError
                out.extend(range(int(lo), int(hi) + 1))
            else:
                out.append(int(item))
        except ValueError:
            raise ValueError(f"bad seed {item!r}; use e.g. 0,1,2 or 0-4") from None
    if not out:
        raise ValueError("no seeds given")
    return list(dict.fromkeys(out))


def plan_runs(
    algos: str | Sequence[str],
    seeds: str | Sequence[int],
    terrains: str | Sequence[str],
    base_config: Any = None,
    total_steps: int | None = None,
    layout: str | os.PathLike[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    cpus_per_run: float | None = None,
    tag: str = "",
) -> list[RunSpec]:
    """The runs of algos × seeds × terrains over ``base_config`` (a TrainConfig), seed by
    seed (every algorithm and terrain of seed 0, then of seed 1, ...); ``tag`` names a
    variant (its runs are ``<algo>-<terrain>-s<seed>-<tag>``)."""
    tag = check_tag(tag)
    algo_list = _split(algos)
    seed_list = parse_seeds(seeds)
    terrain_list = _split(terrains)
    if not algo_list or not terrain_list:
        raise ValueError("give at least one algorithm and one terrain")
    from htssac.evaluation import parse_terrains

    # "all" → the four; "curriculum" → one run on all of them; unknown ones refused
    terrain_list = parse_terrains(terrain_list, training=True)
    if base_config is None:
        from htssac.training import TrainConfig

        base_config = TrainConfig()
    fields = set(getattr(base_config, "field_names", lambda: ())())
    known_algos = None
    try:
        from htssac.training import ALGOS as known_algos  # type: ignore[no-redef]
    except ImportError:
        pass
    if known_algos is not None:
        bad = [a for a in algo_list if a not in known_algos]
        if bad:
            raise ValueError(f"unknown algorithm(s) {bad}; valid: {list(known_algos)}")
    if "hts-sac" in algo_list and not (layout or getattr(base_config, "layout", None)):
        raise ValueError("hts-sac runs need a layout: pass --layout selection/layout.json")
    if layout is not None and not Path(layout).is_file():
        raise FileNotFoundError(f"layout file not found: {layout}")
    specs = []
    # Seed-major order: a campaign trained a few runs at a time (max_runs) has every
    # method on the same seeds before it adds seeds, so its comparisons grow evenly.
    for seed in seed_list:
        for algo in algo_list:
            for terrain in terrain_list:
                over: dict[str, Any] = dict(overrides or {})
                over.update(algo=algo, terrain=terrain, seed=seed)
                if total_steps is not None:
                    over["total_steps"] = int(total_steps)
                if algo == "hts-sac" and layout is not None:
                    over["layout"] = str(Path(layout).resolve())
                if (
                    cpus_per_run
                    and "torch_threads" in fields
                    and "torch_threads" not in (overrides or {})
                ):
                    over["torch_threads"] = max(1, int(cpus_per_run))
                if "progress" in fields and "progress" not in (overrides or {}):
                    over["progress"] = False
                cfg = base_config.with_overrides(over)
                if hasattr(cfg, "validate"):  # refused while planning, not inside a task
                    cfg.validate()
                name = run_name(algo, terrain, seed, tag)
                specs.append(RunSpec(algo, terrain, seed, name, cfg, tag))
    return specs


def select_runs(names: Sequence[str], patterns: Sequence[str]) -> set[str]:
    """The ``names`` that match one of ``patterns`` (shell wildcards, ``fnmatch``, case
    sensitive); a pattern that matches none of them is refused by name."""
    patterns = [p.strip() for p in patterns if p.strip()]
    if not patterns:
        raise ValueError("no run pattern given (e.g. 'ppo-*' or sac-flat-s0)")
    unmatched = [p for p in patterns if not any(fnmatch.fnmatchcase(n, p) for n in names)]
    if unmatched:
        raise ValueError(
            f"run pattern(s) {', '.join(map(repr, unmatched))} match no run of this sweep; "
            f"its runs: {', '.join(names)}"
        )
    return {n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns)}


def mark_failed(run_dir: str | os.PathLike[str], error: str, trace: str | None = None) -> None:
    """Record a failed run: ``status.json`` (state failed + error) and ``error.txt``."""
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    status = read_status(run)
    status.update(state="failed", error=error[:2000])
    status.setdefault("step", 0)
    atomic_write_json(run / STATUS_FILE, status)
    atomic_write_text(run / "error.txt", (trace or error) + "\n")


def execute_run(
    config: Any,
    run_dir: str,
    train_fn: Callable[..., Any] | None = None,
    evaluate: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train one run (body of the Ray task); never raises for a training error.

    ``evaluate`` (:func:`htssac.evaluation.evaluation_settings`, e.g.
    ``{"terrains": ["flat"], "steps": 1000, "episodes": 1, "checkpoint": "latest"}``) evaluates the trained run into ``eval/``
    unless an evaluation is there already; the ``"confirmed"`` checkpoint is chosen first
    (:func:`htssac.evaluation.confirm_run`: its defaults, runs of the evaluation's steps).
    """
    run = Path(run_dir)
    t0 = time.time()
    if train_fn is None:
        from htssac.training import train as train_fn  # type: ignore[no-redef]
    try:
        how = train_or_resume(config, run, train_fn)
    except Exception as exc:  # a failed run is reported, the sweep goes on
        error = f"{type(exc).__name__}: {exc}"
        if not in_use(run):  # another process's run keeps its status
            mark_failed(run, error, traceback.format_exc())
        return {"outcome": "failed", "error": error, "wall_time_s": time.time() - t0}
    state = read_state(run)
    if state != "finished":
        error = f"training returned but status.json says {state!r}"
        mark_failed(run, error)
        return {"outcome": "failed", "error": error, "wall_time_s": time.time() - t0}
    if (run / "error.txt").is_file():
        (run / "error.txt").unlink()
    result: dict[str, Any] = {"outcome": how}
    if evaluate and not (run / EVAL_DIR / "summary.csv").is_file():
        from htssac.evaluation import evaluate_run

        try:
            if evaluate.get("checkpoint") == "confirmed":
                from htssac.evaluation import confirm_run

                # htssac.evaluation.confirm's validation, its runs as long as the evaluation's
                confirm_run(run, steps=evaluate["steps"], log=None)
            res = evaluate_run(run, log=None, **dict(evaluate))
            result["speed_all_terrains"] = res["speed_all_terrains"]
        except Exception as exc:  # the training is kept; the evaluation is reported
            result["error"] = f"evaluation failed: {type(exc).__name__}: {exc}"
            atomic_write_text(run / "eval_error.txt", traceback.format_exc())
    result["wall_time_s"] = time.time() - t0
    return result


def _adopt(
    store: ResultsStore,
    spec: RunSpec,
    evaluate: Mapping[str, Any] | None,
    dry_run: bool,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """Take ``spec``'s run from the other campaign's store it reuses (``"adopted"``), or
    wait for that campaign to finish it (``"waiting"``): it is never trained here."""
    root, name = spec.reuse or ("", "")
    source = ResultsStore(root)
    if source.state(name, evaluated=bool(evaluate)) != "done":
        say(f"  {spec.name}: waits for {name} in {root} (not done there; sweep that campaign)")
        return {"outcome": "waiting"}
    if dry_run:
        return {"outcome": "to adopt"}
    store.adopt(spec.name, source.run_path(name), spec.config, evaluate, spec.describe())
    say(f"  {spec.name}: adopted from {root} ({name}, the same settings)")
    return {"outcome": "adopted", "wall_time_s": 0.0}


def run_sweep(
    out_dir: str | os.PathLike[str],
    specs: Sequence[RunSpec],
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_run: float = 1.0,
    gpus_per_run: float = 0.0,
    train_fn: Callable[..., Any] | None = None,
    evaluate: Mapping[str, Any] | None = None,
    ship_code: bool = False,
    log: Callable[[str], None] | None = print,
    store: str | os.PathLike[str] | ResultsStore | None = None,
    max_runs: int | None = None,
    dry_run: bool = False,
    only: Sequence[str] | None = None,
    report_baseline: str | None = None,
) -> dict[str, Any]:
    """Run ``specs`` as Ray tasks into ``out_dir``; returns (and writes) the sweep summary.

    Finished runs are skipped without starting a task.  ``train_fn(config, run_dir,
    resume=...)`` replaces :func:`htssac.training.train` (it is shipped to the workers).
    ``evaluate``: keyword arguments of :func:`htssac.evaluation.evaluation_settings`
    (finished runs lacking an evaluation get one, see :func:`execute_run`).
    ``ship_code``: with ``address``, upload this ``htssac`` package to the cluster's
    workers (Ray runtime environment ``py_modules``) instead of relying on an install
    there.  Run folders must be on storage that the driver and the workers share.
    ``store``: a results store (see the module doc); its report is rebuilt at the end,
    comparing each method with ``report_baseline`` (a method's label, see
    :func:`htssac.experiments.report.compare_runs`) once the store holds a run of it.
    ``max_runs``: train at most this many of the runs still to do, in plan order (the
    others are ``"later"``: the next call takes them).
    ``only``: run-name patterns (shell wildcards, e.g. ``"ppo-*"``); only the runs still to
    do that match one are trained, the others are ``"later"``.  Every pattern has to match
    a run of ``specs``.  Applied before ``max_runs``, so a session can pick the runs that
    fit its time.
    ``dry_run``: decide as above, then return the plan (runs to train are ``"to run"``)
    and log it as a table; nothing is trained, written or removed, and Ray is not started.
    A stored or finished run trained with other settings is refused all the same.
    """
    _check_resources(max_runs, num_cpus, cpus_per_run, gpus_per_run)
    evaluate = _checked_evaluation(evaluate, specs)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError("two runs of the sweep share a folder name")
    chosen = select_runs(names, only) if only is not None else set(names)
    if store is not None and not isinstance(store, ResultsStore):
        store = ResultsStore(store)
    if store is None and any(spec.reuse for spec in specs):
        raise ValueError("a run that reuses another campaign's needs a results store")
    sweep = _Sweep(Path(out_dir), specs, store, evaluate, dry_run, log)
    sweep.check_stored()  # every stored run is checked before anything trains
    if not dry_run:
        sweep.out.mkdir(parents=True, exist_ok=True)
    todo, later = _split_todo(sweep.plan(), chosen, max_runs)
    for spec in later:
        sweep.results[spec.name] = {"outcome": "later"}
    sweep.say(_plan_line(len(specs), todo, later, sweep.results))
    if dry_run:
        for spec in todo:
            sweep.results[spec.name] = {"outcome": "to run"}
        plan = _summary(sweep.out, specs, sweep.results)
        columns = [c for c in _SUMMARY_COLUMNS if c not in ("wall_time_s", "error")]
        sweep.say(markdown_table(plan["runs"], columns))
        return plan
    _write_summary(sweep.out, specs, sweep.results)
    t0 = time.time()
    if todo:
        ray, started_here = start_ray(address, ship_code, num_cpus, cpus_per_run, gpus_per_run)
        sweep.say(ray_in_use(ray, address, started_here))
        try:
            task = ray.remote(execute_run).options(
                num_cpus=cpus_per_run, num_gpus=gpus_per_run, max_retries=0
            )
            sweep.train(ray, task, todo, train_fn)
        finally:
            if started_here:
                ray.shutdown()
    summary = _write_summary(sweep.out, specs, sweep.results, wall=time.time() - t0)
    sweep.report(report_baseline)
    sweep.say(
        "sweep done: "
        + ", ".join(f"{v} {k}" for k, v in summary["counts"].items())
        + f"; see {sweep.out / 'sweep.md'}"
    )
    return summary


def _check_resources(
    max_runs: int | None, num_cpus: int | None, cpus_per_run: float, gpus_per_run: float
) -> None:
    """Refuse run counts and resources a sweep cannot use, before anything else."""
    if max_runs is not None and (isinstance(max_runs, bool) or int(max_runs) < 1):
        raise ValueError(f"max_runs must be at least 1, got {max_runs}")
    if num_cpus is not None and (isinstance(num_cpus, bool) or int(num_cpus) < 1):
        raise ValueError(f"num_cpus must be at least 1, got {num_cpus}")
    if not cpus_per_run > 0 or not gpus_per_run >= 0:
        raise ValueError(
            f"need cpus_per_run > 0 and gpus_per_run >= 0, got {cpus_per_run}, {gpus_per_run}"
        )


def _checked_evaluation(
    evaluate: Mapping[str, Any] | None, specs: Sequence[RunSpec]
) -> Mapping[str, Any] | None:
    """The sweep's evaluation settings, complete (:func:`htssac.evaluation.evaluation_settings`);
    the confirmed checkpoint needs every run to keep its epochs' policies."""
    if not evaluate:
        return evaluate
    from htssac.evaluation import evaluation_settings

    evaluate = evaluation_settings(**evaluate)
    if evaluate["checkpoint"] == "confirmed":
        unkept = [s.name for s in specs if not getattr(s.config, "keep_epochs", False)]
        if unkept:
            raise ValueError(
                "evaluating the confirmed checkpoint needs every run trained with "
                f"keep_epochs = true; not so for {', '.join(unkept)}"
            )
    return evaluate


def _split_todo(
    todo: list[RunSpec], chosen: set[str], max_runs: int | None
) -> tuple[list[RunSpec], list[RunSpec]]:
    """(the runs to train now, those left for a later call): the ``chosen`` ones, at most
    ``max_runs`` of them in plan order."""
    later = [spec for spec in todo if spec.name not in chosen]
    todo = [spec for spec in todo if spec.name in chosen]
    if max_runs is not None:
        later += todo[max_runs:]
        todo = todo[:max_runs]
    return todo, later


def _plan_line(
    n_runs: int,
    todo: Sequence[RunSpec],
    later: Sequence[RunSpec],
    results: Mapping[str, Mapping[str, Any]],
) -> str:
    """The log's line on what the sweep found and what it will train."""
    busy = sum(res["outcome"] == "in use" for res in results.values())
    waiting = sum(res["outcome"] == "waiting" for res in results.values())
    return (
        f"sweep: {n_runs} run(s), {n_runs - len(todo) - len(later) - busy - waiting} "
        f"finished already, {len(todo)} to run"
        + (f", {busy} in use by another process" if busy else "")
        + (f", {waiting} waiting for another campaign" if waiting else "")
        + (f", {len(later)} left for a later call" if later else "")
    )


@dataclass
class _Sweep:
    """One call of :func:`run_sweep`: its run folders, store and evaluation, and the
    outcome of each run so far (``results``, by run name)."""

    out: Path
    specs: Sequence[RunSpec]
    store: ResultsStore | None
    evaluate: Mapping[str, Any] | None
    dry_run: bool
    log: Callable[[str], None] | None
    results: dict[str, dict[str, Any]] = field(default_factory=dict)

    def say(self, msg: str) -> None:
        """Log ``msg`` (unless the sweep is silent)."""
        if self.log:
            self.log(msg)

    def finished_in(self, run: Path) -> bool:
        """Whether ``run`` is finished, and evaluated where the sweep evaluates."""
        return read_state(run) == "finished" and (
            not self.evaluate or (run / EVAL_DIR / "summary.csv").is_file()
        )

    def keep(self, spec: RunSpec) -> None:
        """Name the finished run (run.json) and publish it to the store."""
        run = self.out / spec.name
        atomic_write_json(run / RUN_SPEC_FILE, spec.describe())
        if self.store is None:
            return
        if self.finished_in(run):
            self.store.publish(spec.name, run)
        else:
            self.say(f"  {spec.name}: its evaluation is missing, so it is not stored")

    def check_stored(self) -> None:
        """The runs the store holds done (``"stored"``) or that are adopted from another
        store; a partial copy is discarded, to be redone."""
        if self.store is None:
            return
        for spec in self.specs:
            state = self.store.state(spec.name, evaluated=bool(self.evaluate))
            if state == "done":
                self.store.check_matches(spec.name, spec.config, self.evaluate)
                self.results[spec.name] = {"outcome": "stored", "wall_time_s": 0.0}
                continue
            if state == "partial":
                self.say(f"  {spec.name}: the store holds a partial copy; it is redone")
                if not self.dry_run:
                    self.store.discard(spec.name)
            if spec.reuse is not None:
                self.results[spec.name] = _adopt(
                    self.store, spec, self.evaluate, self.dry_run, self.say
                )

    def plan(self) -> list[RunSpec]:
        """The runs still to train; the others (in use, or finished in ``out``: kept and
        ``"skipped"``) get their outcome.  A finished run of other settings is refused."""
        todo = []
        for spec in self.specs:
            if spec.name in self.results:
                continue
            run = self.out / spec.name
            if in_use(run):  # training it too would only fail on the lock
                self.say(f"  {spec.name}: another process is training it; left alone")
                self.results[spec.name] = {"outcome": "in use"}
                continue
            if read_state(run) == "finished":
                differ = settings_differ(run, spec.config)
                if differ:  # never report (or store) a run of another budget under this name
                    raise ValueError(
                        f"run {run} was trained with other settings ({', '.join(differ)}) "
                        "than this sweep asks; use another --out or remove that run"
                    )
                evaluate = self.evaluate
                if self.finished_in(run) and evaluate and evaluation_differs(run, evaluate):
                    self.say(
                        f"  {spec.name}: evaluated otherwise than this sweep asks; evaluated again"
                    )
                    if self.dry_run:
                        todo.append(spec)
                        continue
                    shutil.rmtree(run / EVAL_DIR)  # the training is kept (execute_run skips it)
            if self.finished_in(run):
                if not self.dry_run:
                    self.keep(spec)
                self.results[spec.name] = {"outcome": "skipped", "wall_time_s": 0.0}
            else:
                todo.append(spec)
        return todo

    def train(
        self, ray: Any, task: Any, todo: Sequence[RunSpec], train_fn: Callable[..., Any] | None
    ) -> None:
        """Submit ``todo`` as Ray ``task``s and record each outcome as it ends (keeping
        the runs that did not fail), the summary rewritten after each."""
        pending = {
            task.remote(
                spec.config, str((self.out / spec.name).resolve()), train_fn, self.evaluate
            ): spec
            for spec in todo
        }
        for spec in todo:
            self.say(f"  submitted {spec.name}")
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            spec = pending.pop(ref)
            try:
                res = ray.get(ref)
            except Exception as exc:  # worker died, task cancelled, ...
                error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                mark_failed(self.out / spec.name, error, str(exc))
                res = {"outcome": "failed", "error": error}
            if res["outcome"] != "failed":
                self.keep(spec)
            self.results[spec.name] = res
            extra = f": {res.get('error')}" if res["outcome"] == "failed" else ""
            self.say(f"  {spec.name}: {res['outcome']}{extra} ({len(pending)} left)")
            _write_summary(self.out, self.specs, self.results)

    def report(self, baseline: str | None) -> None:
        """Rebuild the store's report from every run it holds (:func:`rebuild_store_report`)."""
        if self.store is not None:
            from .report import rebuild_store_report

            rebuild_store_report(self.store, baseline, self.say)


_SUMMARY_COLUMNS = ("run", "algo", "tag", "terrain", "seed", "outcome", "state", "step",
                    "wall_time_s", "error")  # fmt: skip
"""The columns of ``sweep.json``'s rows and ``sweep.md``'s table (``state`` and ``step``:
the run folder's status in ``OUT``, a ``running`` one that no process trains being
``interrupted``; see :func:`htssac.training.run_folder.run_state`)."""


def _summary(
    out: Path,
    specs: Sequence[RunSpec],
    results: Mapping[str, Mapping[str, Any]],
    wall: float | None = None,
) -> dict[str, Any]:
    """The sweep summary (``sweep.json``'s content): a row per run and the outcome counts."""
    rows = []
    for spec in specs:
        run = out / spec.name
        res, status = results.get(spec.name, {}), read_status(run)
        rows.append(
            {
                "run": spec.name,
                "algo": spec.algo,
                "tag": spec.tag,
                "terrain": spec.terrain,
                "seed": spec.seed,
                "outcome": res.get("outcome", "pending"),
                "state": run_state(run) or "–",
                "step": status.get("step", "–"),
                "wall_time_s": res.get("wall_time_s"),
                "error": res.get("error", ""),
            }
        )
    counts = dict(Counter(row["outcome"] for row in rows))
    return {"out": str(out), "runs": rows, "counts": counts, "wall_time_s": wall}


def _write_summary(
    out: Path,
    specs: Sequence[RunSpec],
    results: Mapping[str, Mapping[str, Any]],
    wall: float | None = None,
) -> dict[str, Any]:
    summary = _summary(out, specs, results, wall)
    rows, counts = summary["runs"], summary["counts"]
    atomic_write_json(out / "sweep.json", summary)
    atomic_write_text(
        out / "sweep.md",
        "# Sweep\n\n"
        + ", ".join(f"{v} {k}" for k, v in counts.items())
        + "\n\n"
        + markdown_table(rows, list(_SUMMARY_COLUMNS))
        + f"\nCompare with `htssac compare {out} --out REPORT_DIR`.\n",
    )
    return summary
