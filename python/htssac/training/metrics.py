"""The metrics of a run: one row per epoch in ``metrics.csv`` and TensorBoard."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from htssac.fileio import atomic_write_text

from .run_folder import METRICS_FILE, TENSORBOARD_DIR

METRIC_COLUMNS = (
    "epoch",
    "step",
    "wall_time_s",
    "steps_per_s",
    "train_return",
    "eval_return",
    "eval_speed",
    "eval_steps",
    "fell_rate",
    "walk_rate",
    "alpha",
    "q_loss",
    "pi_loss",
    "curriculum_level",
)
"""``curriculum_level``: a terrain curriculum's mean level over its terrains at the epoch's
end (:attr:`htssac.envs.curriculum.TerrainCurriculumEnv.mean_level`; NaN otherwise)."""


class MetricsLog:
    """``metrics.csv`` (rewritten from the kept rows on resume) plus TensorBoard scalars."""

    def __init__(self, run_dir: Path, rows: list[dict], purge_step: int | None) -> None:
        self.path = Path(run_dir) / METRICS_FILE
        self.rows = list(rows)
        # rows after the checkpoint belong to a rolled-back future: rewrite the file
        text = io.StringIO()
        writer = csv.DictWriter(text, METRIC_COLUMNS)
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, text.getvalue())
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(Path(run_dir) / TENSORBOARD_DIR), purge_step=purge_step)
        except ImportError:  # tensorboard is optional at run time
            self.tb = None

    def log(self, row: dict) -> None:
        row = {k: row.get(k, float("nan")) for k in METRIC_COLUMNS}
        self.rows.append(row)
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, METRIC_COLUMNS).writerow(row)
            fh.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("epoch", "step") and v is not None and not math.isnan(float(v)):
                    self.tb.add_scalar(f"train/{k}", float(v), int(row["step"]))
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def run_summary(config, out_dir: Path, step: int, wall: float, rows: list[dict]) -> dict:
    """What :func:`htssac.training.train` returns: the run and its last epoch's metrics."""
    last = rows[-1] if rows else {}
    return {
        "run_dir": str(out_dir),
        "algo": config.algo,
        "step": step,
        "total_steps": config.steps,
        "wall_time_s": wall,
        "steps_per_s": last.get("steps_per_s", float("nan")),
        **{k: last.get(k, float("nan")) for k in METRIC_COLUMNS[4:]},
    }
