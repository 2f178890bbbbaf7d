"""``taifric bench``: the benchmark suite (issue 5); the same as ``python -m benchmarks``.

The suite lives in the ``benchmarks`` package at the repository root (not installed with
taifric): run it from a checkout.
"""
from __future__ import annotations

import argparse
import os
import sys

SECTIONS = ("workprecision", "throughput", "scaling", "compile", "peers", "simd", "lanes", "special", "anatomy")


def _configure(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_true", help="tiny sizes (CI: checks that it runs, not speed)")
    p.add_argument("--out", default="renders/bench", help="folder for RESULTS.md, results.json, plots")
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.set_defaults(func=run)


def add_parser(subparsers):
    p = subparsers.add_parser("bench", help="benchmarks: work-precision, throughput, peers (NumPy, Numba, C)",
                              description=__doc__.splitlines()[0])
    _configure(p)
    return p


def _import_suite():
    try:
        from benchmarks import suite
    except ModuleNotFoundError:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        if not os.path.isdir(os.path.join(root, "benchmarks")):
            raise SystemExit("taifric bench: the benchmarks package is not here (run from a taifric checkout)")
        sys.path.insert(0, root)
        from benchmarks import suite
    return suite


def run(args) -> int:
    suite = _import_suite()
    suite.run_all(out=args.out, quick=args.quick, only=args.only)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    _configure(p)
    args = p.parse_args(argv)
    return int(args.func(args) or 0)
