"""The register-local engine against the former engine (kernels_v1): the same bits.

Both perform the same floating-point operations in the same order (Taichi runs with
fast_math off, so LLVM may not reorder or fuse them), so every state, accumulator, record
and collision event must be bitwise equal, for N = 1, 2, 10, every integrator and drive,
tangential history with rotation, the clamp, the contact lever arm, schedules and the
cell-table wall lookup. Runs are short: the engines are compared, not the physics.
"""
import dataclasses

import numpy as np
import pytest

import taifric as tf
from taifric import kernels
from taifric import layout as Lo

ALL_RECORDS = ("F", "N", "X", "wall_velocity", "pull", "energy", "position", "velocity", "angle", "spin", "gap",
               "contacts", "contact_load")


def _pair(scenes, protocol, general_walls=False, **kw):
    """The same Simulation twice: register engine and former engine."""
    sims = []
    for engine in ("registers", "general"):
        sim = tf.Simulation(scenes, protocol, record=ALL_RECORDS, **kw)
        if general_walls:
            sim.features = dataclasses.replace(sim.features, regular_walls=False)
            fresh = kernels.build(sim.features)
            sim._advance, sim._probe = fresh["advance"], fresh["probe"]
        if engine == "general":
            old = kernels._general(sim.features)
            sim._advance, sim._probe = old["advance"], old["probe"]
        sims.append(sim)
    return sims


def _assert_same_bits(a, b):
    ra, rb = a.run(), b.run()
    assert np.array_equal(a.y[:, Lo.S_STATE], b.y[:, Lo.S_STATE])
    for name in ("acc", "ist", "fst", "active"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.xi[:, Lo.S_STATE], b.xi[:, Lo.S_STATE])
    for q in ALL_RECORDS:
        assert np.array_equal(ra.series[q], rb.series[q]), q
    assert all(np.array_equal(x, y) for x, y in zip(ra.events, rb.events))
    assert ra.status == rb.status
    return ra


def _scene(n, **kw):
    kw.setdefault("height", 1.64 if n == 1 else 1.55)
    kw.setdefault("velocity", 0.05)
    return tf.Scene(particles=n, **kw)


DRIVES = {"velocity": {}, "force": dict(force=0.05), "spring": dict(wall_mass=5.0, spring=5.0)}


@pytest.mark.parametrize("n", [1, 2, 10])
@pytest.mark.parametrize("integrator", ["rk4-event", "rk4", "verlet"])
def test_register_engine_gives_the_former_engines_bits(n, integrator):
    """Every N and integrator, each with one of the drives (a Latin square: every drive meets
    every N and every integrator), two replicas with different heights."""
    drive = list(DRIVES)[([1, 2, 10].index(n) + ["rk4-event", "rk4", "verlet"].index(integrator)) % 3]
    scenes = [_scene(n, drive=drive, **DRIVES[drive]), _scene(n, drive=drive, height=1.5, **DRIVES[drive])]
    t_end = 4.0 if n == 10 else 10.0
    a, b = _pair(scenes, tf.Protocol(t_end=t_end), integrator=integrator, collisions=n > 1)
    res = _assert_same_bits(a, b)
    assert res.status == ["ok", "ok"]
    assert np.all(np.isfinite(res.F_mean))


@pytest.mark.parametrize("n, integrator, lever", [(1, "rk4-event", "radius"), (2, "rk4-event", "contact"),
                                                 (1, "rk4", "contact"), (2, "rk4", "radius"),
                                                 (1, "verlet", "radius"), (2, "verlet", "contact")])
def test_tangential_history_rotation_clamp_and_lever_give_the_same_bits(n, integrator, lever):
    """K_t > 0 with rotation: ξ in the register engine's local history entries (taifric.history)
    against the former engine's ndarray slots, every integrator, both levers (a Latin square),
    N = 1 and 2. The wall slides 3 periods, so entries are retired and taken in again."""
    scenes = [_scene(n, kt=42.0, eta_t=8.0, rotation=True, clamp=True, lever=lever, velocity=0.3),
              _scene(n, kt=20.0, eta_t=4.0, rotation=True, clamp=True, lever=lever, height=1.6)]
    a, b = _pair(scenes, tf.Protocol(t_end=10.0), integrator=integrator, collisions=n > 1)
    res = _assert_same_bits(a, b)
    assert np.any(a.xi[:, Lo.S_STATE] != 0.0)  # the history was exercised
    if n > 1:
        assert any(len(e) for e in res.events)  # the pair met: the collision log was exercised


def test_history_entries_per_disc_and_wall():
    """One wall lookup lists floor(2 reach / period) + 1 semicircles: 2 for the default discs
    (reach 0.425 + 0.05 + 0.5 of a period), the cell table's width for irregular walls."""
    from taifric.history import history_slots
    sim = tf.Simulation(_scene(1, kt=42.0), tf.Protocol(t_end=1.0))
    assert history_slots(sim.tables["geom"], sim.tables["cells"], True) == 2
    assert history_slots(sim.tables["geom"], sim.tables["cells"], False) == sim.tables["cells"].shape[2]


def test_schedules_and_the_cell_table_give_the_same_bits():
    """Stages of a velocity and η_t schedule, one particle without pairs, walls looked up
    through the cell table (the path of irregular walls)."""
    scenes = [_scene(1, velocity=(0.05, 0.1, 0.02), eta_t=(0.0, 3.0, 1.0))]
    proto = tf.Protocol(stage_duration=3.0)
    a, b = _pair(scenes, proto, general_walls=True)
    assert not a.features.regular_walls
    _assert_same_bits(a, b)


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_chunks_do_not_change_the_register_engines_bits(integrator):
    """State written back at the end of a call: chunk boundaries (and so resume) change nothing."""
    scene = _scene(2, kt=42.0, eta_t=8.0, rotation=True, clamp=True, lever="contact")  # kernels shared above
    whole = tf.Simulation(scene, tf.Protocol(t_end=6.0), integrator=integrator, record=ALL_RECORDS,
                          collisions=True)
    pieces = tf.Simulation(scene, tf.Protocol(t_end=6.0), integrator=integrator, record=ALL_RECORDS,
                           collisions=True)
    whole.run()
    for k in range(1, 8):
        pieces.advance(k * pieces.n_steps // 7 + 3)
    pieces.advance(pieces.n_steps)
    assert np.array_equal(whole.y[:, Lo.S_STATE], pieces.y[:, Lo.S_STATE])
    assert np.array_equal(whole.y[:, Lo.S_K1], pieces.y[:, Lo.S_K1])  # Verlet's stored dy/dt
    assert np.array_equal(whole.xi[:, Lo.S_STATE], pieces.xi[:, Lo.S_STATE])  # ξ written back per call
    assert np.array_equal(whole.xi[:, Lo.S_K1], pieces.xi[:, Lo.S_K1])  # and Verlet's stored dξ/dt
    assert np.array_equal(whole.acc, pieces.acc)


@pytest.mark.validate
@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_ten_particles_compiled_in_give_the_general_paths_bits(integrator):
    """N = 10 above the compiled-in limit, forced into the register engine (minutes of compile)."""
    scenes = [_scene(10, height=1.3), _scene(10, height=1.35)]
    a, b = _pair(scenes, tf.Protocol(t_end=2.0), integrator=integrator, collisions=True)
    forced = kernels._registers_for(a.features)
    a._advance, a._probe = forced["advance"], forced["probe"]
    _assert_same_bits(a, b)


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_velocity_noise_gives_the_same_bits_in_both_engines(integrator):
    """White noise with rotation (kicks on v and ω, Verlet's refreshed derivative), one replica
    at σ = 0 beside a noisy one: the same draws added in the same order in both engines."""
    scenes = [_scene(2, noise=1e-3, eta_t=8.0, rotation=True, seed=3),
              _scene(2, noise=0.0, eta_t=8.0, rotation=True, height=1.6)]
    a, b = _pair(scenes, tf.Protocol(t_end=6.0), integrator=integrator, collisions=True)
    res = _assert_same_bits(a, b)
    assert a.features.noise and np.all(np.isfinite(res.stage_temperature))


# ---------------------------------------------------------------------------- N a run-time number
RUNTIME_NS = (3, 5, 10)
#: N served by the run-time-N kernel of capacity 64 (kernels.RUNTIME_CAPACITIES)
LARGE_RUNTIME_N = 20


def _runtime_engine(sim):
    """Run ``sim`` on the register engine of run-time N (the one kernel for every N of its
    features; build() gives it for N > MAX_COMPILED_PARTICLES, forced here for N = 3 too)."""
    engine = kernels._registers_for(kernels.run_time_features(sim.features))
    if sim.features.particles > kernels.MAX_COMPILED_PARTICLES[sim.features.integrator]:
        assert kernels.build(sim.features) is engine
    sim._advance, sim._probe = engine["advance"], engine["probe"]
    return sim


def test_the_engine_for_each_particle_count():
    """N <= MAX_COMPILED_PARTICLES compiled in, then one run-time-N engine up to each of
    RUNTIME_CAPACITIES (16, then the small-N engine's 64), above it the general engine (no kernel
    is compiled here)."""
    small, large = kernels.RUNTIME_CAPACITIES
    assert large == kernels.RUNTIME_MAX_PARTICLES == tf.simulation.SMALL_ENGINE_MAX_PARTICLES
    for integrator, compiled in kernels.MAX_COMPILED_PARTICLES.items():
        f = kernels.Features(integrator=integrator, pairs=True)
        at = {n: kernels.build(dataclasses.replace(f, particles=n)) for n in
              (compiled, compiled + 1, small, small + 1, large, large + 1)}
        runtime = {c: kernels._registers_for(dataclasses.replace(f, particles=0, capacity=c)) for c in (small, large)}
        assert at[compiled] is kernels._registers_for(dataclasses.replace(f, particles=compiled))
        assert at[compiled + 1] is runtime[small] and at[small] is runtime[small]
        assert at[small + 1] is runtime[large] and at[large] is runtime[large] and runtime[small] is not runtime[large]
        assert at[large + 1] is kernels._general(dataclasses.replace(f, particles=large + 1))
        spring = dataclasses.replace(f, tangential=True, tangential_spring=True)
        assert kernels.build(dataclasses.replace(spring, particles=small)) is kernels._registers_for(
            dataclasses.replace(spring, particles=0, capacity=small))
        assert kernels.build(dataclasses.replace(spring, particles=small + 1)) is kernels._general(
            dataclasses.replace(spring, particles=small + 1))
    with pytest.raises(ValueError, match="capacity"):
        kernels.Model(kernels.Features(particles=0, capacity=20))


#: (integrator, drive): a Latin square by default (each integrator and each drive once: three
#: kernels), the other six pairs behind the validate marker (each pair compiles its own kernel)
_LATIN = {("rk4-event", "velocity"), ("rk4", "force"), ("verlet", "spring")}
_INTEGRATOR_DRIVE = [pytest.param(i, d, marks=() if (i, d) in _LATIN else pytest.mark.validate)
                     for i in ("rk4-event", "rk4", "verlet") for d in DRIVES]


@pytest.mark.parametrize("integrator, drive", _INTEGRATOR_DRIVE)
def test_runtime_particle_engine_gives_the_former_engines_bits(integrator, drive):
    """N = 3, 5, 10 through one kernel (N a run-time number), 20 through the next, every integrator and drive,
    normal forces, the collision log and every record on, two replicas."""
    met = []
    for n in RUNTIME_NS + (LARGE_RUNTIME_N,):
        scenes = [_scene(n, drive=drive, height=1.3, **DRIVES[drive]),
                  _scene(n, drive=drive, height=1.36, **DRIVES[drive])]
        a, b = _pair(scenes, tf.Protocol(t_end=3.0), integrator=integrator, collisions=True)
        res = _assert_same_bits(_runtime_engine(a), b)
        assert res.status == ["ok", "ok"], n
        met.append(any(len(e) for e in res.events))
    if drive == "velocity":  # (the force and spring drives start the wall at rest: no pair meets in 3 t.u.)
        assert any(met)  # pairs met: the log and pair forces were exercised


@pytest.mark.parametrize("integrator, lever", [("rk4-event", "contact"), ("rk4", "radius"), ("verlet", "contact")])
def test_runtime_particle_engine_tangential_history_rotation_clamp_and_lever(integrator, lever):
    """K_t > 0 with rotation, the clamp and a lever: ξ in the history entries of the state's N
    (their loops run over N's entries only), N = 3, 5, 10 through one kernel (above 16 discs
    tangential springs run on the general engine: test_the_engine_for_each_particle_count)."""
    met = []
    for n in RUNTIME_NS:
        scenes = [_scene(n, kt=42.0, eta_t=8.0, rotation=True, clamp=True, lever=lever, velocity=0.3, height=1.3,
                         perturb=0.1, seed=2),  # displaced from the valleys: pairs meet
                  _scene(n, kt=20.0, eta_t=4.0, rotation=True, clamp=True, lever=lever, height=1.36)]
        a, b = _pair(scenes, tf.Protocol(t_end=4.0), integrator=integrator, collisions=True)
        res = _assert_same_bits(_runtime_engine(a), b)
        assert np.any(a.xi[:, Lo.S_STATE] != 0.0), n  # the history was exercised
        met.append(any(len(e) for e in res.events))
    assert any(met)  # pairs met: pair ξ and the collision log were exercised


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_runtime_particle_engine_chunks_and_noise(integrator):
    """N = 5, 10 (run-time N): chunk boundaries change no bit (so resume does not: the state and
    ξ are written back per call), with K_t and rotation; then white noise with η_t and
    rotation against the former engine."""
    scene = _scene(5, kt=42.0, eta_t=8.0, rotation=True, clamp=True, lever="contact", height=1.3)
    sims = [_runtime_engine(tf.Simulation(scene, tf.Protocol(t_end=4.0), integrator=integrator,
                                          record=ALL_RECORDS, collisions=True)) for _ in range(2)]
    whole, pieces = sims
    whole.run()
    for k in range(1, 6):
        pieces.advance(k * pieces.n_steps // 5 + 3)
    pieces.advance(pieces.n_steps)
    for slot in (Lo.S_STATE, Lo.S_K1):
        assert np.array_equal(whole.y[:, slot], pieces.y[:, slot])
        assert np.array_equal(whole.xi[:, slot], pieces.xi[:, slot])
    assert np.array_equal(whole.acc, pieces.acc)
    for n in (5, 10):
        scenes = [_scene(n, noise=1e-3, eta_t=8.0, rotation=True, seed=3, height=1.3),
                  _scene(n, noise=0.0, eta_t=8.0, rotation=True, height=1.36)]
        a, b = _pair(scenes, tf.Protocol(t_end=3.0), integrator=integrator, collisions=True)
        res = _assert_same_bits(_runtime_engine(a), b)
        assert a.features.noise and np.all(np.isfinite(res.stage_temperature))
