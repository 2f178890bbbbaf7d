"""Measured stability limit of each integrator for the paper's contact law.

For each integrator, dt is raised on a fine geometric grid until a test fails:
  wall:  a head-on particle-wall collision at speed 1 must not gain energy (|v_out| < |v_in|)
  pair:  a head-on particle-particle collision at relative speed 1 must not gain energy
  run:   two particles at h = 1.46, v = 0.03 for 200 time units stay finite and within the
         overlap guard (the engine's own stability check is switched off for this scan).
The limit is reported as dt and as a multiple of 1/ω0 = sqrt(m_eff / K) of the pair
contact (m_eff = m/2), the stiffest one. Run: python -m taifric.bench.stability
"""
import math
import sys

import numpy as np


def _scan(integrator, make_run, grid):
    last_ok = None
    for dt in grid:
        try:
            ok = make_run(integrator, dt)
        except Exception as exc:  # a refused or broken run counts as unstable
            print(f"  {integrator} dt={dt:.4g}: {type(exc).__name__}: {exc}", file=sys.stderr)
            ok = False
        if not ok:
            return last_ok, dt
        last_ok = dt
    return last_ok, None


def measure(grid=None, quiet=False):
    import taifric as tf
    from taifric import integrators, simulation

    import warnings
    warnings.simplefilter("ignore")
    tf.init()
    # lift the engine's refusal while scanning
    saved = dict(integrators.STABILITY_FACTOR)
    for k in simulation.STABILITY_FACTOR:
        simulation.STABILITY_FACTOR[k] = 1e9
    grid = grid or list(np.geomspace(2e-3, 0.06, 60))

    def wall(integrator, dt):
        ini = tf.InitialState.make([[1.0, 0.93]], [[0.0, -1.0]])
        scene = tf.Scene(particles=1, height=3.0, velocity=0.0, initial=ini)
        t_end = dt * math.ceil(0.3 / dt)
        res = tf.Simulation(scene, tf.Protocol(t_end=t_end), dt=dt, integrator=integrator,
                            overlap_limit=10.0).run()
        s = res.final_state[0]
        return res.status[0] == "ok" and math.hypot(s[2], s[3]) < 1.0

    def pair(integrator, dt):
        ini = tf.InitialState.make([[1.4, 1.25], [2.26, 1.25]], [[0.5, 0.0], [-0.5, 0.0]])
        scene = tf.Scene(particles=2, height=2.5, velocity=0.0, initial=ini)
        t_end = dt * math.ceil(0.5 / dt)
        res = tf.Simulation(scene, tf.Protocol(t_end=t_end), dt=dt, integrator=integrator,
                            overlap_limit=10.0).run()
        s = res.final_state[0]
        ke = 0.5 * ((s[2] ** 2 + s[3] ** 2) + (s[8] ** 2 + s[9] ** 2))
        return res.status[0] == "ok" and ke <= 0.25 + 1e-12

    def run(integrator, dt):
        scene = tf.Scene(particles=2, height=1.46, velocity=0.03)
        t_end = dt * math.ceil(200 / dt)
        res = tf.Simulation(scene, tf.Protocol(t_end=t_end), dt=dt, integrator=integrator).run()
        return res.status[0] == "ok"

    scene = tf.Scene(particles=2)
    unit = math.sqrt(scene.mass / 2 / scene.stiffness)
    rows = []
    try:
        for integrator in tf.simulation.INTEGRATORS:
            row = {"integrator": integrator}
            for name, fn in (("wall", wall), ("pair", pair), ("run", run)):
                ok, bad = _scan(integrator, fn, grid)
                row[name] = ok
            limit = min(v for k, v in row.items() if k != "integrator" and v is not None)
            row["limit"] = limit
            row["factor"] = limit / unit
            rows.append(row)
            if not quiet:
                print(f"{integrator:10s} wall {row['wall']:.4g}  pair {row['pair']:.4g}  run {row['run']:.4g}"
                      f"  -> dt_max {limit:.4g} = {row['factor']:.3f} sqrt(m/2K)", flush=True)
    finally:
        simulation.STABILITY_FACTOR.update(saved)
    return rows, unit


if __name__ == "__main__":
    import argparse
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # no options: --help, or a one-line error
    rows, unit = measure()
    print(f"\nunit sqrt(m/(2K)) = {unit:.5g}")
    sys.exit(0)
