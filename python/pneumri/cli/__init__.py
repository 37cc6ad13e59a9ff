"""The `pneumri` command line.

Each topic module has a `register(subparsers)` function that adds its
sub-commands and sets `func` on each parser; `func(args)` returns the exit code.
Heavy imports (the Rust core, matplotlib, pandas) happen inside the handlers so
that `pneumri --help` is instant.

Exit codes: 0 success, 1 a run failed (a supervisor fault, a claim not met where
the command says so), 130 interrupted (Ctrl-C/SIGTERM; for `pneumri run` an
operator stop), 2 bad input (`InputError`: the message names the field,
the value and what is allowed).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pneumri.errors import InputError, RigFault

#: modules (under `pneumri.`) that contribute sub-commands, in help order
COMMAND_MODULES = [
    "commands_sim",
    "line.cli",
    "rt.cli",
    "force.cli",
    "mri.cli",
    "identify.cli",
    "navigation.cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pneumri",
        description="Simulate, control and measure MRI-compatible pneumatic robots.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"pneumri.{name}")
        except ModuleNotFoundError as exc:
            # A topic whose module is not there yet simply adds no command.
            if exc.name and exc.name.startswith("pneumri."):
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
    except KeyboardInterrupt:
        print("pneumri: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"pneumri: error: {exc}", file=sys.stderr)
        return 2
    except RigFault as exc:
        print(f"pneumri: fault: {exc}", file=sys.stderr)
        return 1
    except (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
        # a path the user gave that cannot be used (the commands check theirs first; this is the net)
        print(f"pneumri: error: {exc.filename or ''}: {exc.strerror}; allowed: an existing, readable path", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"pneumri: fault: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pneumri: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
