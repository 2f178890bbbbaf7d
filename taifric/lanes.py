"""Replicas in SIMD lanes: W replicas advance together in one thread (ARCHITECTURE.md, "Replicas in lanes").

The register engine (:mod:`taifric.kernels`) gives each replica one thread and keeps its
state in scalars; a step is one long chain of dependent floating-point operations, so a core
waits on its latencies. Here a thread takes a *lane group* of W replicas: every state
component is a W-vector (the state a local matrix [D, W], row q holding component q of the W
replicas), and the W independent chains run interleaved (LLVM schedules them together and
may vectorise them). A lane cannot branch on its own, so contacts are *masked*: a contact
is evaluated in every lane, and where it does not act it contributes
``ti.select(touching, force, 0)``. Which contacts are evaluated: per wall, the candidates of
the floor() lookup that may touch in a lane (|s|² within reach) move to the front in lookup
order (``acting_slots``), and a slot that no lane of the group fills is skipped; with
rk4-event's frozen flags, a candidate that no lane flags is skipped, as is a pair that no
lane can touch. So a group pays the square root and the divisions of a contact only where
some lane may have it (the far semicircle of a wall every lane touches once is never
evaluated). The operations of a lane are those of the scalar engine, in the
same order (a contact that does not act adds +0.0, which changes no sum: sums start at +0.0
and never become -0.0), so a lane gives the scalar engine's bits (tests/test_lanes.py).

What lanes serve (``unsupported`` says why not otherwise): rk4, verlet and rk4-event, N <= 2
(MAX_LANE_PARTICLES), regular walls, the three drives and their stage schedules, averaging
windows and accumulators, pair contacts, the clamp, rotation without tangential forces,
white noise, the guard. The scalar register engine serves everything else (tangential
forces, the collision log, cell-table walls, larger N, CUDA) and every chunk that writes
records; both engines keep the same EngineState, so a run may switch between them at any
chunk boundary without changing a bit.

rk4-event: every lane takes the frozen-flag RK4 step masked, its flags being the touching
candidates of the step's start state (a :class:`Window`, no flag array); a lane whose set
of touching contacts differs at the end of the step (a contact began or ended: the scalar
engine would locate the event) takes that step again by the scalar engine
(:mod:`taifric.lanes_scalar`: the register engine's own ``rk4_event``, on that replica's
row), while the other lanes keep their result; so do the flag sync at a chunk start and the
steps after one whose flags do not follow δ yet. At the default dt that is 0.05-0.2 % of the
replica-steps (renders/bench/LANES.md).

Shared with the scalar engine: the contact laws (:mod:`taifric.contact`), the drive
(:mod:`taifric.drives`), the noise draws (:mod:`taifric.noise`), the geometry helpers and
the layout. Written here in lane form: the masked force loop and the rk4 and verlet steps
(the same operations as :mod:`taifric.rhs` and :mod:`taifric.steppers`, checked bitwise).
"""
import functools
import math
from typing import NamedTuple, Optional

import numpy as np
import taichi as ti

from . import kernels, lanes_scalar
from . import layout as Lo
from .contact import normal_force, spring_energy
from .drives import wall_acceleration
from .errors import ParameterError
from .geometry import BOX_ORIGIN, minimum_image
from .noise import particle_kick
from .scan import reach_squared, squared_distance, wall_table
from .steppers import rk4_tableau

#: Lane widths compiled (replicas per lane group); which one a run gets: ``width_for``.
WIDTHS = (4, 8)
#: Fewest replicas for which "auto" takes the lanes (renders/bench/LANES.md, small ensembles:
#: one W = 4 group against the scalar engine, N = 1, one thread: R = 2 0.78-1.03x, R = 3
#: 1.80-1.98x, R = 4 1.66-1.92x for verlet and rk4).
MIN_REPLICAS = 3
#: Fewest particle-steps left for "auto" to take the lanes: loading a lanes kernel costs 1.6-5.5 s
#: even from the offline cache (Taichi caches LLVM IR, generates code at load; LANES.md, first
#: launch); lanes save 29-85 ns per particle-step (N = 1, 2), so 1e8 particle-steps save 3-8 s.
MIN_PARTICLE_STEPS = 1e8
#: Largest N the lanes serve, per integrator (renders/bench/LANES.md: N = 10 goes to the
#: scalar engine).
MAX_LANE_PARTICLES = {"rk4": 2, "verlet": 2, "rk4-event": 2}
#: Simulation(lanes=...) / --lanes: "auto" uses lanes where the benchmark shows them faster
#: (``pays``), "on" wherever they can serve, "off" never.
MODES = ("auto", "on", "off")


def check_mode(mode: str, name: str = "lanes") -> str:
    """``mode`` if it is one of MODES, else a one-line ParameterError naming ``name``."""
    if mode not in MODES:
        raise ParameterError(name, f"got {mode!r}", " | ".join(MODES))
    return mode


def unsupported(features: kernels.Features) -> Optional[str]:
    """Why the lanes cannot serve ``features`` (None when they can)."""
    f = features
    if f.integrator not in MAX_LANE_PARTICLES:
        return f"integrator {f.integrator}"
    if f.particles > MAX_LANE_PARTICLES[f.integrator]:
        return f"N = {f.particles} > {MAX_LANE_PARTICLES[f.integrator]}"
    if f.tangential:
        return "tangential forces (per-contact history and flags)"
    if f.collisions:
        return "the collision log"
    if not f.regular_walls:
        return "cell-table walls"
    if f.replica_block == 1:
        return "CUDA (a GPU thread per replica)"
    return None


def pays(features: kernels.Features, replicas: int, steps_left: int) -> bool:
    """Whether lanes are faster than the scalar engine for the rest of a run (the "auto" rule,
    from renders/bench/LANES.md): they serve it, there are at least as many replicas as the
    narrowest lane group has lanes (with fewer, the padding lanes cost more than the
    interleaving gains), and enough work is left to repay loading the lanes kernel."""
    return (unsupported(features) is None and replicas >= MIN_REPLICAS
            and replicas * features.particles * steps_left >= MIN_PARTICLE_STEPS)


def candidates(tab_geom: np.ndarray) -> tuple:
    """Largest number of semicircles of each wall a particle can touch through the floor()
    lookup (scan.candidate_range): floor(2 reach / period) + 1; compiled into the lanes."""
    out = []
    for w in range(2):
        span = 2.0 * float(tab_geom[w, Lo.G_REACH]) / float(tab_geom[w, Lo.G_PERIOD])
        out.append(int(math.floor(span * (1.0 + 1e-12))) + 1)
    return tuple(out)


def windows_alias(tab_geom: np.ndarray, cands: tuple) -> bool:
    """Whether two candidates of one lookup could share a contact key (keys repeat every 2
    images of a wall: scan.wall_key): more candidates than 2 × semicircles per box. Then one
    flag would stand for two semicircles a particle may touch at once, which rk4-event's lanes
    (a flag per touching candidate) cannot follow, so such walls stay on the scalar engine."""
    return any(cands[w] > 2 * int(tab_geom[w, Lo.G_COUNT]) for w in range(2))


def width_for(replicas: int, threads: int) -> int:
    """The lane width of a run: the widest whose groups still give every thread one
    (renders/bench/LANES.md: W = 8 is 1.1-1.6x W = 4 per core, so on an idle machine two
    groups of 4 on two cores beat one group of 8 on one). rk4-event N = 2 too since the
    skipped contact slots: W = 8 83-91 ns per particle-step against W = 4 117-125
    (ARCHITECTURE.md, "Replicas in lanes"; before, LLVM left most of that kernel's W = 8
    divisions scalar and W = 8 took 204-232 ns)."""
    for width in sorted(WIDTHS, reverse=True):
        if replicas >= width * threads:
            return width
    return min(WIDTHS)


def build(features: kernels.Features, mode: str = "auto", width: Optional[int] = None):
    """The kernels a Simulation runs for ``features``: {"advance", "probe"}, as
    :func:`taifric.kernels.build`; ``advance`` sends a chunk to the lanes (``width``
    replicas per group, default ``width_for`` the run) where ``mode`` and the run allow, else
    to the scalar engine. ``probe`` is always the scalar engine's (once per run)."""
    check_mode(mode)
    if width is not None and width not in WIDTHS:
        raise ParameterError("lane width", f"got {width!r}", ", ".join(map(str, WIDTHS)))
    scalar = kernels.build(features)
    if mode == "off" or unsupported(features) is not None:
        return scalar

    def advance(state, step_begin, step_end, rec, rec_first):
        R = state.y.shape[0]
        steps_left = int(state.stage_steps[-1, Lo.ST_END]) - int(step_begin)
        cands = candidates(state.tab_geom)
        if (state.rec_every > 0 or (mode == "auto" and not pays(features, R, steps_left))
                or (features.integrator == "rk4-event" and windows_alias(state.tab_geom, cands))):
            return scalar["advance"](state, step_begin, step_end, rec, rec_first)
        w = width if width is not None else width_for(R, _threads())
        kernel = lanes_kernel(features, w, cands)
        lane_out = np.zeros((R, lanes_scalar.OUT_SIZE), state.y.dtype)
        with _light_optimisation():
            kernel(*state.arrays(), lane_out, *state.numbers(), int(step_begin), int(step_end))
        if features.integrator == "rk4-event":
            if len(scalar_steps) != R:
                scalar_steps[:] = [0] * R
            for r in range(R):
                scalar_steps[r] += int(lane_out[r, lanes_scalar.OUT_TAKEN])

    #: rk4-event: per replica, the steps the scalar engine took for its lane (events, chunk
    #: starts with unsettled flags) in the lanes' chunks so far (benchmarks, tests)
    scalar_steps = []
    advance.scalar_steps = scalar_steps
    return {"advance": advance, "probe": scalar["probe"]}


def _threads() -> int:
    from taichi.lang import impl
    return max(1, int(getattr(impl.current_cfg(), "cpu_max_num_threads", 1)))


def _light_optimisation():
    """Compile a lanes kernel without Taichi's own IR optimisation passes (LLVM's stay on).
    Measured on the W-wide scalarised code: cold compile 34 s -> 5 s (W = 4, verlet, N = 1),
    W = 8 did not finish in 4 min with them; still the scalar engine's bits. Only the first
    launch compiles; the setting is restored at once, so no other kernel sees it."""
    from .runtime import ir_passes
    return ir_passes(False)


# ---------------------------------------------------------------------------- compile-time model
class LanesModel:
    """What the lane ``ti.func``s read at compile time (the lane twin of kernels.Model)."""

    def __init__(self, f: kernels.Features, width: int, candidates: tuple):
        self.features = f
        self.n = int(f.particles)
        self.pairs = bool(f.pairs) and self.n > 1
        self.rotation = f.rotation
        self.clamp = f.clamp
        self.drive = f.drive
        self.dynamic_wall = f.drive != "velocity"
        self.verlet = f.integrator == "verlet"
        self.noise = f.noise
        self.width = int(width)
        self.candidates = tuple(candidates)
        self.wb = Lo.PARTICLE_STRIDE * self.n
        self.size = Lo.state_size(self.n)
        self.lane = ti.types.vector(self.width, float)
        self.lane_int = ti.types.vector(self.width, ti.i32)
        self.state = ti.types.matrix(self.size, self.width, float)
        # rk4-event: the window of touching contacts (class Window)
        self.event = f.integrator == "rk4-event"
        self.max_candidates = max(self.candidates)
        self.window_first = ti.types.matrix(2 * self.n, self.width, float)
        self.window_touch = ti.types.matrix(2 * self.n * self.max_candidates, self.width, ti.i32)
        self.window_pair = ti.types.matrix(max(1, Lo.n_pairs(self.n)), self.width, ti.i32)
        # the candidates of one wall that may act, in lookup order (acting_slots)
        self.slots = ti.types.matrix(self.max_candidates, self.width, float)


class LaneGroup(NamedTuple):
    """Per-lane numbers of a group, as the kernel loaded them (W-vectors unless said; read-only)."""

    height: object
    offset: object
    stiffness: object
    damping: object
    external_force: object
    wall_mass: object
    spring: object
    radius: object       # local vector [N] (the body, shared by the lanes)
    mass: object         # local vector [N]
    inertia: object      # local vector [N]
    walls: object        # local matrix [2, 5] (scan.wall_table)
    box_length: object


# ---------------------------------------------------------------------------- the masked right-hand side
def _flags_frozen(frozen) -> bool:
    """Compile time: a Window was given (Taichi scope has no `is`)."""
    return frozen is not None


class Window(NamedTuple):
    """Which candidate contacts touch (δ > 0) in every lane at one state (local matrices).

    rk4-event freezes the contact flags over a step; a lane keeps no flag array but this
    window of the step's start state: where the flags follow δ (lanes_scalar.flags_follow_overlaps)
    a contact is flagged exactly when its key is the key of a touching candidate here (keys of
    one wall repeat every 2 images of it: semicircles j and j + 2 count share one).
    """

    first: object   # [2N, W]: first candidate semicircle j of wall w for particle i (row 2 i + w)
    last: object    # [2N, W]: the last one the floor() lookup reaches (candidates beyond are masked)
    touch: object   # [2N * C, W] i32: candidate q of that wall touches (row (2 i + w) C + q, C = max candidates)
    pair: object    # [max(1, pairs), W] i32: pair p touches (pairs in row order (0,1), (0,2), ...)


@ti.func
def contact_distance(sx, sy):
    """|s| in every lane, as the scalar scan takes it (Matrix.norm(): sqrt(x² + y² + eps), eps = 0)."""
    return ti.sqrt(squared_distance(sx, sy))


@ti.func
def masked_contact(m: ti.template(), g: ti.template(), sx, sy, dist, overlap, acting, rvx, rvy):
    """Force on i from one candidate contact in every lane, 0 where it does not act.

    (sx, sy): vector from j to i, dist = |s|, δ = r_i + r_j - dist; (rvx, rvy) = v_j - v_i;
    acting: the lanes where the contact acts. Paper eq. 1 through
    :func:`taifric.contact.normal_force` (the composition of rhs.contact_force without
    tangential forces). Returns (f_x, f_y, elastic energy).
    """
    nx = sx / dist
    ny = sy / dist
    fn = normal_force(overlap, rvx * nx + rvy * ny, g.stiffness, g.damping, m.clamp)
    zero = m.lane(0.0)
    return (ti.select(acting, fn * nx, zero), ti.select(acting, fn * ny, zero),
            ti.select(acting, spring_energy(overlap, g.stiffness), zero))


@ti.func
def wall_window(m: ti.template(), g: ti.template(), Y: ti.template(), i: ti.template(), w: ti.template()):
    """scan.wall_frame and scan.candidate_range (regular walls) in every lane: particle i's x in
    the frame of wall w, its height above the semicircle centres, and the first and last
    semicircle j it can touch (floats; the lanes take j = first + q, q < m.candidates[w], the
    ones beyond ``last`` masked off)."""
    zero = m.lane(0.0)
    b = Lo.PARTICLE_STRIDE * i
    u = Y[b + Lo.PX, :] - BOX_ORIGIN - 0.0
    cy = 0.0 * zero
    if ti.static(w == 1):
        u = Y[b + Lo.PX, :] - BOX_ORIGIN - (g.offset + Y[m.wb + Lo.WX, :])
        cy = 0.0 + g.height
    inverse_period = g.walls[w, 4]
    reach = g.walls[w, Lo.G_REACH]
    first = ti.ceil((u - reach) * inverse_period)
    last = ti.floor((u + reach) * inverse_period)
    return u, Y[b + Lo.PY, :] - cy, first, last


@ti.func
def same_key(g: ti.template(), w: ti.template(), j, j0):
    """Per lane: semicircles j and j0 of wall w have one contact key (j ≡ j0 mod 2 count:
    scan.wall_key keys (semicircle, image parity)). j, j0 integers held in floats."""
    d = j - j0
    key_period = 2.0 * g.walls[w, Lo.G_COUNT]
    return d == key_period * ti.floor(d * (1.0 / key_period) + 0.5)


@ti.func
def frozen_flag(m: ti.template(), g: ti.template(), frozen: ti.template(), i: ti.template(), w: ti.template(), j):
    """Per lane 1 where semicircle j of wall w has particle i's flag in the window ``frozen``
    (its key is a touching candidate's there), else 0."""
    row = ti.static(2 * i + w)
    flag = m.lane_int(0)
    for q in ti.static(range(m.candidates[w])):
        hit = same_key(g, w, j, frozen.first[row, :] + q) & (frozen.touch[row * m.max_candidates + q, :] != 0)
        flag = ti.select(hit, m.lane_int(1), flag)
    return flag


def pair_index(m, i: int, k: int) -> int:
    """Row of pair i < k in Window.pair (compile time; the order of scan.pair_key)."""
    return i * m.n - i * (i + 1) // 2 + (k - i - 1)


@ti.func
def contact_window(m: ti.template(), g: ti.template(), Y: ti.template()):
    """The :class:`Window` of state Y (the same δ as the scalar scan's flag sync and event check)."""
    first = m.window_first(0.0)
    last = m.window_first(0.0)
    touch = m.window_touch(0)
    pair = m.window_pair(0)
    one = m.lane_int(1)
    none = m.lane_int(0)
    for i in ti.static(range(m.n)):
        for w in ti.static(range(2)):
            u, dy, lo, hi = wall_window(m, g, Y, i, w)
            first[2 * i + w, :] = lo
            last[2 * i + w, :] = hi
            for q in ti.static(range(m.candidates[w])):
                j = lo + q
                overlap = g.radius[i] + g.walls[w, Lo.G_RADIUS] - contact_distance(u - j * g.walls[w, Lo.G_PERIOD], dy)
                touch[(2 * i + w) * m.max_candidates + q, :] = ti.select((overlap > 0.0) & (j <= hi), one, none)
        if ti.static(m.pairs):
            b = Lo.PARTICLE_STRIDE * i
            for k in ti.static(range(i + 1, m.n)):
                bk = Lo.PARTICLE_STRIDE * k
                dx = minimum_image(Y[b + Lo.PX, :] - Y[bk + Lo.PX, :], g.box_length)
                overlap = g.radius[i] + g.radius[k] - contact_distance(dx, Y[b + Lo.PY, :] - Y[bk + Lo.PY, :])
                pair[ti.static(pair_index(m, i, k)), :] = ti.select(overlap > 0.0, one, none)
    return first, last, touch, pair


@ti.func
def window_changed(m: ti.template(), g: ti.template(), now: ti.template(), start: ti.template()):
    """Per lane 1 where the step must be taken again by the scalar engine: with the flags
    frozen to the window ``start``, some candidate of the end window ``now`` touches against
    its flag (the scalar event check: earliest_crossing finds a key), or a flagged contact is
    no candidate of ``now`` any more (the scalar engine lets that pass, but its flags would no
    longer follow δ; lanes_scalar). Otherwise the flags follow δ at the end state too."""
    changed = m.lane_int(0)
    one = m.lane_int(1)
    for i in ti.static(range(m.n)):
        for w in ti.static(range(2)):
            row = ti.static(2 * i + w)
            for q in ti.static(range(m.candidates[w])):
                j = now.first[row, :] + q
                flagged = frozen_flag(m, g, start, i, w, j)
                touching = now.touch[row * m.max_candidates + q, :]
                changed = ti.select((j <= now.last[row, :]) & ((touching != 0) != (flagged != 0)), one, changed)
            for q0 in ti.static(range(m.candidates[w])):
                j0 = start.first[row, :] + q0
                seen = m.lane_int(0)
                for q in ti.static(range(m.candidates[w])):
                    j = now.first[row, :] + q
                    seen = ti.select((j <= now.last[row, :]) & same_key(g, w, j, j0), one, seen)
                changed = ti.select((start.touch[row * m.max_candidates + q0, :] != 0) & (seen == 0), one, changed)
        for k in ti.static(range(i + 1, m.n if m.pairs else 0)):
            p = ti.static(pair_index(m, i, k))
            changed = ti.select(now.pair[p, :] != start.pair[p, :], one, changed)
    return changed


@ti.func
def acting_slots(m: ti.template(), g: ti.template(), i: ti.template(), w: ti.template(), u, dy, first, last):
    """Per lane, the candidates of wall w that may touch particle i, moved to the front in
    lookup order: (slot, count), slot [C, W] holding in row k the j of the k-th of them
    (first + C, beyond ``last``, where a lane has fewer), count [W] how many a lane has.

    "May touch": |s|² below :func:`reach_squared`, a superset of the touching candidates
    (δ > 0) that costs no square root or division. A lane's contacts keep their order, so a
    slot taken in lookup order adds the forces as the scalar engine does, and a slot that no
    lane fills (the far semicircle of a wall every lane touches once, every candidate of a
    wall out of reach) can be skipped: its contact would add +0.0."""
    count = m.lane_int(0)
    slot = m.slots(0.0)
    for k in ti.static(range(m.candidates[w])):
        slot[k, :] = first + m.candidates[w]
    reach = reach_squared(g.radius[i] + g.walls[w, Lo.G_RADIUS])
    for q in ti.static(range(m.candidates[w])):
        j = first + q
        may_touch = (j <= last) & (squared_distance(u - j * g.walls[w, Lo.G_PERIOD], dy) < reach)
        for k in ti.static(range(q + 1)):  # the q-th candidate goes to slot `count` (<= q)
            slot[k, :] = ti.select(may_touch & (count == k), j, slot[k, :])
        count += ti.select(may_touch, m.lane_int(1), m.lane_int(0))
    return slot, count


@ti.func
def derivative(m: ti.template(), g: ti.template(), Y: ti.template(), v_now, frozen: ti.template()):
    """dY/dt of the W replicas at Y; returns (dY/dt, F, N, δmax, E_el), each per lane.

    Lane form of :func:`taifric.rhs.derivative` (same contacts, same order: walls of particle
    0, its pairs, walls of particle 1, ...; the candidates of a wall that may act in the order
    of the floor() lookup, :func:`acting_slots`, or with frozen flags every candidate; the
    slots, candidates and pairs that act in no lane skipped). ``frozen``: None (a contact acts where δ > 0) or rk4-event's :class:`Window` of
    the step start (a contact acts where it touched there: the frozen flags).
    """
    dY = m.state(0.0)
    zero = m.lane(0.0)
    wall_velocity = Y[m.wb + Lo.WV, :]
    for i in ti.static(range(m.n)):
        b = Lo.PARTICLE_STRIDE * i
        dY[b + Lo.PX, :] = Y[b + Lo.PVX, :]
        dY[b + Lo.PY, :] = Y[b + Lo.PVY, :]
        if ti.static(m.rotation):
            dY[b + Lo.PTH, :] = Y[b + Lo.POM, :]
    resistance = zero
    normal = zero
    deepest = zero
    elastic = zero
    for i in ti.static(range(m.n)):
        b = Lo.PARTICLE_STRIDE * i
        vx = Y[b + Lo.PVX, :]
        vy = Y[b + Lo.PVY, :]
        fx = zero
        fy = zero
        for w in ti.static(range(2)):
            u, dy, first, last = wall_window(m, g, Y, i, w)
            slot, count = acting_slots(m, g, i, w, u, dy, first, last)
            for k in ti.static(range(m.candidates[w])):
                # contact k: the k-th slot (δ > 0 decides), or with frozen flags (exact) the
                # k-th candidate itself (slots measured slower there: the flags' chain then
                # feeds the square root and the divisions); evaluated where some lane has it
                j = slot[k, :]
                in_slot = count > k
                if ti.static(_flags_frozen(frozen)):
                    j = first + k
                    in_slot = (frozen_flag(m, g, frozen, i, w, j) != 0) & (j <= last)
                if in_slot.any():  # else every lane would add +0.0
                    sx = u - j * g.walls[w, Lo.G_PERIOD]
                    dist = contact_distance(sx, dy)
                    overlap = g.radius[i] + g.walls[w, Lo.G_RADIUS] - dist
                    touching = (overlap > 0.0) & (j <= last)
                    if ti.static(_flags_frozen(frozen)):
                        touching = in_slot
                    cfx, cfy, energy = masked_contact(m, g, sx, dy, dist, overlap, touching,
                                                      wall_velocity * w - vx, 0.0 - vy)
                    elastic += energy
                    deepest = ti.select(touching, ti.max(deepest, overlap), deepest)
                    fx += cfx
                    fy += cfy
                    if ti.static(w == 1):
                        resistance += cfx
                        normal -= cfy
        dY[b + Lo.PVX, :] = dY[b + Lo.PVX, :] + fx
        dY[b + Lo.PVY, :] = dY[b + Lo.PVY, :] + fy
        dY[b + Lo.POM, :] = dY[b + Lo.POM, :] + 0.0
        if ti.static(m.pairs):
            for k in ti.static(range(i + 1, m.n)):
                bk = Lo.PARTICLE_STRIDE * k
                dx = minimum_image(Y[b + Lo.PX, :] - Y[bk + Lo.PX, :], g.box_length)
                dy_pair = Y[b + Lo.PY, :] - Y[bk + Lo.PY, :]
                may_act = squared_distance(dx, dy_pair) < reach_squared(g.radius[i] + g.radius[k])
                if ti.static(_flags_frozen(frozen)):
                    may_act = frozen.pair[ti.static(pair_index(m, i, k)), :] != 0
                if may_act.any():  # else the pair adds +0.0 in every lane (acting_slots)
                    dist = contact_distance(dx, dy_pair)
                    overlap = g.radius[i] + g.radius[k] - dist
                    touching = overlap > 0.0
                    if ti.static(_flags_frozen(frozen)):
                        touching = may_act
                    cfx, cfy, energy = masked_contact(m, g, dx, dy_pair, dist, overlap, touching,
                                                      Y[bk + Lo.PVX, :] - vx, Y[bk + Lo.PVY, :] - vy)
                    elastic += energy
                    deepest = ti.select(touching, ti.max(deepest, overlap), deepest)
                    dY[b + Lo.PVX, :] = dY[b + Lo.PVX, :] + cfx
                    dY[b + Lo.PVY, :] = dY[b + Lo.PVY, :] + cfy
                    dY[bk + Lo.PVX, :] = dY[bk + Lo.PVX, :] - cfx
                    dY[bk + Lo.PVY, :] = dY[bk + Lo.PVY, :] - cfy
    for i in ti.static(range(m.n)):
        b = Lo.PARTICLE_STRIDE * i
        dY[b + Lo.PVX, :] = dY[b + Lo.PVX, :] / g.mass[i]
        dY[b + Lo.PVY, :] = dY[b + Lo.PVY, :] / g.mass[i]
        if ti.static(m.rotation):
            dY[b + Lo.POM, :] = dY[b + Lo.POM, :] / g.inertia[i]
        else:
            dY[b + Lo.POM, :] = zero
    dY[m.wb + Lo.WX, :] = wall_velocity
    if ti.static(m.dynamic_wall):
        dY[m.wb + Lo.WV, :] = wall_acceleration(m.drive, resistance, g.external_force, g.wall_mass, g.spring,
                                                Y[m.wb + Lo.WP, :], Y[m.wb + Lo.WX, :])
    else:
        dY[m.wb + Lo.WV, :] = zero
    dY[m.wb + Lo.WP, :] = v_now
    dY[m.wb + Lo.WIF, :] = resistance
    dY[m.wb + Lo.WIN, :] = normal
    return dY, resistance, normal, deepest, elastic


# ---------------------------------------------------------------------------- the steps
def _stage_flags(stage: int, frozen):
    """The contacts an RK4 stage lets act (compile time): the first by δ > 0 (the same as the
    frozen window of its own state), the others by ``frozen``."""
    return None if stage == 0 else frozen


class _StageEnv(NamedTuple):
    m: object
    g: object
    frozen: object


class _Stages:
    """The lanes' stages for :func:`taifric.steppers.rk4_tableau`: :func:`derivative` with the
    contact rule of :func:`_stage_flags` (no tangential history in lanes)."""

    @staticmethod
    @ti.func
    def derivative(env: ti.template(), stage: ti.template(), state: ti.template(), v_now, eta_t_now):
        return derivative(env.m, env.g, state, v_now, ti.static(_stage_flags(stage, env.frozen)))

    @staticmethod
    @ti.func
    def staged(env: ti.template(), stage: ti.template(), coeff):
        pass

    @staticmethod
    @ti.func
    def finish(env: ti.template(), sixth):
        pass


@ti.func
def rk4(m: ti.template(), g: ti.template(), Y: ti.template(), h, v_now, frozen: ti.template()):
    """Lane form of :func:`taifric.steppers.rk4` (the same tableau, :func:`taifric.steppers.rk4_tableau`):
    (Y at the end, F at the start, δmax).

    ``frozen``: None, or (rk4-event) the :class:`Window` of Y: the contacts touching there act
    in every stage (in the first, that is δ > 0, so it takes the plain rule)."""
    end, F, _, deep, _ = rk4_tableau(_Stages, ti.static(_StageEnv(m, g, frozen)), Y, h, v_now, 0.0)
    return end, F, deep


@ti.func
def verlet(m: ti.template(), g: ti.template(), Y: ti.template(), dY: ti.template(), h, v_now):
    """Lane form of :func:`taifric.steppers.verlet`, in place on Y and dY; returns (F at the
    start, δmax at the end)."""
    F = dY[m.wb + Lo.WIF, :]
    moved = Y
    half = m.state(0.0)
    for i in ti.static(range(m.n)):
        b = Lo.PARTICLE_STRIDE * i
        for c in ti.static([(Lo.PX, Lo.PVX), (Lo.PY, Lo.PVY), (Lo.PTH, Lo.POM)]):
            half[b + c[1], :] = Y[b + c[1], :] + 0.5 * h * dY[b + c[1], :]
            moved[b + c[0], :] = Y[b + c[0], :] + h * half[b + c[1], :]
            moved[b + c[1], :] = half[b + c[1], :] + 0.5 * h * dY[b + c[1], :]
    half_wall = Y[m.wb + Lo.WV, :] + 0.5 * h * dY[m.wb + Lo.WV, :]
    moved[m.wb + Lo.WX, :] = Y[m.wb + Lo.WX, :] + h * half_wall
    moved[m.wb + Lo.WV, :] = half_wall + 0.5 * h * dY[m.wb + Lo.WV, :]
    moved[m.wb + Lo.WP, :] = Y[m.wb + Lo.WP, :] + h * v_now
    k2, _, _, deep, _ = derivative(m, g, moved, v_now, None)
    for i in ti.static(range(m.n)):
        b = Lo.PARTICLE_STRIDE * i
        for c in ti.static([Lo.PVX, Lo.PVY, Lo.POM]):
            moved[b + c, :] = half[b + c, :] + 0.5 * h * k2[b + c, :]
    moved[m.wb + Lo.WV, :] = half_wall + 0.5 * h * k2[m.wb + Lo.WV, :]
    for c in ti.static([Lo.WIF, Lo.WIN]):
        moved[m.wb + c, :] = Y[m.wb + c, :] + 0.5 * h * (dY[m.wb + c, :] + k2[m.wb + c, :])
    Y = moved
    dY = k2
    return F, deep


@ti.func
def guard(m: ti.template(), g: ti.template(), Y: ti.template(), deep, overlap_limit, finite_bound):
    """Lane form of :func:`taifric.kernels.guard`: per lane 0, or the status that stops it."""
    finite = m.lane_int(1)
    for q in ti.static(range(m.wb + 2)):
        finite = finite & (ti.abs(Y[q, :]) <= finite_bound)
    escaped = m.lane_int(0)
    for i in ti.static(range(m.n)):
        height_i = Y[Lo.PARTICLE_STRIDE * i + Lo.PY, :]
        escaped = escaped | (height_i < 0.0) | (height_i > g.height)
    zero = m.lane_int(0)
    return ti.select(finite == 0, zero + Lo.STATUS_NONFINITE,
                     ti.select(deep > overlap_limit, zero + Lo.STATUS_OVERLAP,
                               ti.select(escaped != 0, zero + Lo.STATUS_ESCAPED, zero)))


@ti.func
def kick(m: ti.template(), Y: ti.template(), sigma, sigma_spin, noise_key: ti.template(), rows: ti.template(),
         step, dt):
    """:func:`taifric.noise.kick_registers` lane by lane (the same draws, in the same order);
    returns per lane whether it kicked."""
    kicked = m.lane_int(0)
    for l in ti.static(range(m.width)):
        if sigma[l] > 0.0 or sigma_spin[l] > 0.0:
            kicked[l] = 1
            for i in ti.static(range(m.n)):
                b = Lo.PARTICLE_STRIDE * i
                dvx, dvy, dw = particle_kick(noise_key[rows[l]], step, m.n, i, sigma[l], sigma_spin[l], dt)
                if sigma[l] > 0.0:
                    Y[b + Lo.PVX, l] += dvx
                    Y[b + Lo.PVY, l] += dvy
                if sigma_spin[l] > 0.0:
                    Y[b + Lo.POM, l] += dw
    return kicked


# ---------------------------------------------------------------------------- the kernel
@functools.lru_cache(maxsize=None)
def lanes_kernel(features: kernels.Features, width: int, candidates: tuple):
    """The lanes ``advance`` kernel (arguments: EngineState.arrays(), .numbers(), step_begin,
    step_end), compiled once per (features, W, candidates per wall)."""
    m = LanesModel(features, width, candidates)
    ms = kernels.Model(features)  # the scalar engine's model: rk4-event's scalar work for one lane
    W = m.width
    block = features.replica_block

    @ti.func
    def store_lane(y_arr: ti.template(), slot, r, Y: ti.template(), l: ti.template()):
        for q in ti.static(range(m.size)):
            y_arr[r, slot, q] = Y[q, l]

    @ti.func
    def load_lane(y_arr: ti.template(), slot, r, Y: ti.template(), l: ti.template()):
        for q in ti.static(range(m.size)):
            Y[q, l] = y_arr[r, slot, q]

    @ti.func
    def store_stage_sums(acc: ti.template(), r, stage, f_max, f_min, kinetic_x, kinetic_y, l: ti.template()):
        acc[r, stage, Lo.A_FMAX] = f_max[l]
        acc[r, stage, Lo.A_FMIN] = f_min[l]
        acc[r, stage, Lo.A_KX] = kinetic_x[l]
        acc[r, stage, Lo.A_KY] = kinetic_y[l]

    @ti.func
    def take_scalar_steps(m: ti.template(), ms: ti.template(), a: ti.template(), Y: ti.template(),
                          F: ti.template(), deep: ti.template(), clean: ti.template(), follows: ti.template(),
                          redo, rows, g0, stage, s):
        """rk4-event: the lanes in ``redo`` take step s by the scalar engine from their start
        state in Y (lanes_scalar.scalar_lane, one lane after another); their end state goes
        into their columns of Y, their F, δmax and flags state into F, deep, clean, follows."""
        redo_bits = 0
        clean_bits = 0
        for l in ti.static(range(W)):
            redo_bits |= redo[l] << l
            clean_bits |= clean[l] << l
            if redo[l] != 0:
                store_lane(a.y, Lo.S_STATE, rows[l], Y, l)
        for l in range(W):
            if (redo_bits >> l) & 1 != 0:
                lanes_scalar.scalar_lane(ms, a, g0 + l, lanes_scalar.EVENT_STEP, stage, s, (clean_bits >> l) & 1)
        # read back into fresh locals and merge whole rows (element writes into the loop's
        # own state matrix made the masked loop 3-4x slower, measured)
        Y_new = m.state(0.0)
        F_new = m.lane(0.0)
        deep_new = m.lane(0.0)
        clean_new = m.lane_int(0)
        follows_new = m.lane_int(0)
        for l in ti.static(range(W)):
            r = rows[l]
            load_lane(a.y, Lo.S_STATE, r, Y_new, l)
            F_new[l] = a.out[r, lanes_scalar.OUT_F]
            deep_new[l] = a.out[r, lanes_scalar.OUT_DEEP]
            clean_new[l] = ti.cast(a.out[r, lanes_scalar.OUT_CLEAN], ti.i32)
            follows_new[l] = ti.cast(a.out[r, lanes_scalar.OUT_FOLLOWS], ti.i32)
        taken = redo != 0
        for q in ti.static(range(m.size)):
            Y[q, :] = ti.select(taken, Y_new[q, :], Y[q, :])
        F = ti.select(taken, F_new, F)
        deep = ti.select(taken, deep_new, deep)
        clean = ti.select(taken, clean_new, clean)
        follows = ti.select(taken, follows_new, follows)

    @ti.kernel
    def advance(y_arr: ti.types.ndarray(), xi: ti.types.ndarray(), active: ti.types.ndarray(),
                params: ti.types.ndarray(), sched: ti.types.ndarray(), stage_steps: ti.types.ndarray(),
                body: ti.types.ndarray(), tab_wall: ti.types.ndarray(), tab_cells: ti.types.ndarray(),
                tab_count: ti.types.ndarray(), tab_geom: ti.types.ndarray(), acc: ti.types.ndarray(),
                ist: ti.types.ndarray(), fst: ti.types.ndarray(), rec_cols: ti.types.ndarray(),
                events: ti.types.ndarray(), noise_key: ti.types.ndarray(), lane_out: ti.types.ndarray(),
                box_length: float, cell_width: float, dt: float, rec_every: ti.i64,
                overlap_limit: float, finite_bound: float, tolerance: float,
                step_begin: ti.i64, step_end: ti.i64):
        """Advance every running replica from step_begin to step_end, W per thread (no records).
        lane_out [R, lanes_scalar.OUT_SIZE]: scratch of rk4-event's scalar work."""
        n_stages = stage_steps.shape[0]
        R = y_arr.shape[0]
        walls = wall_table(tab_geom)
        ti.loop_config(block_dim=block)
        for it in range((R + W - 1) // W * block):
            if it % block == 0:
                g0 = it // block * W
                rows = m.lane_int(0)
                live = m.lane_int(0)
                for l in ti.static(range(W)):
                    rows[l] = ti.min(g0 + l, R - 1)  # padding lanes: copies of the last replica, never stored
                    live[l] = ti.select(g0 + l < R and ist[rows[l], Lo.I_STATUS] == Lo.STATUS_OK, 1, 0)
                first_live = -1  # the row of the group's first running replica
                for l in ti.static(range(W)):
                    if first_live < 0 and live[l] != 0:
                        first_live = rows[l]
                if first_live >= 0:
                    Y = m.state(0.0)
                    dY = m.state(0.0)
                    height = m.lane(0.0)
                    offset = m.lane(0.0)
                    stiffness = m.lane(0.0)
                    damping = m.lane(0.0)
                    external_force = m.lane(0.0)
                    wall_mass = m.lane(0.0)
                    spring = m.lane(0.0)
                    noise_sigma = m.lane(0.0)
                    noise_sigma_spin = m.lane(0.0)
                    deepest = m.lane(0.0)
                    for l in ti.static(range(W)):
                        r = rows[l]
                        load_lane(y_arr, Lo.S_STATE, r, Y, l)
                        if ti.static(m.verlet):
                            load_lane(y_arr, Lo.S_K1, r, dY, l)
                        height[l] = params[r, Lo.P_HEIGHT]
                        offset[l] = params[r, Lo.P_OFFSET]
                        stiffness[l] = params[r, Lo.P_K]
                        damping[l] = params[r, Lo.P_ETA]
                        external_force[l] = params[r, Lo.P_FORCE]
                        wall_mass[l] = params[r, Lo.P_WALL_MASS]
                        spring[l] = params[r, Lo.P_SPRING]
                        noise_sigma[l] = params[r, Lo.P_NOISE]
                        noise_sigma_spin[l] = params[r, Lo.P_NOISE_SPIN]
                        deepest[l] = fst[r, Lo.F_DEEPEST]
                    radius = ti.Vector([body[i, 0] for i in ti.static(range(m.n))])
                    mass = ti.Vector([body[i, 1] for i in ti.static(range(m.n))])
                    inertia = ti.Vector([body[i, 2] for i in ti.static(range(m.n))])
                    g = ti.static(LaneGroup(height, offset, stiffness, damping, external_force, wall_mass, spring,
                                            radius, mass, inertia, walls, box_length))
                    # stages are shared by all replicas: the group's stage is its first live lane's
                    stage = ist[first_live, Lo.I_STAGE]
                    while stage < n_stages - 1 and step_begin >= stage_steps[stage, Lo.ST_END]:
                        stage += 1
                    stage_start = stage_steps[stage, Lo.ST_START]
                    stage_window = stage_steps[stage, Lo.ST_WINDOW]
                    stage_end = stage_steps[stage, Lo.ST_END]
                    v_now = m.lane(0.0)
                    f_max = m.lane(0.0)
                    f_min = m.lane(0.0)
                    kinetic_x = m.lane(0.0)
                    kinetic_y = m.lane(0.0)
                    for l in ti.static(range(W)):
                        v_now[l] = sched[rows[l], stage, Lo.SCH_V]
                        f_max[l] = acc[rows[l], stage, Lo.A_FMAX]
                        f_min[l] = acc[rows[l], stage, Lo.A_FMIN]
                        kinetic_x[l] = acc[rows[l], stage, Lo.A_KX]
                        kinetic_y[l] = acc[rows[l], stage, Lo.A_KY]
                    refresh = step_begin == 0
                    # rk4-event: the window of touching contacts at the step start, and per lane
                    # whether the last step ended clean (the scalar engine's `synced`) and the
                    # flags follow δ; a lane that is both takes the step masked
                    start_first = m.window_first(0.0)
                    start_last = m.window_first(0.0)
                    start_touch = m.window_touch(0)
                    start_pair = m.window_pair(0)
                    clean = m.lane_int(1)
                    follows = m.lane_int(0)
                    arrays = ti.static(lanes_scalar.Arrays(y_arr, xi, active, params, sched, body, tab_wall,
                                                           tab_cells, tab_count, tab_geom, ist, events, lane_out,
                                                           walls, box_length, cell_width, dt, tolerance))
                    if ti.static(m.event):
                        start_first, start_last, start_touch, start_pair = contact_window(m, g, Y)
                        for l in range(W):  # the scalar engine syncs the flags as a chunk starts
                            if g0 + l < R:
                                if ist[g0 + l, Lo.I_STATUS] == Lo.STATUS_OK:
                                    lanes_scalar.scalar_lane(ms, arrays, g0 + l, lanes_scalar.SYNC, stage, step_begin,
                                                             True)
                        for l in ti.static(range(W)):
                            follows[l] = ti.cast(lane_out[rows[l], lanes_scalar.OUT_FOLLOWS], ti.i32)
                    s = step_begin
                    # rk4-event: a lane whose step must be taken by the scalar engine stops the inner
                    # (masked) loop before the step changes anything; the scalar engine takes it for
                    # those lanes (their columns of Y then hold the end state: `pending`), and the
                    # inner loop takes step s again, keeping the pending lanes' results (measured: the
                    # scalar work inside the masked loop made it 3.4x slower, W = 8, N = 1)
                    pending = m.lane_int(0)
                    redo = m.lane_int(0)
                    pending_F = m.lane(0.0)
                    pending_deep = m.lane(0.0)
                    again = 0  # 1 while step s is taken again after the scalar work
                    while s < step_end:
                        stopped_for_scalar = 0
                        while s < step_end:
                            while stage < n_stages - 1 and s >= stage_end:
                                for l in ti.static(range(W)):
                                    if live[l] != 0:
                                        store_stage_sums(acc, rows[l], stage, f_max, f_min, kinetic_x, kinetic_y, l)
                                stage += 1
                                stage_start = stage_steps[stage, Lo.ST_START]
                                stage_window = stage_steps[stage, Lo.ST_WINDOW]
                                stage_end = stage_steps[stage, Lo.ST_END]
                                for l in ti.static(range(W)):
                                    v_now[l] = sched[rows[l], stage, Lo.SCH_V]
                                    f_max[l] = acc[rows[l], stage, Lo.A_FMAX]
                                    f_min[l] = acc[rows[l], stage, Lo.A_FMIN]
                                    kinetic_x[l] = acc[rows[l], stage, Lo.A_KX]
                                    kinetic_y[l] = acc[rows[l], stage, Lo.A_KY]
                            if s == stage_start:
                                if ti.static(not m.dynamic_wall):
                                    Y[m.wb + Lo.WV, :] = v_now
                                refresh = True
                            if s == stage_window and again == 0:
                                Y[m.wb + Lo.WIF, :] = m.lane(0.0)
                                Y[m.wb + Lo.WIN, :] = m.lane(0.0)
                                f_max = m.lane(-1e300)
                                f_min = m.lane(1e300)
                                kinetic_x = m.lane(0.0)
                                kinetic_y = m.lane(0.0)
                                for l in ti.static(range(W)):
                                    if live[l] != 0:
                                        for i in ti.static(range(m.n)):
                                            acc[rows[l], stage, Lo.ACC_FIXED + i] = Y[Lo.PARTICLE_STRIDE * i + Lo.PX, l]
                            F = m.lane(0.0)
                            deep = m.lane(0.0)
                            if ti.static(m.verlet):
                                if refresh:
                                    dY, _, _, _, _ = derivative(m, g, Y, v_now, None)
                                    refresh = False
                                F, deep = verlet(m, g, Y, dY, dt, v_now)
                            elif ti.static(m.event):
                                frozen = ti.static(Window(start_first, start_last, start_touch, start_pair))
                                Y_end, F_start, deep_step = rk4(m, g, Y, dt, v_now, frozen)
                                for q in ti.static(range(m.size)):  # pending lanes: Y holds their end state
                                    Y_end[q, :] = ti.select(pending != 0, Y[q, :], Y_end[q, :])
                                F = ti.select(pending != 0, pending_F, F_start)
                                # rk4_event's δmax: max(0, δmax of its sub-steps)
                                deep = ti.select(pending != 0, pending_deep, ti.max(m.lane(0.0), deep_step))
                                end_first, end_last, end_touch, end_pair = contact_window(m, g, Y_end)
                                changed = window_changed(m, g, ti.static(Window(end_first, end_last, end_touch,
                                                                                end_pair)), frozen)
                                redo = ti.select((live != 0) & (pending == 0)
                                                 & ((clean == 0) | (follows == 0) | (changed != 0)),
                                                 m.lane_int(1), m.lane_int(0))
                                if (redo != 0).any():
                                    stopped_for_scalar = 1
                                    break
                                Y = Y_end
                                start_first = end_first
                                start_last = end_last
                                start_touch = end_touch
                                start_pair = end_pair
                                pending = m.lane_int(0)
                                again = 0
                            else:
                                Y_end, F_start, deep_step = rk4(m, g, Y, dt, v_now, None)
                                F = F_start
                                deep = deep_step
                                Y = Y_end
                            if ti.static(m.noise):
                                kicked = kick(m, Y, noise_sigma, noise_sigma_spin, noise_key, rows, s, dt)
                                if ti.static(m.verlet):  # its stored dY/dt must see the kick
                                    if (kicked != 0).any():
                                        fresh, _, _, _, _ = derivative(m, g, Y, v_now, None)
                                        for q in ti.static(range(m.size)):
                                            dY[q, :] = ti.select(kicked != 0, fresh[q, :], dY[q, :])
                            if s >= stage_window:
                                f_max = ti.max(f_max, F)
                                f_min = ti.min(f_min, F)
                                kx = m.lane(0.0)
                                ky = m.lane(0.0)
                                for i in ti.static(range(m.n)):
                                    b = Lo.PARTICLE_STRIDE * i
                                    kx += mass[i] * Y[b + Lo.PVX, :] ** 2
                                    ky += mass[i] * Y[b + Lo.PVY, :] ** 2
                                kinetic_x += kx * dt
                                kinetic_y += ky * dt
                            deepest = ti.max(deepest, deep)
                            # guard: a lane that blows up stops alone; its state is stored as the
                            # scalar engine stores it when it breaks out of its loop
                            bad = guard(m, g, Y, deep, overlap_limit, finite_bound)
                            if ((bad != 0) & (live != 0)).any():
                                for l in ti.static(range(W)):
                                    if live[l] != 0 and bad[l] != 0:
                                        r = rows[l]
                                        ist[r, Lo.I_STATUS] = bad[l]
                                        ist[r, Lo.I_STOP_STEP] = ti.cast(s + 1, ti.i32)
                                        fst[r, Lo.F_STOP_VALUE] = deep[l]
                                        store_stage_sums(acc, r, stage, f_max, f_min, kinetic_x, kinetic_y, l)
                                        fst[r, Lo.F_DEEPEST] = deepest[l]
                                        ist[r, Lo.I_STAGE] = stage
                                        store_lane(y_arr, Lo.S_STATE, r, Y, l)
                                        if ti.static(m.verlet):
                                            store_lane(y_arr, Lo.S_K1, r, dY, l)
                                        live[l] = 0
                                if (live == 0).all():
                                    break
                            if s + 1 == stage_end:
                                window = (stage_end - stage_window) * dt
                                for l in ti.static(range(W)):
                                    if live[l] != 0:
                                        r = rows[l]
                                        acc[r, stage, Lo.A_F] = Y[m.wb + Lo.WIF, l] / window
                                        acc[r, stage, Lo.A_N] = Y[m.wb + Lo.WIN, l] / window
                                        for i in ti.static(range(m.n)):
                                            acc[r, stage, Lo.ACC_FIXED + m.n + i] = (
                                                Y[Lo.PARTICLE_STRIDE * i + Lo.PX, l] - acc[r, stage, Lo.ACC_FIXED + i]) \
                                                / window
                            s += 1
                        if stopped_for_scalar == 0:
                            break
                        if ti.static(m.event):
                            take_scalar_steps(m, ms, arrays, Y, pending_F, pending_deep, clean, follows, redo, rows, g0,
                                              stage, s)
                            pending = redo
                            again = 1
                    for l in ti.static(range(W)):
                        if live[l] != 0:
                            r = rows[l]
                            store_stage_sums(acc, r, stage, f_max, f_min, kinetic_x, kinetic_y, l)
                            fst[r, Lo.F_DEEPEST] = deepest[l]
                            ist[r, Lo.I_STAGE] = stage
                            store_lane(y_arr, Lo.S_STATE, r, Y, l)
                            if ti.static(m.verlet):
                                store_lane(y_arr, Lo.S_K1, r, dY, l)

    return advance
