"""The record columns ``contacts`` and ``contact_load`` (for pictures: taifric.render.frames).

Both engines record the same bits (the register engine's tally visitor and kernels_v1's loop
do the same operations in the same order); the counts are those of an independent NumPy
geometry (δ > 0 against every wall semicircle and pair at the recorded positions); a
particle's load is Σ |K δ + η (v_j − v_i)·n| over its contacts (MODEL.md eq. 1), checked
against the same geometry with the recorded velocities.
"""
import numpy as np
import pytest

import taifric as tf
from taifric import kernels

RECORD = ("position", "velocity", "X", "wall_velocity", "contacts", "contact_load")


def _run(scenes, engine, **kw):
    sim = tf.Simulation(scenes, tf.Protocol(t_end=kw.pop("t_end", 6.0)), record=RECORD, record_every=0.1, **kw)
    if engine == "general":
        old = kernels._general(sim.features)
        sim._advance, sim._probe = old["advance"], old["probe"]
    return sim.run()


def _numpy_tally(scene, pos, vel, X, wall_v):
    """Counts and Σ|f_n| of one record row from the walls' semicircles (NumPy, δ > 0)."""
    n = scene.particles
    L = scene.length
    r1 = scene.particle_radius
    K, eta = scene.stiffness, scene.damping
    count = np.zeros(n)
    load = np.zeros(n)
    for w, wall in enumerate(scene.walls()):
        c = np.asarray(wall.centres, float)
        cy = np.asarray(wall.heights, float) + (scene.height if w else 0.0)
        rr = np.asarray(wall.radii, float)
        shift = scene.upper_offset + X if w else 0.0
        for i in range(n):
            for image in (-2, -1, 0, 1, 2):
                cx = 1.0 + c + shift + image * L
                d = np.stack([pos[i, 0] - cx, pos[i, 1] - cy], 1)
                dist = np.hypot(d[:, 0], d[:, 1])
                delta = r1 + rr - dist
                hit = delta > 0
                rel = np.array([wall_v * w, 0.0]) - vel[i]
                fn = K * delta[hit] + eta * ((d[hit] / dist[hit, None]) @ rel)
                count[i] += hit.sum()
                load[i] += np.abs(fn).sum()
    for i in range(n):
        for j in range(i + 1, n):
            d = pos[i] - pos[j]
            d[0] -= L * np.round(d[0] / L)
            dist = np.hypot(*d)
            delta = 2 * r1 - dist
            if delta > 0:
                fn = abs(K * delta + eta * (d / dist) @ (vel[j] - vel[i]))
                count[[i, j]] += 1
                load[[i, j]] += fn
    return count, load


@pytest.mark.parametrize("n, integrator, clamp", [(1, "rk4", False), (2, "rk4-event", True), (2, "verlet", False),
                                                  (10, "rk4", False)])
def test_both_engines_record_the_same_contact_bits(n, integrator, clamp):
    scenes = [tf.Scene(particles=n, height=1.55 if n > 1 else 1.64, velocity=0.05, clamp=clamp),
              tf.Scene(particles=n, height=1.5, velocity=0.05, clamp=clamp)]
    t_end = 3.0 if n == 10 else 6.0
    a = _run(scenes, "registers", integrator=integrator, t_end=t_end)
    b = _run(scenes, "general", integrator=integrator, t_end=t_end)
    for q in ("contacts", "contact_load"):
        assert np.array_equal(a.series[q], b.series[q]), q
    assert a.series["contacts"].max() >= 1  # the runs have contacts to record


def test_contact_counts_and_loads_match_an_independent_geometry():
    """N = 2 with rk4 (contacts are δ > 0): every record row's counts equal the NumPy count,
    and the loads agree to rounding (1e-9 relative)."""
    scene = tf.Scene(particles=2, height=1.5, velocity=0.05)
    res = _run([scene], "registers", integrator="rk4")
    T = len(res.times)
    pos = res.series["position"][0].reshape(T, 2, 2)
    vel = res.series["velocity"][0].reshape(T, 2, 2)
    seen = 0
    for k in range(T):
        c, ld = _numpy_tally(scene, pos[k], vel[k], res.series["X"][0, k, 0], res.series["wall_velocity"][0, k, 0])
        assert np.array_equal(res.series["contacts"][0, k], c), k
        assert np.allclose(res.series["contact_load"][0, k], ld, rtol=1e-9, atol=1e-12), k
        seen += int(c.sum())
    assert seen > T  # on average more than one contact per row: the check compared something
