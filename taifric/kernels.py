"""The compiled engine: ``build(features)`` → the ``advance`` and ``probe`` kernels of a model.

One call of ``advance(state, step_begin, step_end, rec, rec_first)`` moves every running
replica of an :class:`~taifric.state.EngineState` from step ``step_begin`` to ``step_end``.
The outermost loop runs over replicas (one replica per task: see ``REPLICA_BLOCK``); a
replica's state lives in local variables (registers) for the whole call and is written
back once at its end. Up to ``MAX_COMPILED_PARTICLES`` N is compiled in, so every loop over
particles is unrolled; from there up to ``RUNTIME_MAX_PARTICLES`` (64) one kernel per Features
and capacity (``RUNTIME_CAPACITIES``: N up to 16, then up to 64) serves every N, its local vectors
sized for that capacity and its particle and pair loops run at run time (the same ``ti.func``s: :mod:`taifric.loops`). The order of one step is in
ARCHITECTURE.md ("One time step").

The pieces, each a module of ``ti.func``s taking the compile-time model ``m`` as a template:
:mod:`taifric.scan` (the contact scan and keys), :mod:`taifric.rhs` (the right-hand side),
:mod:`taifric.flags` (contact flags, collision log), :mod:`taifric.steppers` (rk4, verlet),
:mod:`taifric.event_rk4` (event-located RK4). Above ``RUNTIME_MAX_PARTICLES`` the former
engine, :mod:`taifric.kernels_v1` (state in ndarray slots, N a runtime number), serves;
all give the same bits.
"""

import contextlib
import dataclasses
import functools

import numpy as np
import taichi as ti

from . import history
from . import layout as Lo
from .event_rk4 import rk4_event_with
from .flags import Log, init_flags, sync_flags
from .loops import RunTimeRange
from .noise import kick_registers
from .rhs import Replica, _visitor, contact_tally, derivative, derivative_into, tally_visitor
from .runtime import compile_settings
from .scan import Geometry, pair_separation, wall_keys, wall_table
from .steppers import copy_xi, rk4, verlet, workspace

#: Iterations of the padded outer loop per replica. Taichi 1.7's CPU backend hands a
#: range-for to its threads in blocks; with a loop of only R iterations all of them
#: land in one block, on one thread. A loop of R * REPLICA_BLOCK iterations with
#: block_dim = REPLICA_BLOCK makes each replica its own block, so even R = 2 uses two
#: cores (measured: user/real 1.94 for R = 2, 2.0 for R = 8).
REPLICA_BLOCK = 1024

#: Largest N compiled into the register-local engine, per integrator (measured: ARCHITECTURE.md,
#: "State in registers": compile time grows steeply with the unrolled particle loops, most
#: for rk4-event); more particles, up to RUNTIME_MAX_PARTICLES, run on the same register
#: engine with N a run-time number (its particle loops run at run time: taifric.loops), one
#: kernel per capacity of RUNTIME_CAPACITIES; the same bits.
MAX_COMPILED_PARTICLES = {"rk4-event": 2, "rk4": 4, "verlet": 4}

#: The run-time-N kernels' capacities: their local vectors hold this many particles, the state's
#: N of them in use. A kernel of capacity 64 ran N = 10 1.16-1.19x slower than one of 16 (verlet,
#: rk4-event; rk4 the same) and N = 20-64 1.2-1.9x faster than the general engine (ARCHITECTURE.md),
#: so N up to 16 takes the first and N up to 64 (the small-N engine's largest scene) the second.
RUNTIME_CAPACITIES = (16, 64)

#: Largest N of the register engine with N a run-time number; more particles run on the general
#: engine (kernels_v1), with the same bits.
RUNTIME_MAX_PARTICLES = RUNTIME_CAPACITIES[-1]

#: Most tangential-history entries per (disc, wall) kept in registers (taifric.history): the
#: candidates of one wall lookup, 3 for the default discs; wider lookups (discs of several
#: wall periods) run on the general engine, with the same bits.
MAX_HISTORY_SLOTS = 8

vec2 = ti.math.vec2


@dataclasses.dataclass(frozen=True)
class Features:
    """Compile-time model choices. Two runs with equal features share compiled kernels."""

    integrator: str = "rk4-event"
    drive: str = "velocity"
    pairs: bool = False             # N > 1: particle-particle contacts
    tangential: bool = False        # any K_t or η_t nonzero
    tangential_spring: bool = False # any K_t nonzero: per-contact history ξ
    rotation: bool = False          # θ, ω evolve (else held at 0)
    clamp: bool = False             # normal force clamped at 0
    contact_lever: bool = False     # lever arm r - δ/2 instead of r
    collisions: bool = False        # log particle-pair contact events
    regular_walls: bool = True      # evenly spaced equal semicircles: lookup by floor()
    noise: bool = False             # some replica has σ > 0: white-noise kicks (taifric.noise)
    replica_block: int = REPLICA_BLOCK  # 1 on CUDA (a GPU thread per replica)
    particles: int = 1              # N (compiled in up to MAX_COMPILED_PARTICLES); 0: N a run-time number
    capacity: int = 0               # N a run-time number: the particles its local vectors hold (RUNTIME_CAPACITIES)


class Model:
    """What the ``ti.func``s read at compile time: the features, N, the history entries per
    (disc, wall) (``history_slots``, tangential springs only) and the local types.

    ``features.particles == 0``: N is a run-time number (``runtime``), at most ``n`` =
    ``features.capacity``; the local vectors hold ``n`` particles (the wall block after them,
    at ``wb``), the state's N of them in use, and the particle loops run at run time
    (``particles``, ``partners``: taifric.loops). Otherwise N = ``n`` is compiled in.
    """

    def __init__(self, f: Features, history_slots: int = 0):
        self.features = f
        self.runtime = int(f.particles) == 0
        if self.runtime and f.capacity not in RUNTIME_CAPACITIES:
            raise ValueError(f"capacity {f.capacity} of a run-time-N kernel: one of {RUNTIME_CAPACITIES}")
        self.n = int(f.capacity) if self.runtime else int(f.particles)
        self.pairs = bool(f.pairs) and self.n > 1
        self.tangential = f.tangential
        self.tangential_spring = f.tangential_spring
        self.rotation = f.rotation
        self.clamp = f.clamp
        self.contact_lever = f.contact_lever
        self.drive = f.drive
        self.dynamic_wall = f.drive != "velocity"
        self.regular = f.regular_walls
        self.event = f.integrator == "rk4-event"
        self.verlet = f.integrator == "verlet"
        self.noise = f.noise
        # contact flags are needed for rk4-event, tangential history resets and the collision log
        self.track = self.event or f.tangential or f.collisions
        self.wb = Lo.PARTICLE_STRIDE * self.n          # index of the wall block in y
        self.size = Lo.state_size(self.n)
        self.state_vector = ti.types.vector(self.size, float)
        self.particle_vector = ti.types.vector(self.n, float)
        self.ForceSum = ti.types.struct(force=vec2, torque=float, resistance=float, normal=float, deepest=float,
                                        elastic=float)
        self.Overlap = ti.types.struct(key=ti.i32, overlap=float)
        self.Crossing = ti.types.struct(key=ti.i32, frac=float, start=float, end=float)
        self.force_visitor = _visitor(self)
        # tangential history in registers (taifric.history): cap entries per (disc, wall), then pairs
        self.cap = int(history_slots) if f.tangential_spring else 0
        self.history_walls = 2 * self.n * self.cap
        self.history_entries = max(1, self.history_walls + (Lo.n_pairs(self.n) if self.pairs else 0))
        self.History = history.history_type(self)
        self.Tally = ti.types.struct(count=self.particle_vector, load=self.particle_vector)
        self.tally_visitor = tally_visitor(self)

    def particles(self, n):
        """The particles 0 .. N-1 of a loop ``for i in ti.static(m.particles(geo.n))``: unrolled
        (N = self.n compiled in) or at run time (n the state's N: taifric.loops)."""
        return RunTimeRange(0, n) if self.runtime else range(self.n)

    def partners(self, i, n):
        """The particles j > i (pairs i < j) of a loop ``for j in ti.static(m.partners(i, n))``."""
        return RunTimeRange(i + 1, n) if self.runtime else range(i + 1, self.n)

    def count(self, body):
        """N: compiled in, or the rows of the body ndarray [N, 3] (run time)."""
        return body.shape[0] if self.runtime else self.n


@functools.lru_cache(maxsize=None)
def build(features: Features):
    """Kernels for ``features`` (cached): {"advance": f(state, step_begin, step_end, rec,
    rec_first), "probe": f(state, out)}. N up to MAX_COMPILED_PARTICLES: compiled in; up to
    RUNTIME_MAX_PARTICLES: the register engine of run-time N (one kernel for all N up to each of
    RUNTIME_CAPACITIES); above: the general engine."""
    if features.particles > RUNTIME_MAX_PARTICLES or not _scalarized():
        return _general(features)
    if features.particles > MAX_COMPILED_PARTICLES[features.integrator]:
        run_time = run_time_features(features)
        if run_time.capacity > RUNTIME_CAPACITIES[0] and features.tangential_spring:
            # ξ of 64 discs' walls and 2016 pairs in local arrays: a cold compile of minutes
            # (rk4 with rotation: 114 s of CPU, light build) against kernels_v1's seconds
            return _general(features)
        return _registers_for(run_time)
    return _registers_for(features)


def run_time_features(features: Features) -> Features:
    """The features of the run-time-N kernel that serves ``features.particles`` discs: the
    smallest of RUNTIME_CAPACITIES that holds them."""
    capacity = next(c for c in RUNTIME_CAPACITIES if features.particles <= c)
    return dataclasses.replace(features, particles=0, capacity=capacity)


def _scalarized() -> bool:
    """Taichi's default real_matrix_scalarize=True (taifric.init keeps it). Under False (a
    benchmark's choice) Taichi 1.7 crashes compiling the register engine's local vectors and
    structs (segfault, measured), so the general engine serves."""
    from taichi.lang import impl
    return bool(getattr(impl.current_cfg(), "real_matrix_scalarize", True))


@functools.lru_cache(maxsize=None)
def _registers_for(features: Features):
    """The register engine for ``features`` whatever N (build() applies MAX_COMPILED_PARTICLES).
    With tangential springs the kernel is compiled for the history entries the state's walls
    need (taifric.history.history_slots); above MAX_HISTORY_SLOTS the general engine serves."""

    def kernel_for(state):
        if features.particles == 0 and state.n_particles > features.capacity:
            return None  # more particles than the local vectors hold
        slots = 0
        if features.tangential_spring:
            slots = history.history_slots(state.tab_geom, state.tab_cells, features.regular_walls)
            if slots > MAX_HISTORY_SLOTS:
                return None
        return _register_kernel(features, slots)

    def advance(state, step_begin, step_end, rec, rec_first):
        kernel = kernel_for(state)
        if kernel is None:
            return _general(features)["advance"](state, step_begin, step_end, rec, rec_first)
        with _compile_settings(features):
            kernel(*state.arrays(), rec, np.zeros((1, 4), state.y.dtype), *state.numbers(),
                   int(step_begin), int(step_end), int(rec_first), 0)

    def probe(state, out):
        kernel = kernel_for(state)
        if kernel is None:
            return _general(features)["probe"](state, out)
        # the same kernel in its probe mode: one kernel to compile or load at start-up
        with _compile_settings(features):
            kernel(*state.arrays(), np.zeros((1, 1, 1), state.y.dtype), out, *state.numbers(), 0, 0, 0, 1)

    return {"advance": advance, "probe": probe}


def _compile_settings(features: Features):
    """A tangential-spring kernel compiles without Taichi's CFG optimisation (its
    store-to-load forwarding and dead-store passes; LLVM's own optimisation stays on): they
    took most of its cold compile (reaching-definition analysis over the history entries'
    stores), measured 73 s -> 17-20 s of CPU for N = 2 rk4-event, the same bits, 2-10 %
    slower (ARCHITECTURE.md, "State in registers"). So does the kernel of run-time N (its
    stack arrays: N = 5 rk4-event 35.6 -> 6.2 s CPU, 0.50 -> 0.18 GB, the same speed; rk4
    N = 10 20.8 -> 3.6 s, 6 % slower; the same bits). Other kernels: as built."""
    if features.tangential_spring or features.particles == 0:
        return compile_settings(cfg_optimization=False)
    return contextlib.nullcontext()


@functools.lru_cache(maxsize=None)
def _register_kernel(features: Features, history_slots: int):
    return _build_registers(Model(features, history_slots), features.replica_block)["advance"]


@functools.lru_cache(maxsize=None)
def _general(features: Features):
    """The former engine (N a runtime number) behind the same calls."""
    from . import kernels_v1
    old = kernels_v1.build(dataclasses.replace(features, particles=0, capacity=0))  # one kernel for any N

    def advance(state, step_begin, step_end, rec, rec_first):
        s = state
        old["advance"](s.y, s.xi, s.active, s.params, s.sched, s.stage_steps, s.body, s.tab_wall, s.tab_cells,
                       s.tab_count, s.tab_geom, s.acc, s.ist, s.fst, rec, s.rec_cols, s.events, s.noise_key,
                       s.n_particles,
                       s.box_length, s.cell_width, s.dt, int(step_begin), int(step_end), s.rec_every,
                       int(rec_first), s.overlap_limit, s.finite_bound, s.tolerance)

    def probe(state, out):
        s = state
        old["probe"](s.y, s.xi, s.active, s.params, s.sched, s.body, s.tab_wall, s.tab_cells, s.tab_count,
                     s.tab_geom, out, s.n_particles, s.box_length, s.cell_width)

    return {"advance": advance, "probe": probe}


# ---------------------------------------------------------------------------- replica loading
@ti.func
def load_replica(m: ti.template(), y_arr: ti.template(), slot, r, n: ti.template()):
    """y[r, slot, :] of a state of n particles as a local vector (the wall block at m.wb)."""
    y = m.state_vector(0.0)
    for i in ti.static(m.particles(n)):
        for c in ti.static(range(Lo.PARTICLE_STRIDE)):
            y[Lo.PARTICLE_STRIDE * i + c] = y_arr[r, slot, Lo.PARTICLE_STRIDE * i + c]
    for c in ti.static(range(Lo.WALL_BLOCK)):
        y[m.wb + c] = y_arr[r, slot, Lo.PARTICLE_STRIDE * n + c]
    return y


@ti.func
def store_replica(m: ti.template(), y_arr: ti.template(), slot, r, y: ti.template(), n: ti.template()):
    for i in ti.static(m.particles(n)):
        for c in ti.static(range(Lo.PARTICLE_STRIDE)):
            y_arr[r, slot, Lo.PARTICLE_STRIDE * i + c] = y[Lo.PARTICLE_STRIDE * i + c]
    for c in ti.static(range(Lo.WALL_BLOCK)):
        y_arr[r, slot, Lo.PARTICLE_STRIDE * n + c] = y[m.wb + c]


@ti.func
def body_vectors(m: ti.template(), body: ti.template()):
    """Radii, masses and moments of inertia of the particles as local vectors."""
    radius = m.particle_vector(0.0)
    mass = m.particle_vector(0.0)
    inertia = m.particle_vector(0.0)
    for i in ti.static(m.particles(m.count(body))):
        radius[i] = body[i, 0]
        mass[i] = body[i, 1]
        inertia[i] = body[i, 2]
    return radius, mass, inertia


@ti.func
def kinetic_sums(m: ti.template(), rep: ti.template(), y: ti.template()):
    """(Σ_i m v_x,i², Σ_i m v_y,i²) of the state: the window's kinetic temperature integrates
    them (taifric.noise.accumulate_kinetic is the general engine's twin, in the same order)."""
    kx = 0.0
    ky = 0.0
    for i in ti.static(m.particles(rep.n)):
        b = Lo.PARTICLE_STRIDE * i
        kx += rep.mass[i] * y[b + Lo.PVX] ** 2
        ky += rep.mass[i] * y[b + Lo.PVY] ** 2
    return kx, ky


@ti.func
def load_stage(stage_steps: ti.template(), sched: ti.template(), acc: ti.template(), r, stage):
    """What a replica reads at the start of a call and at each stage change: the stage's first,
    first averaged and end steps, its v and η_t, and its running extremes and kinetic integrals."""
    return (stage_steps[stage, Lo.ST_START], stage_steps[stage, Lo.ST_WINDOW], stage_steps[stage, Lo.ST_END],
            sched[r, stage, Lo.SCH_V], sched[r, stage, Lo.SCH_ETA_T], acc[r, stage, Lo.A_FMAX],
            acc[r, stage, Lo.A_FMIN], acc[r, stage, Lo.A_KX], acc[r, stage, Lo.A_KY])


@ti.func
def store_extremes(acc: ti.template(), r, stage, f_max, f_min, kinetic_x, kinetic_y):
    """The running extremes and kinetic integrals of a stage back to acc (its end or the call's)."""
    acc[r, stage, Lo.A_FMAX] = f_max
    acc[r, stage, Lo.A_FMIN] = f_min
    acc[r, stage, Lo.A_KX] = kinetic_x
    acc[r, stage, Lo.A_KY] = kinetic_y


# ---------------------------------------------------------------------------- guard and records
@ti.func
def guard(m: ti.template(), geo: ti.template(), y: ti.template(), deep, overlap_limit, finite_bound):
    """0 if the replica may go on, else the status that stops it: a non-finite state, an overlap
    deeper than the limit, a particle outside the channel (y < 0 or y > h)."""
    finite = True
    escaped = False
    for i in ti.static(m.particles(geo.n)):
        for c in ti.static(range(Lo.PARTICLE_STRIDE)):
            finite = finite and ti.abs(y[Lo.PARTICLE_STRIDE * i + c]) <= finite_bound
        height_i = y[Lo.PARTICLE_STRIDE * i + Lo.PY]
        escaped = escaped or height_i < 0.0 or height_i > geo.height
    for c in ti.static((Lo.WX, Lo.WV)):
        finite = finite and ti.abs(y[m.wb + c]) <= finite_bound
    # without branches: the guard runs every step
    bad = ti.select(not finite, Lo.STATUS_NONFINITE,
                    ti.select(deep > overlap_limit, Lo.STATUS_OVERLAP, ti.select(escaped, Lo.STATUS_ESCAPED, 0)))
    return bad


@ti.func
def record(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), rec: ti.template(),
           rec_cols: ti.template(), row, v_now, eta_t_now):
    """Write the requested quantities of the state y into rec[r, row, :]."""
    r = rep.r
    _, F, N, _, elastic = derivative(m, geo, rep, y, Lo.S_STATE, Lo.S_AUX, v_now, eta_t_now)
    if rec_cols[Lo.Q_F] >= 0:
        rec[r, row, rec_cols[Lo.Q_F]] = F
    if rec_cols[Lo.Q_N] >= 0:
        rec[r, row, rec_cols[Lo.Q_N]] = N
    if rec_cols[Lo.Q_X] >= 0:
        rec[r, row, rec_cols[Lo.Q_X]] = y[m.wb + Lo.WX]
    if rec_cols[Lo.Q_WV] >= 0:
        rec[r, row, rec_cols[Lo.Q_WV]] = y[m.wb + Lo.WV]
    if rec_cols[Lo.Q_P] >= 0:
        rec[r, row, rec_cols[Lo.Q_P]] = y[m.wb + Lo.WP]
    if rec_cols[Lo.Q_E] >= 0:
        kinetic = 0.0
        for i in ti.static(m.particles(geo.n)):
            b = Lo.PARTICLE_STRIDE * i
            kinetic += 0.5 * rep.mass[i] * (y[b + Lo.PVX] ** 2 + y[b + Lo.PVY] ** 2)
            kinetic += 0.5 * rep.inertia[i] * y[b + Lo.POM] ** 2
        rec[r, row, rec_cols[Lo.Q_E]] = kinetic + elastic
    for i in ti.static(m.particles(geo.n)):
        b = Lo.PARTICLE_STRIDE * i
        if rec_cols[Lo.Q_POS] >= 0:
            rec[r, row, rec_cols[Lo.Q_POS] + 2 * i] = y[b + Lo.PX]
            rec[r, row, rec_cols[Lo.Q_POS] + 2 * i + 1] = y[b + Lo.PY]
        if rec_cols[Lo.Q_VEL] >= 0:
            rec[r, row, rec_cols[Lo.Q_VEL] + 2 * i] = y[b + Lo.PVX]
            rec[r, row, rec_cols[Lo.Q_VEL] + 2 * i + 1] = y[b + Lo.PVY]
        if rec_cols[Lo.Q_ANG] >= 0:
            rec[r, row, rec_cols[Lo.Q_ANG] + i] = y[b + Lo.PTH]
        if rec_cols[Lo.Q_SPIN] >= 0:
            rec[r, row, rec_cols[Lo.Q_SPIN] + i] = y[b + Lo.POM]
    if rec_cols[Lo.Q_GAP] >= 0:
        p = 0
        for i in ti.static(m.particles(geo.n)):
            for j in ti.static(m.partners(i, geo.n)):
                rec[r, row, rec_cols[Lo.Q_GAP] + p] = pair_separation(m, geo, y, i, j).norm() \
                    - geo.radius[i] - geo.radius[j]
                p += 1
    if rec_cols[Lo.Q_CONTACTS] >= 0 or rec_cols[Lo.Q_LOAD] >= 0:
        count, load = contact_tally(m, geo, rep, y)
        for i in ti.static(m.particles(geo.n)):
            if rec_cols[Lo.Q_CONTACTS] >= 0:
                rec[r, row, rec_cols[Lo.Q_CONTACTS] + i] = count[i]
            if rec_cols[Lo.Q_LOAD] >= 0:
                rec[r, row, rec_cols[Lo.Q_LOAD] + i] = load[i]


# ---------------------------------------------------------------------------- the kernels
def _build_registers(m: Model, block: int):
    THREAD_BLOCK = block if block > 1 else 128  # CUDA: 128 threads (replicas) per block

    @ti.kernel
    def advance(y_arr: ti.types.ndarray(), xi: ti.types.ndarray(), active: ti.types.ndarray(),
                params: ti.types.ndarray(), sched: ti.types.ndarray(), stage_steps: ti.types.ndarray(),
                body: ti.types.ndarray(), tab_wall: ti.types.ndarray(), tab_cells: ti.types.ndarray(),
                tab_count: ti.types.ndarray(), tab_geom: ti.types.ndarray(), acc: ti.types.ndarray(),
                ist: ti.types.ndarray(), fst: ti.types.ndarray(), rec_cols: ti.types.ndarray(),
                events: ti.types.ndarray(), noise_key: ti.types.ndarray(), rec: ti.types.ndarray(),
                out: ti.types.ndarray(),
                box_length: float, cell_width: float, dt: float, rec_every: ti.i64,
                overlap_limit: float, finite_bound: float, tolerance: float,
                step_begin: ti.i64, step_end: ti.i64, rec_first: ti.i64, probe_only: ti.i32):
        """Advance every running replica from step_begin to step_end (see ARCHITECTURE.md).

        probe_only: instead, out[r] = (F, N, deepest overlap, elastic energy) at the state,
        with the contact flags set from δ > 0 (the start of a run).
        """
        n_stages = stage_steps.shape[0]
        walls = wall_table(tab_geom)
        ti.loop_config(block_dim=THREAD_BLOCK)
        for it in range(y_arr.shape[0] * block):
            if it % block == 0:
                r = it // block
                # inside the replica loop: with N a run-time number its loop runs at run time,
                # and a run-time loop at the kernel's top level would be a parallel loop
                radius, mass, inertia = body_vectors(m, body)
                height = params[r, Lo.P_HEIGHT]
                offset = params[r, Lo.P_OFFSET]
                stiffness = params[r, Lo.P_K]
                damping = params[r, Lo.P_ETA]
                stiffness_t = params[r, Lo.P_KT]
                external_force = params[r, Lo.P_FORCE]
                wall_mass = params[r, Lo.P_WALL_MASS]
                spring = params[r, Lo.P_SPRING]
                # N: compiled in, or the state's (an expression, not a variable: compiled in, it
                # stays a constant of the unrolled loops)
                geo = ti.static(Geometry(tab_wall, tab_cells, tab_count, tab_geom, box_length, cell_width,
                                         height, offset, radius, walls, m.count(body)))
                # the tangential history entries of the call (taifric.history; springs only)
                hist = history.empty(m) if ti.static(m.tangential_spring) else 0
                rep = ti.static(Replica(r, stiffness, damping, stiffness_t, external_force, wall_mass, spring,
                                        mass, inertia, xi, active, hist, geo.n))
                log = ti.static(Log(events, ist, r))
                first_pair = wall_keys(m, geo)
                if probe_only != 0:
                    y = load_replica(m, y_arr, Lo.S_STATE, r, geo.n)
                    if ti.static(m.tangential_spring):
                        history.preload(m, geo, rep, y, first_pair)
                    init_flags(m, geo, rep, y)
                    _, F, N, deep, el = derivative(m, geo, rep, y, Lo.S_STATE, Lo.S_AUX, sched[r, 0, Lo.SCH_V],
                                                   sched[r, 0, Lo.SCH_ETA_T])
                    out[r, 0] = F
                    out[r, 1] = N
                    out[r, 2] = deep
                    out[r, 3] = el
                elif ist[r, Lo.I_STATUS] == Lo.STATUS_OK:
                    # the replica's state, in registers until the end of the call
                    y = load_replica(m, y_arr, Lo.S_STATE, r, geo.n)
                    # Verlet keeps dy/dt of the state in S_K1 between calls (and in
                    # checkpoints), so chunk boundaries do not change a trajectory
                    dydt = m.state_vector(0.0)
                    if ti.static(m.verlet):
                        dydt = load_replica(m, y_arr, Lo.S_K1, r, geo.n)
                    # RK4's vectors, reused by every step (steppers.Work)
                    work = ti.static(workspace(m))
                    deepest = fst[r, Lo.F_DEEPEST]
                    stage = ist[r, Lo.I_STAGE]
                    while stage < n_stages - 1 and step_begin >= stage_steps[stage, Lo.ST_END]:
                        stage += 1
                    stage_start, stage_window, stage_end, v_now, eta_t_now, f_max, f_min, kinetic_x, kinetic_y = \
                        load_stage(stage_steps, sched, acc, r, stage)
                    noise_sigma = params[r, Lo.P_NOISE]
                    noise_sigma_spin = params[r, Lo.P_NOISE_SPIN]
                    next_record = ti.i64(-1)
                    if rec_every > 0:
                        next_record = (step_begin + rec_every - 1) // rec_every * rec_every
                    if ti.static(m.tangential_spring):
                        history.preload(m, geo, rep, y, first_pair)
                    if ti.static(m.track):
                        sync_flags(m, geo, rep, log, y, step_begin * dt, tolerance)
                    synced = True
                    refresh = step_begin == 0
                    s = step_begin
                    while s < step_end:
                        while stage < n_stages - 1 and s >= stage_end:
                            store_extremes(acc, r, stage, f_max, f_min, kinetic_x, kinetic_y)
                            stage += 1
                            stage_start, stage_window, stage_end, v_now, eta_t_now, f_max, f_min, kinetic_x, \
                                kinetic_y = load_stage(stage_steps, sched, acc, r, stage)
                        if ti.static(m.tangential_spring):
                            history.retire_idle(m, rep)
                        t = s * dt
                        if s == stage_start:
                            if ti.static(not m.dynamic_wall):
                                y[m.wb + Lo.WV] = v_now
                            refresh = True
                        if s == stage_window:
                            y[m.wb + Lo.WIF] = 0.0
                            y[m.wb + Lo.WIN] = 0.0
                            f_max = -1e300
                            f_min = 1e300
                            kinetic_x = 0.0
                            kinetic_y = 0.0
                            for i in ti.static(m.particles(geo.n)):
                                acc[r, stage, Lo.ACC_FIXED + i] = y[Lo.PARTICLE_STRIDE * i + Lo.PX]
                        if s == next_record:
                            record(m, geo, rep, y, rec, rec_cols, ti.cast(s // rec_every - rec_first, ti.i32),
                                   v_now, eta_t_now)
                            next_record += rec_every
                        F = 0.0
                        deep = 0.0
                        if ti.static(m.event):
                            F, _, deep, _, synced = rk4_event_with(m, geo, rep, log, y, work, dt, t, v_now,
                                                                   eta_t_now, tolerance, synced)
                        elif ti.static(m.verlet):
                            if refresh:
                                derivative_into(m, geo, rep, y, dydt, Lo.S_STATE, Lo.S_K1, v_now, eta_t_now)
                                refresh = False
                            F, _, deep, _ = verlet(m, geo, rep, y, dydt, work, dt, v_now, eta_t_now)
                            if ti.static(m.track):
                                sync_flags(m, geo, rep, log, y, t + dt, 0.0)
                        else:
                            F, _, deep, _ = rk4(m, geo, rep, y, y, work, dt, v_now, eta_t_now)
                            copy_xi(m, rep, Lo.S_STATE, Lo.S_END)
                            if ti.static(m.track):
                                sync_flags(m, geo, rep, log, y, t + dt, 0.0)
                        if ti.static(m.noise):
                            # white noise: an impulse after the full step (taifric.noise)
                            kicked = kick_registers(m, y, geo.n, noise_sigma, noise_sigma_spin, noise_key[r], s, dt)
                            if ti.static(m.verlet):  # its stored dy/dt must see the kick
                                if kicked:
                                    derivative_into(m, geo, rep, y, dydt, Lo.S_STATE, Lo.S_K1, v_now, eta_t_now)
                        if s >= stage_window:
                            f_max = ti.max(f_max, F)
                            f_min = ti.min(f_min, F)
                            kx, ky = kinetic_sums(m, rep, y)
                            kinetic_x += kx * dt
                            kinetic_y += ky * dt
                        deepest = ti.max(deepest, deep)
                        # guard: a replica that blows up stops alone, with time and cause
                        bad = guard(m, geo, y, deep, overlap_limit, finite_bound)
                        if ti.static(m.tangential_spring):
                            bad = ti.select((bad == 0) & (rep.hist.overflow != 0), Lo.STATUS_HISTORY, bad)
                        if bad != 0:
                            ist[r, Lo.I_STATUS] = bad
                            ist[r, Lo.I_STOP_STEP] = ti.cast(s + 1, ti.i32)
                            fst[r, Lo.F_STOP_VALUE] = deep
                            break
                        if s + 1 == stage_end:
                            window = (stage_end - stage_window) * dt
                            acc[r, stage, Lo.A_F] = y[m.wb + Lo.WIF] / window
                            acc[r, stage, Lo.A_N] = y[m.wb + Lo.WIN] / window
                            for i in ti.static(m.particles(geo.n)):
                                acc[r, stage, Lo.ACC_FIXED + geo.n + i] = (
                                    y[Lo.PARTICLE_STRIDE * i + Lo.PX] - acc[r, stage, Lo.ACC_FIXED + i]) / window
                        s += 1
                    store_extremes(acc, r, stage, f_max, f_min, kinetic_x, kinetic_y)
                    if ti.static(m.tangential_spring):
                        history.store(m, rep, first_pair)
                    fst[r, Lo.F_DEEPEST] = deepest
                    ist[r, Lo.I_STAGE] = stage
                    store_replica(m, y_arr, Lo.S_STATE, r, y, geo.n)
                    if ti.static(m.verlet):
                        store_replica(m, y_arr, Lo.S_K1, r, dydt, geo.n)

    return {"advance": advance}
