"""Shared by the demos: ``--smoke`` (tiny, seconds) and ``--out`` (default renders/)."""
import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # run from a checkout without installing
os.environ.setdefault("MPLBACKEND", "Agg")


def arguments(doc):
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help="tiny run (seconds), for CI")
    p.add_argument("--out", default=os.path.join(os.path.dirname(HERE), "renders"), help="output folder")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    import taifric
    taifric.init()
    return args


def path(args, name):
    return os.path.join(args.out, name)


def report(*timings):
    for t in timings:
        print(t.summary())


def save(fig, file_name):
    fig.savefig(file_name)
    print(f"{file_name}: {os.path.getsize(file_name) / 1024:.0f} KiB")
