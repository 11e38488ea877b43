"""A results store: the small results of a campaign's finished runs, kept under git.

A machine here may be replaced between working days, taking its run folders (and their
checkpoints) with it.  A store keeps what outlives it::

    STORE/runs/<run>/   config.json, layout.json, metrics.csv, run.json, machines.json,
                        confirm.json, eval/*.csv|json|md, eval/policy.pt,
                        eval/<terrain>/trace_ep0.npz (of the trace only the channels
                        the reports draw: htssac.rollout.STORED_TRACE_CHANNELS), status.json
                        (RESULT_FILES); eval-harder/ likewise, where the run has one
    STORE/runs/<run>/   or, for a run reused from another campaign's store: run.json (this
                        campaign's name for it) and reference.json (where its files are)
    STORE/report/       htssac compare's report, rebuilt from STORE/runs/

The rule, one place:

* a stored run whose ``status.json`` says ``finished`` (and, when the campaign evaluates,
  that holds ``eval/summary.csv``) is **done**: a sweep skips it and trains nothing;
* a stored run without that (results but no final status: a copy that was cut short, or
  files put there by hand) is **partial**: it is discarded and redone;
* a done run must have been trained with the campaign's settings, and evaluated with its
  evaluation (terrains, steps, episodes, checkpoint); one that differs is an error that
  names the settings (a store never mixes two budgets under one name).

A reused run is kept once: where another store holds it done, this store refers to it
(:data:`REFERENCE_FILE`, a path relative to the referring folder, so that it holds in any
clone) and every reader follows the reference (:func:`stored_files`).

Runs are published whole: the files are copied into a hidden folder beside the run, the
status last, and the folder is then renamed into place, so a kill leaves the old run or
the new one, never half of one.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from htssac.fileio import atomic_write_bytes, atomic_write_json
from htssac.rollout import Trace
from htssac.training.run_folder import (
    CONFIG_FILE,
    EVAL_DIR,
    EVAL_FILE,
    LAYOUT_FILE,
    RUN_SPEC_FILE,
    evaluated_checkpoint,
    read_state,
    result_files,
    trace_file,
)

RUNS_DIR = "runs"
REPORT_DIR = "report"
REFERENCE_FILE = "reference.json"
"""In a stored run that another store holds: ``{"source": <its folder, relative to this one>}``."""

MACHINE_SETTINGS = ("progress", "device", "torch_threads", "layout")
"""Config fields that may differ between the machines that finish one campaign (the
layout is compared by its content, not its path)."""

_EVAL_SUMMARY = Path(EVAL_DIR) / "summary.csv"


def stored_files(run: str | os.PathLike[str]) -> Path:
    """The folder that holds the files of the stored run ``run``: itself, or the run its
    :data:`REFERENCE_FILE` refers to (followed to the end).  A reference that is damaged,
    loops or points at nothing is a ValueError naming it."""
    run, seen = Path(run), set()
    while (run / REFERENCE_FILE).is_file():
        ref = run / REFERENCE_FILE
        if run.resolve() in seen:
            raise ValueError(f"{ref}: the references loop")
        seen.add(run.resolve())
        try:
            source = json.loads(ref.read_text())["source"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{ref}: not a readable reference ({exc})") from None
        if not isinstance(source, str):
            raise ValueError(f"{ref}: source must be a path, got {source!r}")
        target = Path(os.path.normpath(run / source))
        if not ((target / CONFIG_FILE).is_file() or (target / REFERENCE_FILE).is_file()):
            raise ValueError(f"{ref}: the run it refers to is missing ({target})")
        run = target
    return run


def _is_done(run: Path, evaluated: bool) -> bool:
    """The store's rule for a done run: finished, and evaluated where the campaign evaluates."""
    run = stored_files(run)
    return read_state(run) == "finished" and (not evaluated or (run / _EVAL_SUMMARY).is_file())


def is_store(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a results store (it holds ``runs/`` and is no run itself)."""
    path = Path(path)
    return (path / RUNS_DIR).is_dir() and not (path / CONFIG_FILE).is_file()


class ResultsStore:
    """The store rooted at ``root`` (created on the first publish)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"results store {self.root} exists and is not a folder")
        if (self.root / CONFIG_FILE).is_file():
            raise ValueError(f"{self.root} is a run folder, not a results store")

    @property
    def runs_dir(self) -> Path:
        return self.root / RUNS_DIR

    @property
    def report_dir(self) -> Path:
        return self.root / REPORT_DIR

    def run_path(self, name: str) -> Path:
        """Where run ``name``'s results live (whether or not they are there)."""
        if not name or name.startswith(".") or "/" in name or os.sep in name:
            raise ValueError(f"bad run name {name!r} for a results store")
        return self.runs_dir / name

    # ----- the rule ---------------------------------------------------------------------
    def state(self, name: str, evaluated: bool = False) -> str:
        """``"done"``, ``"partial"`` (to be redone) or ``"absent"``; see the module doc."""
        path = self.run_path(name)
        if not path.is_dir():
            return "absent"
        return "done" if _is_done(path, evaluated) else "partial"

    def check_matches(
        self, name: str, config: Any, evaluate: Mapping[str, Any] | None = None
    ) -> None:
        """Refuse a done run trained with other settings than ``config`` (a TrainConfig)
        or evaluated otherwise than ``evaluate`` (see :func:`settings_differ`)."""
        path = self.run_path(name)
        differ = settings_differ(path, config, evaluate)
        if differ:
            raise ValueError(
                f"stored run {path} was trained with other settings ({', '.join(differ)}) "
                "than this campaign asks; use another store or remove that run"
            )

    def discard(self, name: str) -> None:
        """Remove a run's stored results (and any copy of it left half done)."""
        shutil.rmtree(self.run_path(name), ignore_errors=True)
        for leftover in self.runs_dir.glob(f".{name}.*"):
            shutil.rmtree(leftover, ignore_errors=True)

    # ----- writing and reading ------------------------------------------------------------
    def publish(self, name: str, run_dir: str | os.PathLike[str]) -> Path:
        """Copy the small results of the finished run in ``run_dir`` into the store as
        ``name``, replacing what was stored under that name."""
        src = Path(run_dir)
        if read_state(src) != "finished":
            raise ValueError(f"only a finished run can be stored; {src} is not finished")
        return self._install(name, src)

    def adopt(
        self,
        name: str,
        source: str | os.PathLike[str],
        config: Any,
        evaluate: Mapping[str, Any] | None = None,
        run_spec: Mapping[str, Any] | None = None,
    ) -> Path:
        """Refer to ``source``, a done run of another store, as ``name`` here, so that two
        campaigns that ask for the same run train and keep it once.

        It must have been trained with ``config`` and evaluated with ``evaluate`` (the
        rule of :meth:`check_matches`); otherwise nothing is copied and the error names the
        settings.  ``run_spec`` is this store's ``run.json`` for it (its name and tag)."""
        src = stored_files(source)
        if not _is_done(src, bool(evaluate)):
            raise ValueError(f"only a done run can be adopted; {src} is not done")
        differ = settings_differ(src, config, evaluate)
        if differ:
            raise ValueError(
                f"run {src} was trained with other settings ({', '.join(differ)}) than "
                f"{name} asks; it cannot stand for it"
            )
        return self._install(name, src, run_spec, refer=True)

    def _install(
        self, name: str, src: Path, run_spec: Mapping[str, Any] | None = None, refer: bool = False
    ) -> Path:
        """Copy ``src``'s result files in as ``name`` (``refer``: a reference to them),
        whole or not at all."""
        dest = self.run_path(name)
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        tmp, old = self.runs_dir / f".{name}.publishing", self.runs_dir / f".{name}.replaced"
        for leftover in (tmp, old):
            shutil.rmtree(leftover, ignore_errors=True)
        tmp.mkdir()
        if refer:
            source = os.path.relpath(src.resolve(), dest.parent.resolve() / name)
            atomic_write_json(tmp / REFERENCE_FILE, {"source": source})
        else:
            for rel in result_files(src):  # status.json comes last
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                if rel.name == trace_file(0):  # kept as what the reports draw
                    trace = Trace.read_npz(src / rel, rel.parent.name, 0)
                    atomic_write_bytes(tmp / rel, trace.to_npz_bytes(stored=True))
                else:
                    shutil.copy2(src / rel, tmp / rel)
        if run_spec is not None:
            atomic_write_json(tmp / RUN_SPEC_FILE, dict(run_spec))
        if dest.exists():
            os.replace(dest, old)
        os.replace(tmp, dest)
        shutil.rmtree(old, ignore_errors=True)
        return dest

    def run_dirs(self) -> list[Path]:
        """The stored runs that are done (sorted by name): what reports are built from."""
        if not self.runs_dir.is_dir():
            return []
        return [
            p
            for p in sorted(self.runs_dir.iterdir())
            if p.is_dir() and not p.name.startswith(".") and self.state(p.name) == "done"
        ]


def settings_differ(
    run_dir: str | os.PathLike[str], config: Any, evaluate: Mapping[str, Any] | None = None
) -> list[str]:
    """The settings in which the finished run in ``run_dir`` differs from ``config`` (a
    TrainConfig; machine settings aside, the layout by content) and, when ``evaluate`` is
    given (keyword arguments of :func:`htssac.evaluation.evaluation_settings`), from that
    evaluation.  Empty: the run is the one asked for."""
    path = stored_files(run_dir)
    try:
        stored = json.loads((path / CONFIG_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"run {path} has no readable {CONFIG_FILE}: {exc}") from None
    wanted = config.to_dict()
    # a setting added after the run was stored is missing from its file: the run had the
    # setting's default, which is what the code did before it could be set (a setting
    # since removed stays in the file, and differs)
    stored = {**{k: v for k, v in type(config)().to_dict().items() if k not in stored}, **stored}
    differ = _keys_differ(stored, wanted)
    if getattr(config, "layout", None) and not _same_layout(path / LAYOUT_FILE, config.layout):
        differ.append("layout (content)")
    if evaluate:
        differ += evaluation_differs(path, evaluate)
    return differ


def configs_differ(config: Any, other: Any) -> list[str]:
    """The settings in which two TrainConfigs differ, by the rule of
    :func:`settings_differ` (machine settings aside, the layouts by content)."""
    differ = _keys_differ(other.to_dict(), config.to_dict())
    if (config.layout or other.layout) and not (
        config.layout and other.layout and _same_layout(Path(other.layout), config.layout)
    ):
        differ.append("layout (content)")
    return differ


def _keys_differ(stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    return sorted(
        key
        for key in set(stored) | set(wanted)
        if key not in MACHINE_SETTINGS
        and _canonical(stored.get(key)) != _canonical(wanted.get(key))
    )


def evaluation_differs(run_dir: str | os.PathLike[str], evaluate: Mapping[str, Any]) -> list[str]:
    """The evaluation settings in which the run's ``eval/eval.json`` differs from
    ``evaluate`` (a file from before the checkpoint was recorded evaluated the latest one)."""
    eval_file = stored_files(run_dir) / EVAL_DIR / EVAL_FILE
    try:
        done = json.loads(eval_file.read_text())
    except (OSError, ValueError):
        return [f"evaluation ({eval_file.name} unreadable)"]
    from htssac.evaluation import evaluation_settings

    wanted = evaluation_settings(**evaluate)
    done["checkpoint"] = evaluated_checkpoint(done)
    return [
        f"evaluation {key}"
        for key, value in wanted.items()
        if _canonical(done.get(key)) != _canonical(value)
    ]


def _canonical(value: Any) -> Any:
    """JSON's view of a value (tuples are lists), so a stored and a planned config compare."""
    return json.loads(json.dumps(value))


def _same_layout(stored: Path, planned: str | os.PathLike[str]) -> bool:
    try:
        return json.loads(stored.read_text()) == json.loads(Path(planned).read_text())
    except (OSError, ValueError):
        return False
