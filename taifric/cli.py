"""Command line: ``taifric simulate | paper | animate | bench``.

Every subcommand module exposes ``add_parser(subparsers)``; bad input exits with status 2
and a one-line message naming the parameter (never a traceback).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .errors import ParameterError

#: modules that register a subcommand (each has add_parser(subparsers))
SUBCOMMANDS = ("taifric.cli_simulate", "taifric.paper.cli", "taifric.render.cli", "taifric.bench_cli",
               "taifric.atlas")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taifric", description=__doc__.splitlines()[0])
    from . import __version__
    parser.add_argument("--version", action="version", version=f"taifric {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (exc.name == name or name.startswith(exc.name + ".")):
                continue  # subcommand not installed in this build
            raise
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ParameterError as exc:
        print(f"taifric {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"taifric {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
