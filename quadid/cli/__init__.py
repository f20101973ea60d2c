"""The ``quadid`` command.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (a callable
``args -> int`` returning the exit code) with ``set_defaults``.

Errors the package raises on purpose (bad input files, unfittable data, unsound
analyses) and bad arguments (a number out of range, an option that does not
apply) end in a one-line message on stderr and exit code 1, never a traceback.
Messages are escaped to one printable line (:func:`ident.errors.one_line`) here,
where they are printed, whatever file they quote.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ident.errors import IdentError, one_line
from reach.errors import ReachError

#: Subcommand modules, in the order ``quadid --help`` lists them.
SUBCOMMANDS: tuple[str, ...] = (
    "ingest",
    "fit",
    "design",
    "simulate",
    "verify",
    "run",
    "compare",
)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit code 1, like every other error."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(1, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")

    def _get_values(self, action: argparse.Action, arg_strings: list[str]):  # type: ignore[no-untyped-def]
        # argparse (3.11) drops a "--" given as an option's value ("--period=--") and stores [] without
        # calling the option's type: refuse it like any other missing value
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one argument")
        return super()._get_values(action, arg_strings)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered (subparsers share its one-line errors)."""
    parser = _Parser(
        prog="quadid",
        description=(
            "System identification and reachability verification for small quadrotors: "
            "ingest flight logs, fit rotor and piecewise-affine models, design the rate "
            "controller, and verify it on the nominal and on the identified model."
        ),
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``quadid`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:        # --help (0) or a usage error (1, its one line already printed)
        return exc.code if isinstance(exc.code, int) else 1
    try:
        return int(args.func(args) or 0)
    except (IdentError, ReachError) as exc:
        return _fail(args.command, str(exc))
    except BrokenPipeError:
        return 1
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _fail(args.command, f"{where}{exc.strerror or exc}")
    except MemoryError:
        return _fail(args.command, "out of memory")
    except KeyboardInterrupt:
        print(f"quadid {args.command}: interrupted", file=sys.stderr)
        return 130


def _fail(command: str, message: str) -> int:
    print(f"quadid {command}: error: {one_line(message)}", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
