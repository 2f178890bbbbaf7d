"""``taifric bench``: the benchmark suite (issues 5, 9), in ``taifric.bench``.

Shipped with the package, so it runs from a wheel install too; the peers that need a C
compiler, Numba, NVIDIA Warp or JAX are skipped with a one-line note when it is missing.
"""
from __future__ import annotations

import argparse

SECTIONS = ("workprecision", "throughput", "scaling", "compile", "peers", "simd", "lanes", "special",
            "anatomy", "startup")


def _configure(p: argparse.ArgumentParser):
    p.add_argument("--quick", action="store_true", help="tiny sizes (CI: checks that it runs, not speed)")
    p.add_argument("--out", default="renders/bench", help="folder for RESULTS.md, results.json, plots")
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.set_defaults(func=run)


def add_parser(subparsers):
    p = subparsers.add_parser("bench", help="benchmarks: work-precision, throughput, peers (C, Numba, Warp, JAX, "
                              "NumPy), start-up", description=__doc__.splitlines()[0])
    _configure(p)
    return p


def run(args) -> int:
    from taifric.bench import suite
    suite.run_all(out=args.out, quick=args.quick, only=args.only)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="taifric bench", description=__doc__.splitlines()[0])
    _configure(p)
    args = p.parse_args(argv)
    return int(args.func(args) or 0)
