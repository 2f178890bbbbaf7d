"""Command line: ``taifric simulate | paper | animate | bench``.

Every subcommand module exposes ``add_parser(subparsers)``. Exit statuses (README,
"Exit statuses"):

    0    success
    2    bad input: one line naming the option or parameter, the value and the allowed range
    3    the run finished, but the guard stopped at least one replica (results still written)
    4    the run finished, but an output could not be written where asked (saved elsewhere)
    130  interrupted by SIGINT (Ctrl-C), 143 by SIGTERM (a checkpoint is written)
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys

from .errors import ParameterError

#: subcommand -> the module that registers it (each has add_parser(subparsers))
SUBCOMMANDS = {"simulate": "taifric.cli_simulate", "paper": "taifric.paper.cli", "animate": "taifric.render.cli",
               "bench": "taifric.bench_cli", "atlas": "taifric.atlas"}

EXIT_OK, EXIT_BAD_INPUT, EXIT_REPLICA_STOPPED, EXIT_OUTPUT_MOVED = 0, 2, 3, 4

#: a token that starts like a number ("-1e-3", "-.5", "-2,3") is a value, never an option
_NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors and negative numbers as values.

    argparse prints the whole usage before an error and takes ``-1e-3`` for an option
    (its negative-number pattern knows no exponent); here every parse error is one line,
    ``taifric simulate: error: argument --dt: ... (see taifric simulate --help)``, exit 2.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        message = " ".join(str(message).split())
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        sys.exit(EXIT_BAD_INPUT)


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The parser of every subcommand; with ``argv`` naming one, of that one only (the others'
    modules are not imported: start-up of a short ``taifric simulate``)."""
    parser = OneLineParser(prog="taifric", description=__doc__.splitlines()[0])
    from . import __version__
    parser.add_argument("--version", action="version", version=f"taifric {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    command = next((a for a in (argv or ()) if not a.startswith("-")), None)
    for name in [SUBCOMMANDS[command]] if command in SUBCOMMANDS else SUBCOMMANDS.values():
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (exc.name == name or name.startswith(exc.name + ".")):
                continue  # subcommand not installed in this build
            raise
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(argv).parse_args(argv)
    args.argv = argv  # what --resume DIR re-runs
    try:
        return int(args.func(args) or 0)
    except ParameterError as exc:
        print(f"taifric {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"taifric {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
