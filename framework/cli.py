"""The ``depal`` command. Each subcommand lives in ``framework/commands/<name>.py`` with a
``register(subparsers)`` function; heavy imports happen inside the commands."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from framework import __version__
from framework.errors import DepalError, one_line

COMMAND_MODULES: tuple[str, ...] = (
    "framework.commands.demo",
    "framework.commands.run",
    "framework.commands.plugins",
    "framework.commands.config",
    "framework.commands.replay",
    "framework.commands.view",
    "framework.commands.eval",
    "framework.commands.synth",
    "framework.commands.bench",
)
"""Subcommand modules, in the order ``depal --help`` lists them."""

EXIT_OK = 0
EXIT_FAILED = 1
"""Some scenes of a batch failed; the others were written."""
EXIT_USAGE = 2
"""Bad input, bad config or bad arguments: nothing was run."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="depal",
        description="Pose and size of every pickable item on a mixed pallet from one top-down capture.")
    parser.add_argument("--version", action="version", version=f"depal {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod_name in COMMAND_MODULES:
        importlib.import_module(mod_name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code (0 ok, 1 some scenes failed, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DepalError as exc:
        if args.debug:
            raise
        print(f"depal: error: {one_line(str(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. `depal plugins | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print("depal: interrupted; only complete files were written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
