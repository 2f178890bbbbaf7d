"""python -m benchmarks.stability: the same as ``python -m taifric.bench.stability``."""
import runpy

runpy.run_module("taifric.bench.stability", run_name="__main__")
