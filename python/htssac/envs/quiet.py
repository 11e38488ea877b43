"""Silencing PyBullet's C-level prints, which Python's own redirection cannot catch."""

from __future__ import annotations

import contextlib
import ctypes
import os
from collections.abc import Iterator
from typing import TextIO


@contextlib.contextmanager
def c_output_silenced(stream: TextIO) -> Iterator[None]:
    """Point ``stream``'s file descriptor at /dev/null meanwhile (C buffers flushed first).

    PyBullet's C code prints its build time to stderr on import and ``argv[0]=`` to
    stdout on every connection; the CLI's stdout carries JSON and its stderr one error
    line.  A stream without a real descriptor (e.g. captured by pytest) is left alone.
    """
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    libc = ctypes.CDLL(None)
    stream.flush()
    libc.fflush(None)
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                libc.fflush(None)
    finally:
        os.dup2(saved, fd)
        os.close(saved)
