"""Walls, periodic box, minimum image, critical and trough heights."""
import math

import numpy as np
import pytest

import taifric as tf
from conftest import free_scene, run
from taifric.geometry import Wall, build_wall_tables, critical_height, trough_height


def test_critical_height_uses_r1_plus_r2():
    assert critical_height() == pytest.approx(0.925 + math.sqrt(0.925 ** 2 - 0.25), rel=1e-12)
    assert critical_height() == pytest.approx(1.7032, abs=1e-4)
    assert trough_height() == pytest.approx(0.7783, abs=1e-4)


def test_cell_table_lists_at_most_two_semicircles_per_wall_for_the_paper_walls():
    lower = Wall.regular(1.0)
    t = build_wall_tables(lower, lower, 1.0, reach=0.425)
    # particle in [0, 0.25): the semicircle at 0 and its image at 1
    assert t["cell_count"].max() == 2
    t10 = build_wall_tables(Wall.regular(10.0), Wall.regular(10.0), 10.0, reach=0.425)
    assert t10["cell_count"].max() == 2


def _brute_force_cell_lists(wall, L, n_cells, cw, reach, max_shift):
    """The definition: every cell against every image of every semicircle."""
    lists = []
    for a in range(n_cells):
        lo, hi = a * cw, (a + 1) * cw
        lists.append([(k, shift) for k in range(wall.count) for shift in range(-max_shift, max_shift + 1)
                      if max(lo - (wall.centres[k] + shift * L), (wall.centres[k] + shift * L) - hi, 0.0)
                      <= reach + wall.radii[k]])
    return lists


@pytest.mark.parametrize("L", [1.0, 1.5, 2.0, 7.0, 40.0])
def test_cell_table_is_every_image_within_reach_of_each_cell_in_scan_order(L):
    """The table built image by image (linear in L) equals the cell-by-semicircle definition,
    entry for entry and in order, on irregular walls (random centres, offsets and radii)."""
    rng = np.random.default_rng(int(L * 10))
    n = max(1, int(L * 1.3))
    lower = Wall(tuple(sorted(rng.uniform(0, L, n))), tuple(rng.uniform(-0.1, 0.1, n)), tuple(rng.uniform(0.2, 0.6, n)))
    upper = Wall.regular(L, period=L / max(1, int(L)))
    reach = 0.5
    t = build_wall_tables(lower, upper, L, reach)
    cw = t["cell_width"]
    n_cells = t["cell_count"].shape[1]
    max_shift = int(math.ceil((reach + t["wall"][:, :, 2].max()) / L)) + 1
    for w, wall in enumerate((lower, upper)):
        expected = _brute_force_cell_lists(wall, L, n_cells, cw, reach, max_shift)
        for a in range(n_cells):
            got = [tuple(e) for e in t["cells"][w, a, :t["cell_count"][w, a]].tolist()]
            assert got == expected[a], (w, a)


def test_box_length_must_be_whole_number_of_periods():
    with pytest.raises(tf.ParameterError, match="box_length"):
        tf.Scene(particles=1, box_length=1.5)


def test_particle_resting_in_a_lower_trough_sits_at_the_trough_height():
    """Landing slowly between two semicircles, the particle stops at y = √((r1+r2)² − r2²)."""
    scene = free_scene([[1.5, 0.80]], [[0.0, -0.01]], height=2.6)
    res = run(scene, 6.0, record=("position",), record_every=0.001)
    y = res.series["position"][0, :, 1]
    x = res.series["position"][0, :, 0]
    assert y.min() == pytest.approx(trough_height(), abs=5e-4)
    assert np.allclose(x, 1.5, atol=1e-12)     # symmetric trough: no sideways force
    assert abs(res.final_state[0, 3]) < 0.01 * 0.05   # e ≈ 0.025: it practically stays


def test_unwrapped_x_runs_on_across_the_box_edge():
    """Free flight at mid-gap: x̃ grows without reset; walls stay out of reach."""
    scene = free_scene([[1.2, 1.25]], [[1.0, 0.0]], height=2.5)
    res = run(scene, 3.0)
    assert res.final_state[0, 0] == pytest.approx(4.2, abs=1e-12)
    assert res.final_state[0, 1] == pytest.approx(1.25, abs=1e-12)


def test_pair_touching_across_the_periodic_boundary_collides_by_minimum_image():
    """Particles at x = 1.3 and 2.4 in a box [1, 3) are 1.1 apart inside the box but 0.9
    apart through its edge; moving apart inside the box (toward each other through the
    edge) at relative speed 1 they touch at t = 0.05 (the pair contact is overdamped)."""
    scene = free_scene([[1.3, 1.25], [2.4, 1.25]], [[-0.5, 0.0], [0.5, 0.0]], height=2.5)
    res = run(scene, 0.3, collisions=True, dt=1e-3)
    ev = res.events[0]
    assert ev[0, 2] == 1 and ev[0, 0] == pytest.approx(0.05, abs=1e-9)
    s = res.final_state[0]
    assert s[2] + s[8] == pytest.approx(0.0, abs=1e-14)        # momentum
    assert abs(s[2] - s[8]) < 0.2                              # the collision took the relative speed


def test_unequal_wall_periods_are_only_another_table():
    scene = tf.Scene(particles=2, height=1.6, box_length=2.0, upper_wall_period=0.5, velocity=0.05)
    a = run(scene, 20.0)
    fine = tf.Simulation(scene, tf.Protocol(t_end=20.0), dt=a.run["dt"] / 2).run()
    assert a.status == fine.status == ["ok"]
    # converged in dt, and the upper wall of period 0.5 (twice the semicircles) carries load
    assert a.F_mean[0] == pytest.approx(fine.F_mean[0], rel=1e-4, abs=1e-6)
    assert a.N_mean[0] == pytest.approx(fine.N_mean[0], rel=1e-4) and a.N_mean[0] > 0


def test_cell_table_lookup_agrees_with_the_regular_wall_lookup():
    """The same scene through the general cell-table path (irregular walls) and the
    compiled-in floor() path for regular walls: the same trajectory to round-off."""
    import dataclasses

    from taifric.kernels import build

    scene = tf.Scene(particles=2, height=1.5, velocity=0.05, kt=42.0, eta_t=8.0, rotation=True)
    proto = tf.Protocol(t_end=30.0, average_from=10.0)
    fast = tf.Simulation(scene, proto, collisions=True)
    table = tf.Simulation(scene, proto, collisions=True)
    assert fast.features.regular_walls
    table.features = dataclasses.replace(table.features, regular_walls=False)
    table._advance = build(table.features)["advance"]
    a, b = fast.run(), table.run()
    assert np.allclose(a.final_state, b.final_state, rtol=0, atol=1e-9)
    assert a.F_mean[0] == pytest.approx(b.F_mean[0], rel=1e-9)
    assert len(a.events[0]) == len(b.events[0])


def test_irregular_walls_are_detected():
    from taifric.geometry import Wall, build_wall_tables
    rough = Wall(centres=(0.0, 0.4, 1.3), heights=(0.0, 0.1, -0.05), radii=(0.5, 0.3, 0.45))
    assert not build_wall_tables(rough, Wall.regular(2.0), 2.0, reach=0.475)["regular"]
    assert build_wall_tables(Wall.regular(2.0), Wall.regular(2.0, 0.5), 2.0, reach=0.475)["regular"]


@pytest.mark.parametrize("regular", [True, False])
def test_shifting_each_particle_by_its_own_whole_number_of_boxes_changes_nothing(regular):
    """x̃_1 + 3L and x̃_2 − 2L are the same physical state: the walls see the wrapped x (box wrap,
    both lookups) and the pair its minimum image. The trajectories agree to round-off, up to the
    shifts, through wall contacts, pair collisions and a rotating tangential contact."""
    import dataclasses

    from taifric.kernels import build

    L = 2.0
    start = np.array([[1.05, 0.73], [2.102, 0.73]])
    shifts = np.array([3 * L, -2 * L])
    results = []
    for offset in (np.zeros(2), shifts):
        pos = start + np.stack([offset, np.zeros(2)], axis=1)
        scene = tf.Scene(particles=2, height=1.46, velocity=0.03, kt=42.0, eta_t=8.39, rotation=True,
                         initial=tf.InitialState.make(pos, [[-0.05, -0.05]] * 2))
        sim = tf.Simulation(scene, tf.Protocol(t_end=30.0, average_from=5.0), record=("position", "gap"),
                            record_every=0.5, collisions=True)
        if not regular:
            sim.features = dataclasses.replace(sim.features, regular_walls=False)
            sim._advance = build(sim.features)["advance"]
        results.append(sim.run())
    a, b = results
    xa, xb = a.series["position"][0], b.series["position"][0]
    assert np.allclose(xb[:, 0::2] - shifts, xa[:, 0::2], rtol=0, atol=1e-8)
    assert np.allclose(xb[:, 1::2], xa[:, 1::2], rtol=0, atol=1e-8)
    assert np.allclose(a.series["gap"], b.series["gap"], rtol=0, atol=1e-8)
    assert a.F_mean[0] == pytest.approx(b.F_mean[0], rel=1e-8) and abs(a.F_mean[0]) > 0.1
    assert len(a.events[0]) == len(b.events[0]) > 0   # the pair did collide
