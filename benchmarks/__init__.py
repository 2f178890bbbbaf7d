"""Compatibility shim: the benchmark suite moved into the package, ``taifric.bench``.

``python -m benchmarks`` (from a checkout) still runs it; prefer ``taifric bench``.
"""
