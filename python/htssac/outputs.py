"""Figures and Markdown written by every stage (selection, evaluation, sweep, pipeline,
report): PNGs saved atomically (see :mod:`htssac.fileio`), Markdown tables and tidying."""

from __future__ import annotations

import io
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import atomic_write_bytes


def atomic_savefig(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, palette_png(buf.getvalue()))


def palette_png(png: bytes) -> bytes:
    """``png`` re-encoded with a palette of 64 colours: a plot of lines, bars and text
    looks the same in about a third of the bytes, which matters for the hundreds of
    figures kept in git under ``docs/``."""
    from PIL import Image  # matplotlib's own dependency

    with Image.open(io.BytesIO(png)) as image:
        quantized = image.convert("RGB").quantize(colors=64)
    out = io.BytesIO()
    quantized.save(out, format="PNG", optimize=True)
    return out.getvalue()


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the non-interactive Agg backend selected."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def markdown_table(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str], headers: Sequence[str] | None = None
) -> str:
    """A GitHub-flavoured Markdown table (floats with 4 significant digits)."""
    headers = list(headers or columns)
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in rows:
        cells = []
        for c in columns:
            v = row.get(c)
            if isinstance(v, (float, np.floating)):
                v = "–" if not math.isfinite(float(v)) else f"{float(v):.4g}"
            elif v is None:
                v = "–"
            cells.append(str(v).replace("|", "\\|"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tidy_markdown(text: str) -> str:
    """Blank lines around headings, tables and images (for every Markdown renderer)."""
    out: list[str] = []
    lines = text.splitlines()
    for line in lines:
        prev = out[-1] if out else ""
        is_table = line.startswith("|")
        block = (
            line.startswith("#") or line.startswith("![") or (is_table and not prev.startswith("|"))
        )
        if (
            out
            and prev.strip()
            and (block or (prev.startswith("#")) or (prev.startswith("|") and not is_table))
        ):
            out.append("")
        out.append(line)
    return re.sub(r"\n{3,}", "\n\n", "\n".join(out)).rstrip() + "\n"
