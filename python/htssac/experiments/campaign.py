"""A campaign: the sweeps of one experiment and its results store, in one TOML file.

The file lives in the store it fills (``docs/experiments/<campaign>/campaign.toml``), so
the question, the runs that answer it and their results are kept together, and
``htssac sweep --campaign FILE --out WORK`` finishes it on any machine, a few runs a
session (``--max-runs``)::

    title = "Methods (Fig. 6, Tables 3 and 5)"
    config = "flat-walking"                  # a packaged recipe, or a file relative
                                              # to this one
    total_steps = 150000                      # every group's budget, unless it sets one
    eval_terrains = "all"                     # each finished run is evaluated here
    eval_episodes = 10
    eval_steps = 1000
    eval_checkpoint = "best"                  # or "latest" (the default), or "confirmed"
                                              # (htssac confirm; needs keep_epochs = true)
    report_baseline = "TD-SAC h256"           # the report compares each method with this
                                              # one (a group's label; default: SAC)

    [set]                                     # config overrides for every group
    env_options = { w_v = 100.0 }             # env_options merge key by key

    [[group]]
    algos = "hts-sac,sac"
    seeds = "0-4"
    terrains = "flat"                         # the default
    layout = "../../learning/time-to-walk/hts-layout.json"

    [[group]]
    algos = "td-sac"
    seeds = "0,1"
    tag = "h512"                              # runs td-sac-flat-s0-h512, ...
    set = { hidden_sizes = [512, 512] }

    [[group]]
    algos = "td-sac"
    seeds = "0,1"
    tag = "h256"
    reuse = "../methods"                      # that campaign's runs with these settings:
                                              # adopted once done there, never trained here

Values have their config key's type, as in a config TOML (``batch_size = "64"`` is an
error).  Unknown keys are refused with the file's name.  A group that ``reuse``s another
campaign needs a run there of each of its algorithms, terrains and seeds with the same
settings (:func:`htssac.experiments.store.configs_differ`), and the same evaluation.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from htssac.checks import positive_int
from htssac.fileio import read_toml

from .store import configs_differ
from .sweep import RunSpec, plan_runs

CAMPAIGN_FILE = "campaign.toml"

_TOP_KEYS = {"title", "config", "total_steps", "eval_terrains", "eval_episodes", "eval_steps",
             "eval_checkpoint", "report_baseline", "set", "group"}  # fmt: skip
_GROUP_KEYS = {"algos", "seeds", "terrains", "layout", "tag", "total_steps", "set", "reuse"}


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file: its runs, their evaluation and the store they fill."""

    path: Path
    title: str
    specs: list[RunSpec]
    evaluate: dict[str, Any] | None
    report_baseline: str | None = None  # the method the report compares the others with

    @property
    def store(self) -> Path:
        """The results store: the folder that holds the campaign file."""
        return self.path.parent


def load_campaign(path: str | os.PathLike[str], cpus_per_run: float | None = None) -> Campaign:
    """Read and plan ``path`` (a campaign TOML, or the store folder holding one).

    Every group is planned with :func:`htssac.experiments.sweep.plan_runs`, so a bad algorithm,
    layout or setting is refused here, before anything trains.
    """
    return _load(Path(path), cpus_per_run, ())


def _load(path: Path, cpus_per_run: float | None, chain: tuple[Path, ...]) -> Campaign:
    if path.is_dir():
        path = path / CAMPAIGN_FILE
    if path.resolve() in chain:
        loop = " -> ".join(str(p) for p in (*chain, path.resolve()))
        raise ValueError(f"campaigns reuse each other in a loop: {loop}")
    data = read_toml(path, "campaign")
    _only(data, _TOP_KEYS, str(path))
    groups = data.get("group")
    if not isinstance(groups, list) or not groups:
        raise ValueError(f"{path}: a campaign needs at least one [[group]] of runs")

    from htssac.training import TrainConfig
    from htssac.training.config import overrides_from_table

    here = path.parent
    base = _config(here, data["config"]) if "config" in data else None
    base = (base or TrainConfig()).with_overrides(
        overrides_from_table(data.get("set", {}), f"{path} [set]"), source=f"{path} [set]",
        from_text=False,
    )  # fmt: skip
    evaluate = None
    unused = sorted(k for k in data if k.startswith("eval_") and k != "eval_terrains")
    if unused and "eval_terrains" not in data:
        raise ValueError(
            f"{path}: {', '.join(unused)} set without eval_terrains, so nothing would be "
            'evaluated; add e.g. eval_terrains = "all"'
        )
    if "eval_terrains" in data:
        from htssac.evaluation import evaluation_settings

        keys = ("terrains", "steps", "episodes", "checkpoint")
        try:
            evaluate = evaluation_settings(
                **{key: data[f"eval_{key}"] for key in keys if f"eval_{key}" in data},
                prefix="eval_",
            )
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
    specs: list[RunSpec] = []
    for i, group in enumerate(groups, 1):
        where = f"{path} group {i}"
        if not isinstance(group, dict):
            raise ValueError(f"{where}: a [[group]] must be a table")
        _only(group, _GROUP_KEYS, where)
        if "algos" not in group:
            raise ValueError(f'{where}: needs algos, e.g. algos = "sac,hts-sac"')
        config = base.with_overrides(
            overrides_from_table(group.get("set", {}), where), source=where, from_text=False
        )
        steps = group.get("total_steps", data.get("total_steps"))
        try:
            planned = plan_runs(
                group["algos"],
                group.get("seeds", "0"),
                group.get("terrains", "flat"),
                base_config=config,
                total_steps=None if steps is None else positive_int("total_steps", steps),
                layout=_relative(here, group["layout"]) if "layout" in group else None,
                cpus_per_run=cpus_per_run,
                tag=group.get("tag", ""),
            )
            if "reuse" in group:
                chain_here = (*chain, path.resolve())
                other = _load(Path(_relative(here, group["reuse"])), cpus_per_run, chain_here)
                planned = _reusing(planned, other, evaluate)
        except (ValueError, FileNotFoundError) as exc:
            raise type(exc)(f"{where}: {exc}") from None
        specs += planned
    names = [s.name for s in specs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{path}: two groups plan the same run(s) {twice}; give one a tag")
    baseline = data.get("report_baseline")
    if baseline is not None:
        from .report.runs import group_label

        labels = sorted({group_label(s.algo, s.tag) for s in specs})
        if baseline not in labels:
            raise ValueError(
                f"{path}: report_baseline {baseline!r} is none of the campaign's methods: "
                + ", ".join(repr(label) for label in labels)
            )
    return Campaign(path, str(data.get("title", here.name)), specs, evaluate, baseline)


def _reusing(
    specs: list[RunSpec], other: Campaign, evaluate: dict[str, Any] | None
) -> list[RunSpec]:
    """``specs``, each pointed at the run of ``other`` it stands for (``RunSpec.reuse``)."""
    if other.evaluate != evaluate:
        raise ValueError(
            f"reuse: {other.path} evaluates its runs as {other.evaluate}, this campaign as "
            f"{evaluate}; a reused run must be evaluated alike"
        )
    out = []
    for spec in specs:
        same = [
            o.name
            for o in other.specs
            if (o.algo, o.terrain, o.seed) == (spec.algo, spec.terrain, spec.seed)
            and not configs_differ(spec.config, o.config)
        ]
        if not same:
            raise ValueError(
                f"reuse: {other.path} has no run of {spec.algo} on {spec.terrain}, seed "
                f"{spec.seed}, with this group's settings"
            )
        out.append(dataclasses.replace(spec, reuse=(str(other.store), same[0])))
    return out


def _only(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid: {sorted(allowed)}")


def _config(folder: Path, value: Any) -> Any:
    """The campaign's base config: a file relative to the campaign, or a recipe's name."""
    from htssac.training import TrainConfig
    from htssac.training.config import recipe_path

    if not isinstance(value, str) or not value:
        raise ValueError(f"a path must be a string, got {value!r}")
    return TrainConfig.from_toml(recipe_path(value, beside=folder))


def _relative(folder: Path, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"a path must be a string, got {value!r}")
    return str((folder / value).resolve())
