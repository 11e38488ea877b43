"""Atomic file writes and JSON reading shared by every module that writes results.

Every file is written to a temporary name in the same folder, flushed to disk, then moved
into place with ``os.replace``: a kill at any moment leaves the old file or the new one,
never half of one.  One NaN policy for every result file: a non-finite float is ``null``
in JSON and an empty cell in CSV.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

# the process's umask, read once (os.umask can only be read by setting it)
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def check_output_folder(path: str | os.PathLike[str], what: str) -> None:
    """Refuse, before any work, an output ``path`` that cannot be (or become, under an
    existing folder) a folder; ``what`` names it in the error ("run folder", ...)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path} exists and is not a folder")
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"cannot create {what} {path}: {parent} is a file")


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates 0600; give the file the mode open() would (0666 minus umask)
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically (NaN → null)."""
    return atomic_write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def atomic_write_csv(
    path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]], columns: Sequence[str]
) -> Path:
    """Write ``rows`` (dicts) as CSV with the given column order, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_cell(row.get(k)) for k in columns})
    return atomic_write_text(path, buf.getvalue())


def _csv_cell(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    if isinstance(value, (np.floating,)):
        return _csv_cell(float(value))
    if isinstance(value, (np.integer,)):
        return int(value)
    return "" if value is None else value


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return None if not math.isfinite(value) else value
    if isinstance(value, Path):
        return str(value)
    return value


def read_toml(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """The tables of the TOML file ``path``; a missing file is a FileNotFoundError and bad
    TOML a ValueError, each naming ``what`` or the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: invalid TOML: {exc}") from None


_RAISE: Any = object()


def read_json_file(path: str | os.PathLike[str], expect: type = dict, missing: Any = _RAISE) -> Any:
    """A JSON file of ``expect``'s type (``dict``, ``list``) that this package wrote.

    Absent: ``missing`` if given, else a FileNotFoundError naming it.  Unreadable, not
    JSON, or JSON of another type: one ValueError naming the file (the package writes its
    files atomically, so a damaged one is not a write in progress)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        if missing is _RAISE:
            raise FileNotFoundError(f"{path} is missing") from None
        return missing
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON ({exc})") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read ({exc.strerror or exc})") from None
    if not isinstance(data, expect):
        raise ValueError(f"{path} is not a JSON {'object' if expect is dict else expect.__name__}")
    return data


def read_json_source(source: str | os.PathLike[str], what: str) -> Any:
    """Parse JSON given as text (starting with ``{``) or as a file path; ``ValueError``
    naming ``what`` when the file is missing or the text is not JSON."""
    text = str(source)
    name = what
    if not text.lstrip().startswith("{"):
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"{what} file not found: {path}")
        name = f"{what} file {path}"
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            raise ValueError(f"{name} is not a JSON text file") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{name} is not valid JSON: {exc}") from None


def require_npz(path: Path) -> None:
    """ValueError unless ``path`` is a zip archive, as every ``.npz`` is (numpy's own
    error for any other file speaks of pickled data)."""
    with open(path, "rb") as fh:
        if fh.read(4) != b"PK\x03\x04":
            raise ValueError(f"{path} is not a .npz replay buffer (not a zip archive)")
