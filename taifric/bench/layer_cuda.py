"""Many-disc engine on CUDA: ns per particle-step for N = 10^3 … 10^5 (discs in parallel).

    python3.11 -m taifric.bench.layer_cuda [--sizes 1000,10000,100000] [--out renders/bench/LAYER-CUDA.md]

Without a CUDA device it refuses in one line (exit status 2). Same scene as taifric/bench/layer.py
(L = N/4, h = 5, v = 0.05, dt = 2.5e-4); float64.
"""
from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="1000,10000,100000")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--out", default=os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                 "renders", "bench", "LAYER-CUDA.md"))
    args = p.parse_args(argv)
    import ctypes.util
    if ctypes.util.find_library("cuda") is None:
        print("taifric.bench.layer_cuda: no CUDA driver (libcuda) on this machine; run it where a GPU is",
              file=sys.stderr)
        return 2
    import taifric as tf
    try:
        tf.init(arch="cuda")
    except tf.ParameterError as exc:
        print(f"taifric.bench.layer_cuda: {exc}", file=sys.stderr)
        return 2
    from taifric.bench.layer import DT, layer_scene
    from taifric.layer import LayerSimulation
    lines = ["# Many-disc engine on CUDA", "", "| N | steps per launch | ns per particle-step |", "| --- | --- | --- |"]
    for n in (int(v) for v in args.sizes.split(",")):
        scene, *_ = layer_scene(n)
        for spl in (1, 16):
            sim = LayerSimulation(scene, tf.Protocol(t_end=(3 * args.steps + 200) * DT), dt=DT, parallel="discs",
                                  steps_per_launch=spl)
            sim.advance(100)
            ti_sync()
            t0 = time.perf_counter()
            sim.advance(100 + args.steps)
            ti_sync()
            ns = (time.perf_counter() - t0) / args.steps / n * 1e9
            lines.append(f"| {n} | {spl} | {ns:.2f} |")
            print(lines[-1], flush=True)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    return 0


def ti_sync():
    import taichi as ti
    ti.sync()


if __name__ == "__main__":
    sys.exit(main())
