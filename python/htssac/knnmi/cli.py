"""The ``knnmi`` console script: the Rust command line, run through the extension."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from .. import _knnmi


def cli_main(argv: Sequence[str] | None = None) -> int:
    """The ``knnmi`` console script: runs the Rust command line through the extension."""
    args = list(sys.argv if argv is None else ["knnmi", *argv])
    args[0] = "knnmi"
    sys.stdout.flush()
    code = _knnmi.cli_main(args)
    if argv is None:
        sys.exit(code)
    return code
