"""taifric's benchmark suite (issues 5, 9), shipped with the package so that it runs from any install:

    taifric bench [--quick] [--out renders/bench] [--only SECTION ...]
    python -m taifric.bench ...            (the same)

Sections run in fresh worker processes (``taifric.bench.worker``). The peers
(``taifric.bench.peers``: C, Numba, NumPy, NVIDIA Warp, JAX) that need a compiler or an
optional package are skipped with a one-line note when it is missing.
"""
