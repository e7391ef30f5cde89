"""Command-line interface: ``polyrefine <subcommand> ...``.

Each subcommand lives in its own module of this package and exposes
``register(subparsers)``, which adds an argparse sub-parser whose ``func``
default is a callable ``func(args) -> int``. :func:`main` wires them
together and turns every expected failure (bad input, unreadable file,
unknown name) into one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

__all__ = ["main", "CLIError"]

# Modules of this package that define subcommands, in the order shown by --help.
_SUBCOMMANDS = [
    "mesh",
    "quality", "plot",
    "classify", "train",
    "refine",
    "solve",
    "reproduce",
]


class CLIError(Exception):
    """An error the CLI reports as one line (exit status 2)."""


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="polyrefine",
        description="Shape-aware refinement of polygonal meshes, quality metrics, VEM and PolyDG solvers.",
    )
    parser.add_argument("--version", action="version", version=f"polyrefine {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser



def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        return int(exc.code or 0)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s")
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, OSError, KeyError, TypeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"polyrefine {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("polyrefine: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
