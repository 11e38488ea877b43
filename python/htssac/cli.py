"""The ``htssac`` command line: a thin dispatcher over :mod:`htssac.commands`."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# name -> module under htssac.commands; imported lazily so `htssac --help` stays fast
COMMANDS: dict[str, str] = {
    "train": "train",
    "pipeline": "pipeline",
    "select": "select",
    "confirm": "confirm",
    "evaluate": "evaluate",
    "render": "render",
    "compare": "compare",
    "results": "results",
    "sweep": "sweep",
}


# what a shell reports for a command that a closed pipe stopped (128 + SIGPIPE)
SIGPIPE_EXIT = 141


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's default-showing help, without the defaults that say nothing: none for
    a required option, a flag, a default of None, or a help text that names its default."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = action.help or ""
        if action.required or action.nargs == 0 or action.default is None:
            return help_text
        if "default" in help_text:
            return help_text
        return super()._get_help_string(action)


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="htssac",
        description=(
            "Heterogeneous time-series SAC for a simulated Laikago: train agents, select "
            "features with knnmi, evaluate on four terrains, compare runs, sweep on Ray."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(f"htssac.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"htssac.commands.{module_name}":
                raise
            continue
        p = sub.add_parser(
            name,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=HelpFormatter,
        )
        module.configure(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``htssac`` console script."""
    try:
        try:
            return _dispatch(argv)
        finally:
            sys.stdout.flush()  # buffered output meets a closed pipe here, not at exit
    except BrokenPipeError:
        # `htssac ... | head`: the reader has gone. Stop quietly, as Unix tools do, and
        # point stdout at /dev/null so that Python's own flush at exit cannot fail again.
        _discard_stdout()
        return SIGPIPE_EXIT


def _dispatch(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("htssac: interrupted", file=sys.stderr)
        return 130
    except (CommandError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"htssac {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _discard_stdout() -> None:
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a file (captured, closed): nothing to do
        pass


if __name__ == "__main__":
    sys.exit(main())
