"""Kernels of the many-disc engine: velocity Verlet with cell + neighbour lists.

``build(LayerFeatures)`` returns compiled kernels (cached per features):

- ``advance``: ``n_steps`` steps, replicas in parallel (one task per replica, its discs in
  turn, the time loop inside): half neighbour lists (``half_list``);
- ``march``: ``n_steps`` steps, discs in parallel inside a replica on the CPU (one task per
  thread for the whole launch, each with a contiguous share of the slots, the tasks meeting at
  spin barriers): half lists with lower lists (``lower_lists``), ``advance``'s bits;
- ``step``: ``steps_per_launch`` time steps, discs in parallel inside a replica (CUDA's form: a
  Taichi parallel loop per phase): full neighbour lists;
- ``prime``: builds the neighbour lists and the forces of the start state (before step 0
  and after every change of stage);
- ``pair_forces``: the pair forces alone from the neighbour list, changing nothing (tests
  compare them with the O(N²) loop of :func:`all_pairs`).

One step (for each replica r):

    A  (discs)    v½ = v + ½h a;  x += h v½;  v_pred = v½ + ½h a;  θ, ω the same; disc 0 moves
                  the upper wall the same way (X, and H under a load) and P += h v;
                  if a rebuild is due: the disc goes into its cell (atomic slot);
                  half lists: the wall forces on the disc start its force sums
    L  (discs, only if a rebuild is due)  neighbour list of each disc: every j within
                  r_i + r_j + skin in the 3 × 3 cells (periodic in x), sorted by j (half
                  lists: j > i only); ξ, u_t and contact flags carried over from the previous list
    F  (discs)    forces at the new positions with v_pred (contact.contact_force; walls by
                  the floor() rule of the small-N engine, pairs from the list); a = F/m;
                  v = v½ + ½h a; ξ ← ξ + h u_t while touching, ξ = 0 once a contact ends;
                  guard flags; the displacement after the next drift (stored per disc)
    G  (replicas) F = Σ upper-wall f_x, N = -Σ f_y, the deepest overlap and the largest
                  displacement (serial: the same at any thread count); wall acceleration
                  (drives.wall_acceleration, and (N - P)/M in y under a load); ∫F dt, ∫N dt by
                  the trapezoid rule; guard status; a rebuild is due when some disc will have
                  moved more than skin/2

Two list kinds, both with every sum in a fixed order (so a run is bitwise the same on any
number of threads; ``march`` shares the half lists out among tasks, its docstring says how):

- full lists (``step``, discs in parallel): the forces on i are summed over its own list,
  walls first, then j ascending; each pair is evaluated twice, once from each side with
  negated inputs, and no disc writes another's sums (no atomics on forces). Two parallel
  loops per step (threads meet twice): A with the G of the step before done by the task of
  disc 0, then L and F in one loop (a disc's list is read only by itself); one more loop per
  launch closes its last step (``step``'s docstring says how the flags are kept per step parity).
- half lists (``advance``, one replica at a time): each pair once, in the list of its lower
  slot i; f_ij is added to i's sum and -f_ij to j's (Newton's third law, as LAMMPS' half
  lists). Disc i's sums are started with its wall forces in A, receive the pairs (k, i) of
  every k < i when k is evaluated, then its own pairs (i, j > i) in j order: the same order
  as the full list, so without tangential forces (where f_ji = -f_ij bit for bit) both kinds
  give the same numbers bit for bit; with tangential forces the slip of a pair is computed
  once rather than from each side (r_i ω_i + r_j ω_j summed in one order) and the two
  kinds agree to round-off (tested). During a step ps[AX, AY, CN, AL] hold the running sums
  (force, pair contacts, torque); between steps the accelerations.
"""

import dataclasses
import functools

import taichi as ti

from ..contact import contact_force, lever_arm, spring_energy
from ..drives import wall_acceleration
from ..geometry import BOX_ORIGIN, minimum_image, wrap
from ..runtime import with_ir_passes

vec2 = ti.math.vec2

# per-disc floats ps[r, i, :]: what a neighbour reads (and, with half lists, adds to) comes
# first: position, predicted velocity, radius, predicted spin, then the sums AX, AY (force,
# then acceleration), CN (pair contacts), AL (torque, then angular acceleration); then the state,
# the list origin, the upper-wall force, elastic energy, the body, displacement and overlap
(PX, PY, VPX, VPY, RAD, OMP, AX, AY, CN, AL, VX, VY, TH, OM, XB, YB, FWX, FWY, EL,
 MASS, INER, D2, DEEP) = range(23)
NPS = 23
# per-replica floats wall[r, :]: the upper wall and bookkeeping, then the parameters;
# W_D2 + p: the largest displacement² of a step of parity p (discs in parallel: atomic max)
(W_X, W_V, W_VP, W_A, W_P, W_H, W_HV, W_HVP, W_HA, W_F, W_N, W_IF, W_IN, W_FMAX, W_FMIN,
 W_D2, W_D2_ODD, W_DEEP, W_STOP, W_STOPV, W_TIME) = range(21)
NW = 21
(P_K, P_ETA, P_KT, P_OFFSET, P_FORCE, P_MASS, P_SPRING, P_LOAD, P_V, P_ETAT,
 P_PERIOD0, P_RADIUS0, P_REACH0, P_PERIOD1, P_RADIUS1, P_REACH1) = range(NW, NW + 16)
NWALL = NW + 16
# per-replica integers ctl[r, :]; C_EVENTS: pair events logged since the log was last drained.
# Replicas in parallel: C_BAD collects the guard's flags (sticky), the cell buffer 0 is used.
# Discs in parallel: a step of parity p = (C_PARITY + k) % 2 (k-th step of a launch) flags into
# C_BAD + p, bins into the cell buffer p, whose C_DIRTY + p says it must be cleared (step kernel)
(C_STATUS, C_BAD, C_BAD_ODD, C_REBUILD, C_REBUILDS, C_BEGINS, C_WINDOW, C_EVENTS, C_PARITY, C_DIRTY,
 C_DIRTY_ODD) = range(11)
NC = 11
# march's exported pair terms pe[r, j, b, :] (b: the place of k in j's lower list): force on k, touching, torque on j
PE_X, PE_Y, PE_HIT, PE_TORQUE = range(4)
NPE = 4
# march's share lists ml[r, :, :] (int) and mf[r, :, :] (float), one segment per task w: its slots
# [lo, hi) of replica r. Rows lo.. of ml[r, :, ML_EXPORTERS] / ml[r, :, ML_IMPORTERS]: the discs whose
# half list holds a j >= hi / whose lower list holds a k < lo (made at a launch's start and with the
# lists); rows lo.. of mf[r, :, 0:2]: the upper-wall forces (f_x, f_y) of the step, nonzero ones only,
# in slot order. Rows n + w: the segment's counts ml[r, n + w, ML_*] and its deepest overlap of the
# step mf[r, n + w, 0].
ML_EXPORTERS, ML_IMPORTERS, ML_UPPER = range(3)
NML = 3
# march's sync[:]: sync[0] the barrier's arrivals, sync[1] the walls moved, then per task w the turns of
# its spin loops in the last launch, sync[SYNC_SPINS + NSPIN w + p], after phase p: waiting for the
# wall (G and the wall's move by slot 0's task), then at the barriers after A, L, E and S
SPIN_PHASES = ("wall", "A", "L", "E", "S")
NSPIN = len(SPIN_PHASES)
SYNC_SPINS = 2
# pair-event log ev[r, e, :] (``collisions``): time, the two memory slots (lower first), +1 begin / -1 end
EV_T, EV_I, EV_J, EV_SIGN = range(4)
# neighbour lists nb[b, r, i, :] (b = 0 the list, b = 1 the previous one while rebuilding):
# K entries 2 j + flag (flag: touching, with ``track``), then the count, then pair contacts now
STATUS_OK, STATUS_NONFINITE, STATUS_OVERLAP, STATUS_ESCAPED, STATUS_CROWDED = 0, 1, 2, 3, 4
STATUS_NAMES = {0: "ok", 1: "non-finite state (NaN or Inf)", 2: "overlap deeper than the limit",
                3: "a particle left the channel (y < 0 or y > h: tunnelled through a wall)",
                4: "neighbour list or cell full (more discs crowded together than allowed for)"}
#: slots of wall-contact history per disc and wall (candidate semicircles of one lookup)
WALL_SLOTS = 4
NO_KEY = -1.0e300
#: replicas-in-parallel kernel: a padded outer loop so that each replica is its own CPU task
#: (the small-N engine's REPLICA_BLOCK, taifric.kernels: a loop of only R iterations runs on one thread)
REPLICA_BLOCK = 1024


@dataclasses.dataclass(frozen=True)
class LayerFeatures:
    """Compile-time choices of the many-disc kernels."""

    drive: str = "velocity"
    load: bool = False              # upper wall free in y under the normal load P
    tangential: bool = False        # K_t or η_t nonzero: per-contact ξ in the lists
    rotation: bool = False
    clamp: bool = False
    contact_lever: bool = False
    track: bool = False             # contact flags: count contacts that begin (collision rate)
    collisions: bool = False        # log pair events (begin / end) into ev (needs track)
    half_list: bool = False         # half lists (advance, march); else full (step)
    lower_lists: bool = False       # half lists that also keep each disc's lower neighbours (march)
    steps_per_launch: int = 1
    max_neighbours: int = 16
    cell_capacity: int = 16


@functools.lru_cache(maxsize=None)
def build(features: LayerFeatures):
    DRIVE = features.drive
    DYNAMIC = DRIVE != "velocity"
    LOAD = features.load
    TANG = features.tangential
    ROT = features.rotation
    CLAMP = features.clamp
    CPOINT = features.contact_lever
    TRACK = features.track or features.collisions
    LOG = features.collisions
    HALF = features.half_list
    SPL = features.steps_per_launch
    K = features.max_neighbours
    CAP = features.cell_capacity
    MW = WALL_SLOTS
    LOWER = features.lower_lists
    COUNT = K          # nb[b, r, i, COUNT]: entries in the list
    CONTACTS = K + 1   # nb[0, r, i, CONTACTS]: pair contacts touching now
    LOW = K + 2        # lower lists: nb[0, r, i, LOW + m] the m-th k < i with i in k's half list (ascending)
    LOW_COUNT = 2 * K + 2

    @ti.func
    def cell_of(ps: ti.template(), r, i, box_length, cell_x, nx, cell_y, ny):
        cx = ti.cast(ti.floor(wrap(ps[r, i, PX] - BOX_ORIGIN, box_length) / cell_x), ti.i32)
        cy = ti.cast(ti.floor(ps[r, i, PY] / cell_y), ti.i32)
        return ti.min(ti.max(cx, 0), nx - 1), ti.min(ti.max(cy, 0), ny - 1)

    @ti.func
    def separation(ps: ti.template(), r, i, j, box_length):
        """x_i - x_j, minimum image in x (geometry.minimum_image)."""
        return vec2(minimum_image(ps[r, i, PX] - ps[r, j, PX], box_length), ps[r, i, PY] - ps[r, j, PY])

    # ------------------------------------------------------------------ neighbour lists
    @ti.func
    def bin_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                 ctl: ti.template(), r, i, box_length, cell_x, nx, cell_y, ny, cb, bad_slot):
        """Put disc i in its cell of the buffer starting at cell cb (slot by atomic count) and keep
        its list as the previous one."""
        cx, cy = cell_of(ps, r, i, box_length, cell_x, nx, cell_y, ny)
        c = cb + cy * nx + cx
        slot = ti.atomic_add(cells[r, c, 0], 1)
        if slot < CAP:
            cells[r, c, 1 + slot] = i
        else:
            ti.atomic_max(ctl[r, bad_slot], STATUS_CROWDED)
        ps[r, i, XB] = ps[r, i, PX]
        ps[r, i, YB] = ps[r, i, PY]
        count = nb[0, r, i, COUNT]
        nb[1, r, i, COUNT] = count
        if ti.static(TANG or TRACK):
            for a in range(count):
                nb[1, r, i, a] = nb[0, r, i, a]
                if ti.static(TANG):
                    nx_[1, r, i, a, 0] = nx_[0, r, i, a, 0]
                    nx_[1, r, i, a, 1] = nx_[0, r, i, a, 1]

    @ti.func
    def sort_entries(nb: ti.template(), r, i, first, count):
        """Insertion sort of nb[0, r, i, first:first + count] (a short list, nearly sorted)."""
        for a in range(first + 1, first + count):
            v = nb[0, r, i, a]
            b = a - 1
            while b >= first and nb[0, r, i, b] > v:
                nb[0, r, i, b + 1] = nb[0, r, i, b]
                b -= 1
            nb[0, r, i, b + 1] = v

    @ti.func
    def list_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                  ctl: ti.template(), r, i, box_length, cell_x, nx, cell_y, ny, skin, cb, bad_slot):
        """Neighbour list of disc i: every j within r_i + r_j + skin in the 3 x 3 cells around it
        (periodic in x; fewer columns when the box has fewer than 3), j > i only for a half list,
        sorted by j; ξ, u_t and contact flags carried over from the previous list. With lower
        lists the k < i in reach are kept too, ascending, in nb[0, r, i, LOW:] (march's imports)."""
        cx, cy = cell_of(ps, r, i, box_length, cell_x, nx, cell_y, ny)
        span = ti.min(nx, 3)
        start = -1 if nx >= 3 else 0
        count = 0
        lower = 0
        for oy in range(-1, 2):
            yy = cy + oy
            if 0 <= yy < ny:
                for ox in range(span):
                    c = cb + yy * nx + (cx + start + ox + nx) % nx
                    for m in range(ti.min(cells[r, c, 0], CAP)):
                        j = cells[r, c, 1 + m]
                        if j != i:
                            reach = ps[r, i, RAD] + ps[r, j, RAD] + skin
                            if separation(ps, r, i, j, box_length).norm_sqr() < reach * reach:
                                if j > i or not ti.static(HALF):
                                    if count < K:
                                        nb[0, r, i, count] = 2 * j
                                    else:
                                        ti.atomic_max(ctl[r, bad_slot], STATUS_CROWDED)
                                    count += 1
                                elif ti.static(LOWER):
                                    if lower < K:
                                        nb[0, r, i, LOW + lower] = j
                                    else:
                                        ti.atomic_max(ctl[r, bad_slot], STATUS_CROWDED)
                                    lower += 1
        count = ti.min(count, K)
        sort_entries(nb, r, i, 0, count)   # the order of every force sum is fixed
        nb[0, r, i, COUNT] = count
        if ti.static(LOWER):
            lower = ti.min(lower, K)
            sort_entries(nb, r, i, LOW, lower)
            nb[0, r, i, LOW_COUNT] = lower
        if ti.static(TANG or TRACK):
            old = nb[1, r, i, COUNT]
            p = 0
            for a in range(count):
                j = nb[0, r, i, a] // 2
                while p < old and nb[1, r, i, p] // 2 < j:
                    p += 1
                found = p < old and nb[1, r, i, p] // 2 == j
                if ti.static(TANG):
                    nx_[0, r, i, a, 0] = nx_[1, r, i, p, 0] if found else 0.0
                    nx_[0, r, i, a, 1] = nx_[1, r, i, p, 1] if found else 0.0
                if ti.static(TRACK):
                    if found:
                        nb[0, r, i, a] = 2 * j + nb[1, r, i, p] % 2

    # ------------------------------------------------------------------ forces
    @ti.func
    def wall_contacts(ps: ti.template(), wx: ti.template(), wall: ti.template(), r, i, h_xi, update: ti.template()):
        """Forces of both walls on disc i at its position and predicted velocity; with
        ``update`` the wall-contact history (ξ by semicircle) advances by h_xi u_t. Returns
        (force, torque, upper-wall force, elastic energy, deepest overlap)."""
        radius_i = ps[r, i, RAD]
        pos_i = vec2(ps[r, i, PX], ps[r, i, PY])
        vel_i = vec2(ps[r, i, VPX], ps[r, i, VPY])
        spin_i = 0.0
        if ti.static(ROT):
            spin_i = ps[r, i, OMP]
        stiffness = wall[r, P_K]
        damping = wall[r, P_ETA]
        stiffness_t = wall[r, P_KT]
        damping_t = wall[r, P_ETAT]
        force = vec2(0.0, 0.0)
        torque = 0.0
        upper = vec2(0.0, 0.0)
        elastic = 0.0
        deepest = 0.0
        for w in ti.static(range(2)):
            shift = 0.0
            centre_y = 0.0
            wall_velocity = vec2(0.0, 0.0)
            if ti.static(w == 1):
                shift = wall[r, P_OFFSET] + wall[r, W_X]
                centre_y = wall[r, W_H]
                wall_velocity = vec2(wall[r, W_VP], wall[r, W_HVP])
            u = pos_i.x - BOX_ORIGIN - shift
            # a disc farther than r_i + r_w from the wall's centre line touches none of it
            count = 0
            first = 0
            period = wall[r, P_PERIOD0 + 3 * w]
            radius_w = wall[r, P_RADIUS0 + 3 * w]
            reach = wall[r, P_REACH0 + 3 * w]
            if ti.abs(pos_i.y - centre_y) < radius_i + radius_w:
                # the same floor() rule as the small-N engine's regular walls
                first = ti.cast(ti.ceil((u - reach) / period), ti.i32)
                count = ti.cast(ti.floor((u + reach) / period), ti.i32) - first + 1
            # a disc with no candidate of this wall and no history of it kept (slots below the last
            # count hold keys, the rest NO_KEY, 0, 0: slot 0 tells) skips it: its history stays as the
            # stores would write it (tangential layers: 12 loads and 12 stores a wall saved per disc)
            active = count > 0
            if ti.static(TANG):
                active = active or wx[r, i, w, 0, 0] != NO_KEY
            if active:
                old_key = ti.Vector([0.0] * MW)
                old_xi = ti.Vector([0.0] * MW)
                old_slip = ti.Vector([0.0] * MW)
                if ti.static(TANG):
                    for s in ti.static(range(MW)):
                        old_key[s] = wx[r, i, w, s, 0]
                        old_xi[s] = wx[r, i, w, s, 1]
                        old_slip[s] = wx[r, i, w, s, 2]
                for q in ti.static(range(MW)):
                    key = NO_KEY
                    xi_new = 0.0
                    slip_new = 0.0
                    if q < count:
                        j = first + q
                        key = ti.cast(j, ti.f64)
                        sep = vec2(u - j * period, pos_i.y - centre_y)
                        dist = sep.norm()
                        overlap = radius_i + radius_w - dist
                        if overlap > 0.0:
                            xi_used = 0.0
                            if ti.static(TANG):
                                for s in ti.static(range(MW)):
                                    if old_key[s] == key:
                                        xi_used = old_xi[s] + h_xi * old_slip[s]
                            f, slip, ft = contact_force(sep / dist, overlap, wall_velocity - vel_i, radius_i,
                                                        spin_i, radius_w, 0.0, xi_used, stiffness, damping,
                                                        stiffness_t, damping_t, CLAMP, TANG)
                            force += f
                            if ti.static(w == 1):
                                upper += f
                            elastic += spring_energy(overlap, stiffness)
                            deepest = ti.max(deepest, overlap)
                            if ti.static(TANG):
                                xi_new = xi_used
                                slip_new = slip
                                elastic += spring_energy(xi_used, stiffness_t)
                                if ti.static(ROT):
                                    torque += lever_arm(radius_i, overlap, CPOINT) * ft
                    if ti.static(TANG and update):
                        wx[r, i, w, q, 0] = key
                        wx[r, i, w, q, 1] = xi_new
                        wx[r, i, w, q, 2] = slip_new
        return force, torque, upper, elastic, deepest

    @ti.func
    def log_event(ctl: ti.template(), ev: ti.template(), wall: ti.template(), r, i, j, sign, h_xi):
        """Append (t, i, j, sign) to the replica's pair-event log (t of the positions evaluated:
        the step's end, t + h_xi); counted even when the log is full (Python counts the lost)."""
        e = ti.atomic_add(ctl[r, C_EVENTS], 1)
        if e < ev.shape[1]:
            ev[r, e, EV_T] = wall[r, W_TIME] + h_xi
            ev[r, e, EV_I] = i
            ev[r, e, EV_J] = j
            ev[r, e, EV_SIGN] = sign

    @ti.func
    def pair_contact(ps: ti.template(), nb: ti.template(), nx_: ti.template(), wall: ti.template(),
                     r, i, a, j, box_length, h_xi):
        """Entry a (disc j) of i's list: (touching, force on i, slip u_t, ξ used, f_t, overlap)."""
        radius_i = ps[r, i, RAD]
        radius_j = ps[r, j, RAD]
        sep = separation(ps, r, i, j, box_length)
        touch = radius_i + radius_j
        dist2 = sep.norm_sqr()
        hit = dist2 < touch * touch
        f = vec2(0.0, 0.0)
        slip = 0.0
        ft = 0.0
        xi_used = 0.0
        overlap = 0.0
        if hit:
            dist = ti.sqrt(dist2)
            overlap = touch - dist
            if ti.static(TANG):
                xi_used = nx_[0, r, i, a, 0] + h_xi * nx_[0, r, i, a, 1]
            spin_i = 0.0
            spin_j = 0.0
            if ti.static(ROT):
                spin_i = ps[r, i, OMP]
                spin_j = ps[r, j, OMP]
            f, slip, ft = contact_force(sep / dist, overlap,
                                        vec2(ps[r, j, VPX] - ps[r, i, VPX], ps[r, j, VPY] - ps[r, i, VPY]),
                                        radius_i, spin_i, radius_j, spin_j, xi_used, wall[r, P_K], wall[r, P_ETA],
                                        wall[r, P_KT], wall[r, P_ETAT], CLAMP, TANG)
        return hit, f, slip, xi_used, ft, overlap

    @ti.func
    def pair_history(nb: ti.template(), nx_: ti.template(), ctl: ti.template(), ev: ti.template(),
                     wall: ti.template(), r, i, a, j, hit, slip, xi_used, h_xi, counted):
        """After entry a of i's list was evaluated: ξ, u_t stored (or zeroed once apart), the
        contact flag updated; a contact that begins is counted (C_BEGINS) and, like one that
        ends, logged, from the side ``counted`` (the lower slot) only."""
        if ti.static(TANG):
            nx_[0, r, i, a, 0] = xi_used if hit else 0.0
            nx_[0, r, i, a, 1] = slip if hit else 0.0
        if ti.static(TRACK):
            was = nb[0, r, i, a] % 2
            now = 1 if hit else 0
            if now != was:
                nb[0, r, i, a] = 2 * j + now
                if counted:
                    if now == 1:
                        ti.atomic_add(ctl[r, C_BEGINS], 1)
                    if ti.static(LOG):
                        log_event(ctl, ev, wall, r, i, j, 2 * now - 1, h_xi)

    @ti.func
    def full_pairs(ps: ti.template(), nb: ti.template(), nx_: ti.template(), ctl: ti.template(), ev: ti.template(),
                   wall: ti.template(), r, i, box_length, h_xi, update: ti.template(), force0, torque0, elastic0):
        """Pair forces on disc i from its full list (j ascending), added to force0, torque0,
        elastic0 (its walls', so that the sums run in the half lists' order). Returns (force,
        torque, elastic energy (half of each pair's: each pair is seen from both sides),
        deepest overlap, contacts)."""
        force = force0
        torque = torque0
        elastic = elastic0
        deepest = 0.0
        contacts = 0
        for a in range(nb[0, r, i, COUNT]):
            j = nb[0, r, i, a] // 2
            hit, f, slip, xi_used, ft, overlap = pair_contact(ps, nb, nx_, wall, r, i, a, j, box_length, h_xi)
            if hit:
                force += f
                elastic += 0.5 * spring_energy(overlap, wall[r, P_K])
                deepest = ti.max(deepest, overlap)
                contacts += 1
                if ti.static(TANG):
                    elastic += 0.5 * spring_energy(xi_used, wall[r, P_KT])
                    if ti.static(ROT):
                        torque += lever_arm(ps[r, i, RAD], overlap, CPOINT) * ft
            if ti.static(update):
                pair_history(nb, nx_, ctl, ev, wall, r, i, a, j, hit, slip, xi_used, h_xi, j > i)
        return force, torque, elastic, deepest, contacts

    @ti.func
    def reaction_torque(ps: ti.template(), r, j, overlap, ft):
        """The torque of a pair's tangential force on its higher disc j (f_t on j is -f_t t: the same
        sign of torque as on i, both surfaces pushed back); 0 without rotation."""
        torque = 0.0
        if ti.static(TANG and ROT):
            torque = lever_arm(ps[r, j, RAD], overlap, CPOINT) * ft
        return torque

    @ti.func
    def push_pair(sums: ti.template(), r, j, C0: ti.template(), f, torque_j):
        """A touching pair (i, j > i) added to j's sums: -f_ij, a contact, the torque on j."""
        sums[r, j, C0] -= f.x
        sums[r, j, C0 + 1] -= f.y
        sums[r, j, C0 + 2] += 1.0
        if ti.static(TANG and ROT):
            sums[r, j, C0 + 3] += torque_j

    @ti.func
    def half_pairs(ps: ti.template(), nb: ti.template(), nx_: ti.template(), ctl: ti.template(), ev: ti.template(),
                   wall: ti.template(), sums: ti.template(), r, i, box_length, h_xi, C0: ti.template(),
                   update: ti.template(), push_below):
        """Pairs of i's half list (j > i, ascending): f_ij added to i's sums, -f_ij (and the
        torque of j's side, a contact) to j's if j < push_below (march: j's task adds the others,
        export_pairs), in sums[r, ·, C0 + (0: f_x, 1: f_y, 2: contacts, 3: torque)]. i's sums must
        already hold its walls and every pair (k < i, i). Returns i's complete (force, torque,
        contacts) and its pairs' (elastic energy, deepest overlap)."""
        force = vec2(sums[r, i, C0], sums[r, i, C0 + 1])
        contacts = sums[r, i, C0 + 2]
        torque = sums[r, i, C0 + 3]
        elastic = 0.0
        deepest = 0.0
        for a in range(nb[0, r, i, COUNT]):
            j = nb[0, r, i, a] // 2
            hit, f, slip, xi_used, ft, overlap = pair_contact(ps, nb, nx_, wall, r, i, a, j, box_length, h_xi)
            if hit:
                force += f
                contacts += 1.0
                elastic += spring_energy(overlap, wall[r, P_K])
                deepest = ti.max(deepest, overlap)
                if ti.static(TANG):
                    elastic += spring_energy(xi_used, wall[r, P_KT])
                    if ti.static(ROT):
                        torque += lever_arm(ps[r, i, RAD], overlap, CPOINT) * ft
                if j < push_below:
                    push_pair(sums, r, j, C0, f, reaction_torque(ps, r, j, overlap, ft))
            if ti.static(update):
                pair_history(nb, nx_, ctl, ev, wall, r, i, a, j, hit, slip, xi_used, h_xi, 1)
        return force, torque, ti.cast(contacts, ti.i32), elastic, deepest

    @ti.func
    def disc_forces(ps: ti.template(), nb: ti.template(), nx_: ti.template(), wx: ti.template(),
                    wall: ti.template(), ctl: ti.template(), ev: ti.template(), r, i, box_length, h_xi):
        """Full lists: force and torque on disc i (walls, then its list), ξ advanced by h_xi u_t
        (u_t of the previous evaluation). Returns (force, torque, upper-wall force, elastic
        energy, deepest overlap) and stores the pair contacts."""
        force, torque, upper, elastic, deepest = wall_contacts(ps, wx, wall, r, i, h_xi, True)
        f, t, e, d, contacts = full_pairs(ps, nb, nx_, ctl, ev, wall, r, i, box_length, h_xi, True, force, torque,
                                          elastic)
        nb[0, r, i, CONTACTS] = contacts
        return f, t, upper, e, ti.max(deepest, d)

    @ti.func
    def seed_sums(ps: ti.template(), wx: ti.template(), wall: ti.template(), r, i, h_xi):
        """Half lists: disc i's sums start with its wall forces (the full list's order: walls
        first); the upper-wall force, the walls' elastic energy and deepest overlap stored.
        Returns the upper-wall force."""
        force, torque, upper, elastic, deepest = wall_contacts(ps, wx, wall, r, i, h_xi, True)
        ps[r, i, AX] = force.x
        ps[r, i, AY] = force.y
        ps[r, i, CN] = 0.0
        ps[r, i, AL] = torque
        ps[r, i, FWX] = upper.x
        ps[r, i, FWY] = upper.y
        ps[r, i, EL] = elastic
        ps[r, i, DEEP] = deepest
        return upper

    @ti.func
    def close_sums(ps: ti.template(), nb: ti.template(), nx_: ti.template(), ctl: ti.template(), ev: ti.template(),
                   wall: ti.template(), r, i, box_length, h_xi, push_below):
        """Half lists: disc i's own pairs added to its sums (seed_sums, and every k < i done), and to
        those of its j < push_below.
        Returns (force, torque, upper-wall force, elastic energy, deepest overlap)."""
        force, torque, contacts, elastic, deepest = half_pairs(ps, nb, nx_, ctl, ev, wall, ps, r, i, box_length,
                                                               h_xi, AX, True, push_below)
        nb[0, r, i, CONTACTS] = contacts
        return (force, torque, vec2(ps[r, i, FWX], ps[r, i, FWY]), ps[r, i, EL] + elastic,
                ti.max(ps[r, i, DEEP], deepest))

    @ti.func
    def store_forces(ps: ti.template(), r, i, force, torque, upper, elastic, deepest):
        ps[r, i, AX] = force.x / ps[r, i, MASS]
        ps[r, i, AY] = force.y / ps[r, i, MASS]
        ps[r, i, AL] = 0.0
        if ti.static(ROT):
            ps[r, i, AL] = torque / ps[r, i, INER]
        ps[r, i, FWX] = upper.x
        ps[r, i, FWY] = upper.y
        ps[r, i, EL] = elastic
        ps[r, i, DEEP] = deepest

    @ti.func
    def wall_sums(ps: ti.template(), n, r):
        """F = Σ f_x and N = -Σ f_y of the upper wall's contacts, the deepest overlap and the
        largest displacement (serial: a fixed order; no atomics)."""
        F = 0.0
        N = 0.0
        deep = 0.0
        d2 = 0.0
        for i in range(n):
            F += ps[r, i, FWX]
            N -= ps[r, i, FWY]
            deep = ti.max(deep, ps[r, i, DEEP])
            d2 = ti.max(d2, ps[r, i, D2])
        return F, N, deep, d2

    @ti.func
    def wall_accelerations(wall: ti.template(), r, F, N):
        wall[r, W_A] = wall_acceleration(DRIVE, F, wall[r, P_FORCE], wall[r, P_MASS],
                                         wall[r, P_SPRING], wall[r, W_P], wall[r, W_X])
        if ti.static(LOAD):
            wall[r, W_HA] = (N - wall[r, P_LOAD]) / wall[r, P_MASS]

    @ti.func
    def clear_cells(cells: ti.template(), r, first, count):
        for c in range(first, first + count):
            cells[r, c, 0] = 0

    # ------------------------------------------------------------------ kernels
    Arr = ti.types.ndarray()

    @ti.kernel
    def prime(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr, ev: Arr,
              box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float):
        """Neighbour lists and forces (accelerations, F, N) of the current state (Verlet's refresh)."""
        R = ps.shape[0]
        n = ps.shape[1]
        for r in range(R):
            clear_cells(cells, r, 0, cells.shape[1])
            wall[r, W_VP] = wall[r, W_V]
            wall[r, W_HVP] = wall[r, W_HV]
        for r, i in ti.ndrange(R, n):
            ps[r, i, VPX] = ps[r, i, VX]
            ps[r, i, VPY] = ps[r, i, VY]
            ps[r, i, OMP] = ps[r, i, OM]
            bin_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, 0, C_BAD)
        for r, i in ti.ndrange(R, n):
            list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin, 0, C_BAD)
        if ti.static(HALF):
            for r in range(R):   # serial in each replica: pairs add to higher slots' sums
                for i in range(n):
                    seed_sums(ps, wx, wall, r, i, 0.0)
                for i in range(n):
                    force, torque, upper, elastic, deepest = close_sums(ps, nb, nx_, ctl, ev, wall, r, i,
                                                                        box_length, 0.0, n)
                    store_forces(ps, r, i, force, torque, upper, elastic, deepest)
        else:
            for r, i in ti.ndrange(R, n):
                force, torque, upper, elastic, deepest = disc_forces(ps, nb, nx_, wx, wall, ctl, ev, r, i,
                                                                     box_length, 0.0)
                store_forces(ps, r, i, force, torque, upper, elastic, deepest)
        for r in range(R):
            F, N, deep, _ = wall_sums(ps, n, r)
            wall[r, W_F] = F
            wall[r, W_N] = N
            wall[r, W_DEEP] = ti.max(wall[r, W_DEEP], deep)
            wall_accelerations(wall, r, F, N)
            # fresh lists; every cell buffer clear; the discs kernel's displacement slots empty
            clear_cells(cells, r, 0, cells.shape[1])
            ctl[r, C_REBUILD] = 0
            ctl[r, C_DIRTY] = 0
            ctl[r, C_DIRTY_ODD] = 0
            wall[r, W_D2] = 0.0
            wall[r, W_D2_ODD] = 0.0

    @ti.func
    def move_wall(wall: ti.template(), r, h):
        """A: the upper wall's half-kick and drift (X, and H under a load), P += h v."""
        if ti.static(DYNAMIC):
            half = wall[r, W_V] + 0.5 * h * wall[r, W_A]
            wall[r, W_X] += h * half
            wall[r, W_V] = half
            wall[r, W_VP] = half + 0.5 * h * wall[r, W_A]
        else:
            wall[r, W_V] = wall[r, P_V]
            wall[r, W_VP] = wall[r, P_V]
            wall[r, W_X] += h * wall[r, P_V]
        wall[r, W_P] += h * wall[r, P_V]
        if ti.static(LOAD):
            half = wall[r, W_HV] + 0.5 * h * wall[r, W_HA]
            wall[r, W_H] += h * half
            wall[r, W_HV] = half
            wall[r, W_HVP] = half + 0.5 * h * wall[r, W_HA]

    @ti.func
    def drift_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                   wall: ti.template(), ctl: ti.template(), r, i, h, box_length, cell_x, nx, cell_y, ny, rebuild,
                   cb, bad_slot):
        """A: half-kick and drift of disc i; binning if a rebuild is due."""
        # read the row first, then write it (fewer reloads of the array's address arithmetic)
        x = vec2(ps[r, i, PX], ps[r, i, PY])
        v = vec2(ps[r, i, VX], ps[r, i, VY])
        a = vec2(ps[r, i, AX], ps[r, i, AY])
        half = v + 0.5 * h * a
        x += h * half
        predicted = half + 0.5 * h * a
        ps[r, i, PX] = x.x
        ps[r, i, PY] = x.y
        ps[r, i, VX] = half.x
        ps[r, i, VY] = half.y
        ps[r, i, VPX] = predicted.x
        ps[r, i, VPY] = predicted.y
        if ti.static(ROT):
            half_spin = ps[r, i, OM] + 0.5 * h * ps[r, i, AL]
            ps[r, i, TH] += h * half_spin
            ps[r, i, OM] = half_spin
            ps[r, i, OMP] = half_spin + 0.5 * h * ps[r, i, AL]
        if rebuild:
            bin_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, cb, bad_slot)

    @ti.func
    def kick(ps: ti.template(), wall: ti.template(), ctl: ti.template(), r, i, h, overlap_limit, finite_bound,
             force, torque, upper, elastic, deepest, bad_slot):
        """F, given disc i's forces at the new position: second half-kick; guard flags; the
        displacement after the next drift, from the list's origin. Returns (deepest, its square)."""
        acc = vec2(force.x / ps[r, i, MASS], force.y / ps[r, i, MASS])
        v = vec2(ps[r, i, VX], ps[r, i, VY]) + 0.5 * h * acc
        x = vec2(ps[r, i, PX], ps[r, i, PY])
        base = vec2(ps[r, i, XB], ps[r, i, YB])
        spin = ps[r, i, OM]
        alpha = 0.0
        if ti.static(ROT):
            alpha = torque / ps[r, i, INER]
            spin += 0.5 * h * alpha
        bad = 0
        if not (ti.abs(x.x) <= finite_bound and ti.abs(x.y) <= finite_bound and ti.abs(v.x) <= finite_bound
                and ti.abs(v.y) <= finite_bound and ti.abs(spin) <= finite_bound):
            bad = STATUS_NONFINITE
        if bad == 0 and deepest > overlap_limit:
            bad = STATUS_OVERLAP
        if bad == 0 and (x.y < 0.0 or x.y > wall[r, W_H]):
            bad = STATUS_ESCAPED
        if bad != 0:
            ti.atomic_max(ctl[r, bad_slot], bad)
        moved = h * (v + 0.5 * h * acc) + x - base
        d2 = moved.norm_sqr()
        ps[r, i, AX] = acc.x
        ps[r, i, AY] = acc.y
        ps[r, i, AL] = alpha
        ps[r, i, VX] = v.x
        ps[r, i, VY] = v.y
        ps[r, i, OM] = spin
        ps[r, i, FWX] = upper.x
        ps[r, i, FWY] = upper.y
        ps[r, i, EL] = elastic
        ps[r, i, DEEP] = deepest
        ps[r, i, D2] = d2
        return deepest, d2

    @ti.func
    def close_step(cells: ti.template(), wall: ti.template(), ctl: ti.template(), r, h, half_skin2, F, N, deep, d2,
                   bad_slot, parity_next, discs: ti.template()):
        """G, given the step's wall sums: wall kick, integrals, guard; is a rebuild due at the next
        step? (Replicas: its cell buffer 0 is cleared now. Discs: the buffer of the next step's
        parity is marked to be cleared after it was used, by the list loop of the step after.)"""
        F_old = wall[r, W_F]
        N_old = wall[r, W_N]
        wall[r, W_DEEP] = ti.max(wall[r, W_DEEP], deep)
        wall[r, W_F] = F
        wall[r, W_N] = N
        wall_accelerations(wall, r, F, N)
        if ti.static(DYNAMIC):
            wall[r, W_V] += 0.5 * h * wall[r, W_A]
        if ti.static(LOAD):
            wall[r, W_HV] += 0.5 * h * wall[r, W_HA]
        if ctl[r, C_WINDOW] == 1:
            wall[r, W_IF] += 0.5 * h * (F_old + F)
            wall[r, W_IN] += 0.5 * h * (N_old + N)
            wall[r, W_FMAX] = ti.max(wall[r, W_FMAX], F)
            wall[r, W_FMIN] = ti.min(wall[r, W_FMIN], F)
        wall[r, W_TIME] += h
        ctl[r, C_REBUILD] = 0
        if ti.static(discs):
            ctl[r, C_DIRTY + parity_next] = 0
        if d2 > half_skin2:
            ctl[r, C_REBUILD] = 1
            ctl[r, C_REBUILDS] += 1
            if ti.static(discs):
                ctl[r, C_DIRTY + parity_next] = 1
            else:
                clear_cells(cells, r, 0, cells.shape[1] // 2)
        if ctl[r, bad_slot] != 0:
            ctl[r, C_STATUS] = ctl[r, bad_slot]
            wall[r, W_STOP] = wall[r, W_TIME]
            wall[r, W_STOPV] = wall[r, W_DEEP]

    @ti.func
    def finish_step(ps: ti.template(), cells: ti.template(), wall: ti.template(), ctl: ti.template(), r, n, h,
                    half_skin2, parity):
        """Discs in parallel: G of the step of this parity (by one task), from the per-disc wall
        forces and overlaps (serial sums) and the step's displacement slot."""
        F, N, deep, _ = wall_sums(ps, n, r)
        close_step(cells, wall, ctl, r, h, half_skin2, F, N, deep, wall[r, W_D2 + parity], C_BAD + parity,
                   1 - parity, True)

    @ti.func
    def drift_phase(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                    wall: ti.template(), ctl: ti.template(), r, i, n, p, close_previous, dt, box_length, cell_x, nx,
                    cell_y, ny, half_skin2):
        """Discs in parallel, first phase of a step of parity p (q = 1 - p the step before's) for
        disc i: disc 0 first closes the step before (G, if ``close_previous``), then moves the
        wall; the disc drifts and, when the largest displacement² of the step before (W_D2 + q:
        the atomic max of those above (skin/2)², the same at any thread count) exceeds (skin/2)²,
        goes into the cell buffer p. A disc that reads the replica's status while G writes it sees
        either "stopped" or the flags C_BAD + q that stop it, so every disc of a stopped replica
        stands still."""
        if ctl[r, C_STATUS] == STATUS_OK:
            q = 1 - p
            if close_previous and i == 0:
                finish_step(ps, cells, wall, ctl, r, n, dt, half_skin2, q)
            if ctl[r, C_BAD + q] == 0:
                if i == 0:
                    move_wall(wall, r, dt)
                drift_disc(ps, nb, nx_, cells, wall, ctl, r, i, dt, box_length, cell_x, nx, cell_y, ny,
                           wall[r, W_D2 + q] > half_skin2, p * nx * ny, C_BAD + p)

    @ti.func
    def force_phase(ps: ti.template(), nb: ti.template(), nx_: ti.template(), wx: ti.template(), cells: ti.template(),
                    wall: ti.template(), ctl: ti.template(), ev: ti.template(), r, i, n, p, dt, box_length, cell_x,
                    nx, cell_y, ny, skin, overlap_limit, finite_bound, half_skin2):
        """Discs in parallel by ``step`` (full lists), second phase of a step of parity p for disc i
        (every disc has drifted): disc 0 empties the slots of parity q for the step after; the disc builds its list
        (if due: L and F of a disc together, since a disc's list is read by itself only), its forces
        and kick, and empties its share of the cell buffer q if that was used (C_DIRTY + q)."""
        if ctl[r, C_STATUS] == STATUS_OK:
            q = 1 - p
            C = nx * ny
            if i == 0:
                ctl[r, C_BAD + q] = 0
                wall[r, W_D2 + q] = 0.0
            if ctl[r, C_REBUILD] == 1:
                list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin, p * C, C_BAD + p)
            force, torque, upper, elastic, deepest = disc_forces(ps, nb, nx_, wx, wall, ctl, ev, r, i, box_length, dt)
            kick_in_parallel(ps, cells, wall, ctl, r, i, n, p, C, dt, overlap_limit, finite_bound, half_skin2,
                             force, torque, upper, elastic, deepest)

    @ti.func
    def kick_in_parallel(ps: ti.template(), cells: ti.template(), wall: ti.template(), ctl: ti.template(), r, i, n,
                         p, C, dt, overlap_limit, finite_bound, half_skin2, force, torque, upper, elastic, deepest):
        """Discs in parallel, disc i in a step of parity p, given its forces: the kick; its
        displacement into the step's largest (an atomic max, only above (skin/2)²); its share of
        the cell buffer q = 1 - p emptied if that was used (C_DIRTY + q)."""
        q = 1 - p
        _, d2 = kick(ps, wall, ctl, r, i, dt, overlap_limit, finite_bound, force, torque, upper, elastic, deepest,
                     C_BAD + p)
        if d2 > half_skin2:   # rare: an atomic (a full fence) per disc and step costs at large N
            ti.atomic_max(wall[r, W_D2 + p], d2)
        if ctl[r, C_DIRTY + q] == 1:
            c = i
            while c < C:
                cells[r, q * C + c, 0] = 0
                c += n

    @ti.func
    def close_launch(ps: ti.template(), cells: ti.template(), wall: ti.template(), ctl: ti.template(), r, n, dt,
                     half_skin2, steps):
        """Discs in parallel, after the last of ``steps`` steps: G of that step; the parity the
        next launch starts with."""
        p = (ctl[r, C_PARITY] + steps - 1) % 2
        if ctl[r, C_STATUS] == STATUS_OK:
            finish_step(ps, cells, wall, ctl, r, n, dt, half_skin2, p)
        ctl[r, C_PARITY] = (p + 1) % 2

    @ti.kernel
    def step(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr, ev: Arr,
             box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float,
             dt: float, overlap_limit: float, finite_bound: float):
        """``steps_per_launch`` steps, discs in parallel, full lists, the threads meeting where
        Taichi's parallel loops end (CUDA's form): a loop per phase (drift_phase, force_phase),
        two per step, and one per launch (close_launch). The arithmetic is that of ``advance`` in
        the same order, and of ``march``."""
        ti.static_assert(not HALF, "discs in parallel need full lists")
        R = ps.shape[0]
        n = ps.shape[1]
        half_skin2 = 0.25 * skin * skin
        for k in ti.static(range(SPL)):
            for r, i in ti.ndrange(R, n):
                drift_phase(ps, nb, nx_, cells, wall, ctl, r, i, n, (ctl[r, C_PARITY] + k) % 2, k > 0, dt,
                            box_length, cell_x, nx, cell_y, ny, half_skin2)
            for r, i in ti.ndrange(R, n):
                force_phase(ps, nb, nx_, wx, cells, wall, ctl, ev, r, i, n, (ctl[r, C_PARITY] + k) % 2, dt,
                            box_length, cell_x, nx, cell_y, ny, skin, overlap_limit, finite_bound, half_skin2)
        for r in range(R):
            close_launch(ps, cells, wall, ctl, r, n, dt, half_skin2, SPL)

    @ti.func
    def exports(nb: ti.template(), r, i, hi):
        """March: does i's half list hold a disc of a later task's share (j >= hi; the list is sorted)?"""
        count = nb[0, r, i, COUNT]
        return count > 0 and nb[0, r, i, ti.max(count - 1, 0)] // 2 >= hi   # (Taichi's `and` reads both)

    @ti.func
    def imports(nb: ti.template(), r, j, lo):
        """March: does j's lower list hold a disc of an earlier task's share (k < lo; ascending)?"""
        return nb[0, r, j, LOW_COUNT] > 0 and nb[0, r, j, LOW] < lo

    @ti.func
    def file_share_disc(nb: ti.template(), ml: ti.template(), r, i, lo, hi, exporters, importers):
        """March: disc i of the segment [lo, hi) into its exporters and importers (ml, from row lo),
        given the counts so far; returns the new counts."""
        e = exporters
        m = importers
        if exports(nb, r, i, hi):
            ml[r, lo + e, ML_EXPORTERS] = i
            e += 1
        if imports(nb, r, i, lo):
            ml[r, lo + m, ML_IMPORTERS] = i
            m += 1
        return e, m

    @ti.func
    def export_pairs(ps: ti.template(), nb: ti.template(), nx_: ti.template(), ctl: ti.template(), wall: ti.template(),
                     pe: ti.template(), r, i, hi, box_length, h_xi, bad_slot):
        """March: the pairs (i, j) of i's half list whose j is another task's (j >= hi), evaluated as
        half_pairs evaluates them again in i's turn (the same inputs, nothing updated: the same
        bits) into pe[r, j, b] (b: i's place in j's lower list), for j's task to add to j's sums
        before the pairs of its own k < j (import_pairs)."""
        for a in range(nb[0, r, i, COUNT]):
            j = nb[0, r, i, a] // 2
            if j >= hi:
                hit, f, _, _, ft, overlap = pair_contact(ps, nb, nx_, wall, r, i, a, j, box_length, h_xi)
                lower = nb[0, r, j, LOW_COUNT]
                b = 0
                while b < lower and nb[0, r, j, LOW + b] != i:
                    b += 1
                if b == lower:   # not in j's lower list: it overflowed (j crowded)
                    ti.atomic_max(ctl[r, bad_slot], STATUS_CROWDED)
                else:
                    pe[r, j, b, PE_HIT] = 1.0 if hit else 0.0
                    pe[r, j, b, PE_X] = f.x
                    pe[r, j, b, PE_Y] = f.y
                    pe[r, j, b, PE_TORQUE] = reaction_torque(ps, r, j, overlap, ft)

    @ti.func
    def import_pairs(ps: ti.template(), nb: ti.template(), pe: ti.template(), r, j, lo):
        """March: the pairs (k < lo, j) that other tasks exported into pe added to j's sums, in k order
        (they come before every k of j's own task)."""
        for b in range(nb[0, r, j, LOW_COUNT]):
            if nb[0, r, j, LOW + b] >= lo:   # ascending: the rest are the task's own
                break
            if pe[r, j, b, PE_HIT] != 0.0:
                push_pair(ps, r, j, AX, vec2(pe[r, j, b, PE_X], pe[r, j, b, PE_Y]), pe[r, j, b, PE_TORQUE])

    @ti.func
    def share(w, R, n, tasks):
        """March: task w's share, the slots first..last-1 of the R n (replica, slot) pairs."""
        return w * (R * n) // tasks, (w + 1) * (R * n) // tasks

    @ti.func
    def finish_march_step(ml: ti.template(), mf: ti.template(), cells: ti.template(), wall: ti.template(),
                          ctl: ti.template(), r, n, R, tasks, h, half_skin2, parity):
        """March: G of the step of this parity (by the task of slot 0), as finish_step but from the
        segments' lists: F = Σ f_x, N = -Σ f_y over the upper-wall forces in slot order (segment after
        segment: the order of wall_sums, whose other terms are ±0, which leave F and N as they are:
        both start at +0 and, in round-to-nearest, never become -0), the deepest overlap the largest
        of the segments' (a maximum: any order)."""
        F = 0.0
        N = 0.0
        deep = 0.0
        for w in range(tasks):
            first, last = share(w, R, n, tasks)
            lo = ti.max(first - r * n, 0)
            if lo < ti.min(last - r * n, n):
                for c in range(ml[r, n + w, ML_UPPER]):
                    F += mf[r, lo + c, 0]
                    N -= mf[r, lo + c, 1]
                deep = ti.max(deep, mf[r, n + w, 0])
        close_step(cells, wall, ctl, r, h, half_skin2, F, N, deep, wall[r, W_D2 + parity], C_BAD + parity,
                   1 - parity, True)

    @ti.func
    def barrier(sync: ti.template(), tasks, met, w, phase: ti.template()):
        """Wait until every one of ``tasks`` tasks has reached its (met + 1)-th barrier of this
        launch (sync[0] counts arrivals; a task spins on it); returns met + 1. The turns of the
        spin loop are added to task w's count for the barrier after ``phase`` (SPIN_PHASES)."""
        ti.atomic_add(sync[0], 1)
        spins = 0
        while ti.atomic_add(sync[0], 0) < tasks * (met + 1):
            spins += 1
        sync[SYNC_SPINS + NSPIN * w + phase] += spins
        return met + 1

    @ti.kernel
    def march(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr, ev: Arr,
              box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float,
              dt: float, overlap_limit: float, finite_bound: float, n_steps: ti.i32, tasks: ti.i32, sync: Arr,
              pe: Arr, ml: Arr, mf: Arr):
        """``n_steps`` steps, discs in parallel on the CPU, half lists: one task per thread (``tasks``:
        no more than Taichi's pool has threads, since each task waits for all the others), each
        holding a contiguous share of the (replica, slot) pairs for the whole launch and running the
        time loop; the tasks meet at a spin barrier after each phase, not at the end of a Taichi
        loop (whose threads sleep and must be woken: tens of µs per loop on an idle machine). Each
        task keeps, per replica, the lists of its segment [lo, hi) in ml, mf (ML_EXPORTERS): its
        exporters and importers (made at the launch's start and with the lists: only these are
        swept in E and in S's imports) and the step's nonzero upper-wall forces and deepest overlap
        (G sums these, not every disc). A step of parity p:

            A  the task of slot 0: G of the step before (finish_march_step), the wall moves
               (sync[1] counts the walls moved; every task waits for all); every disc: drift
               (binning if due), its walls' forces start its sums (seed_sums), a nonzero
               upper-wall force filed in mf
            L  (only if some replica rebuilds) lists of the share: half and lower lists; the
               exporters and importers filed again
            E  export_pairs of the exporters: their pairs (i, j >= hi) into pe, for j's task
            S  the importers: their imported pairs (k < lo); then every disc in slot order: its own
               pairs (pushed to j < hi) and the kick: ``advance``'s order of every sum, so the bits
               are ``advance``'s and do not depend on ``tasks``.

        ``tasks`` must be the count ml and mf were made for (their rows n + w).
        """
        ti.static_assert(HALF and LOWER, "march needs half lists with lower lists")
        R = ps.shape[0]
        n = ps.shape[1]
        C = nx * ny
        half_skin2 = 0.25 * skin * skin
        sync[0] = 0
        sync[1] = 0
        ti.loop_config(block_dim=REPLICA_BLOCK)
        for it in range(tasks * REPLICA_BLOCK):
            if it % REPLICA_BLOCK == 0:
                w = it // REPLICA_BLOCK
                first, last = share(w, R, n, tasks)
                met = 0
                for c in ti.static(range(NSPIN)):   # this launch's spin counts of the task
                    sync[SYNC_SPINS + NSPIN * w + c] = 0
                for r in range(first // n, (last + n - 1) // n):   # the lists may have changed between launches
                    lo = ti.max(first - r * n, 0)
                    hi = ti.min(last - r * n, n)
                    exporters = 0
                    importers = 0
                    for i in range(lo, hi):
                        exporters, importers = file_share_disc(nb, ml, r, i, lo, hi, exporters, importers)
                    ml[r, n + w, ML_EXPORTERS] = exporters
                    ml[r, n + w, ML_IMPORTERS] = importers
                for k in range(n_steps):
                    for r in range(first // n, (last + n - 1) // n):
                        q = 1 - (ctl[r, C_PARITY] + k) % 2
                        if first <= r * n:   # slot 0's task: G of the step before, then the wall moves
                            if ctl[r, C_STATUS] == STATUS_OK:
                                if k > 0:
                                    finish_march_step(ml, mf, cells, wall, ctl, r, n, R, tasks, dt, half_skin2, q)
                                if ctl[r, C_BAD + q] == 0:
                                    move_wall(wall, r, dt)
                            ti.atomic_add(sync[1], 1)
                    spins = 0
                    while ti.atomic_add(sync[1], 0) < R * (k + 1):   # every wall has moved (and G is done)
                        spins += 1
                    sync[SYNC_SPINS + NSPIN * w] += spins
                    for r in range(first // n, (last + n - 1) // n):
                        p = (ctl[r, C_PARITY] + k) % 2
                        if ctl[r, C_STATUS] == STATUS_OK and ctl[r, C_BAD + 1 - p] == 0:
                            lo = ti.max(first - r * n, 0)
                            upper_count = 0
                            for i in range(lo, ti.min(last - r * n, n)):
                                drift_disc(ps, nb, nx_, cells, wall, ctl, r, i, dt, box_length, cell_x, nx, cell_y,
                                           ny, wall[r, W_D2 + 1 - p] > half_skin2, p * C, C_BAD + p)
                                upper = seed_sums(ps, wx, wall, r, i, dt)
                                if upper.x != 0.0 or upper.y != 0.0:
                                    mf[r, lo + upper_count, 0] = upper.x
                                    mf[r, lo + upper_count, 1] = upper.y
                                    upper_count += 1
                            ml[r, n + w, ML_UPPER] = upper_count
                    met = barrier(sync, tasks, met, w, 1)
                    rebuilding = 0
                    for r in range(R):
                        if ctl[r, C_STATUS] == STATUS_OK and ctl[r, C_REBUILD] == 1:
                            rebuilding = 1
                    if rebuilding == 1:
                        for r in range(first // n, (last + n - 1) // n):
                            p = (ctl[r, C_PARITY] + k) % 2
                            if ctl[r, C_STATUS] == STATUS_OK and ctl[r, C_REBUILD] == 1:
                                lo = ti.max(first - r * n, 0)
                                hi = ti.min(last - r * n, n)
                                exporters = 0
                                importers = 0
                                for i in range(lo, hi):
                                    list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny,
                                              skin, p * C, C_BAD + p)
                                    exporters, importers = file_share_disc(nb, ml, r, i, lo, hi, exporters,
                                                                           importers)
                                ml[r, n + w, ML_EXPORTERS] = exporters
                                ml[r, n + w, ML_IMPORTERS] = importers
                        met = barrier(sync, tasks, met, w, 2)
                    for r in range(first // n, (last + n - 1) // n):
                        p = (ctl[r, C_PARITY] + k) % 2
                        if ctl[r, C_STATUS] == STATUS_OK:
                            lo = ti.max(first - r * n, 0)
                            hi = ti.min(last - r * n, n)
                            for e in range(ml[r, n + w, ML_EXPORTERS]):
                                export_pairs(ps, nb, nx_, ctl, wall, pe, r, ml[r, lo + e, ML_EXPORTERS], hi,
                                             box_length, dt, C_BAD + p)
                    met = barrier(sync, tasks, met, w, 3)
                    for r in range(first // n, (last + n - 1) // n):
                        p = (ctl[r, C_PARITY] + k) % 2
                        q = 1 - p
                        if ctl[r, C_STATUS] == STATUS_OK:
                            lo = ti.max(first - r * n, 0)
                            hi = ti.min(last - r * n, n)
                            for m in range(ml[r, n + w, ML_IMPORTERS]):
                                import_pairs(ps, nb, pe, r, ml[r, lo + m, ML_IMPORTERS], lo)
                            deep = 0.0
                            for i in range(lo, hi):
                                force, torque, upper, elastic, deepest = close_sums(ps, nb, nx_, ctl, ev, wall, r, i,
                                                                                    box_length, dt, hi)
                                kick_in_parallel(ps, cells, wall, ctl, r, i, n, p, C, dt, overlap_limit, finite_bound,
                                                 half_skin2, force, torque, upper, elastic, deepest)
                                deep = ti.max(deep, deepest)
                            mf[r, n + w, 0] = deep
                            if lo == 0:
                                ctl[r, C_BAD + q] = 0
                                wall[r, W_D2 + q] = 0.0
                    met = barrier(sync, tasks, met, w, 4)
                for r in range(first // n, (last + n - 1) // n):
                    if first <= r * n:   # G of the launch's last step; the parity the next launch starts with
                        p = (ctl[r, C_PARITY] + n_steps - 1) % 2
                        if ctl[r, C_STATUS] == STATUS_OK:
                            finish_march_step(ml, mf, cells, wall, ctl, r, n, R, tasks, dt, half_skin2, p)
                        ctl[r, C_PARITY] = (p + 1) % 2

    @ti.kernel
    def advance(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr, ev: Arr,
                box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float,
                dt: float, overlap_limit: float, finite_bound: float, n_steps: ti.i32):
        """``n_steps`` steps, replicas in parallel (one task each, its discs in turn), half
        lists, cell buffer 0; no launch per step (small N, or many replicas). The wall sums F,
        N are taken in the drift loop and the maxima in the kick loop (the same order as
        ``wall_sums``)."""
        ti.static_assert(HALF, "replicas in parallel use half lists")
        R = ps.shape[0]
        n = ps.shape[1]
        half_skin2 = 0.25 * skin * skin
        ti.loop_config(block_dim=REPLICA_BLOCK)
        for it in range(R * REPLICA_BLOCK):
            if it % REPLICA_BLOCK == 0:
                r = it // REPLICA_BLOCK
                for _ in range(n_steps):
                    if ctl[r, C_STATUS] == STATUS_OK:
                        F = 0.0
                        N = 0.0
                        rebuild = ctl[r, C_REBUILD] == 1
                        move_wall(wall, r, dt)
                        for i in range(n):
                            drift_disc(ps, nb, nx_, cells, wall, ctl, r, i, dt, box_length, cell_x, nx, cell_y, ny,
                                       rebuild, 0, C_BAD)
                            upper = seed_sums(ps, wx, wall, r, i, dt)
                            F += upper.x
                            N -= upper.y
                        if rebuild:
                            for i in range(n):
                                list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin, 0,
                                          C_BAD)
                        deep = 0.0
                        d2 = 0.0
                        for i in range(n):
                            force, torque, upper, elastic, deepest = close_sums(ps, nb, nx_, ctl, ev, wall, r, i,
                                                                                box_length, dt, n)
                            dp, dd = kick(ps, wall, ctl, r, i, dt, overlap_limit, finite_bound, force, torque, upper,
                                          elastic, deepest, C_BAD)
                            deep = ti.max(deep, dp)
                            d2 = ti.max(d2, dd)
                        close_step(cells, wall, ctl, r, dt, half_skin2, F, N, deep, d2, C_BAD, 0, False)

    @ti.kernel
    def pair_forces(ps: Arr, nb: Arr, nx_: Arr, wall: Arr, ctl: Arr, ev: Arr, out: Arr, box_length: float):
        """out[r, i, 0:2] = pair forces on disc i from the neighbour lists (no walls, ξ as
        stored); nothing else is written. Half lists: out[r, i, 2:4] are scratch (contacts, torque)."""
        if ti.static(HALF):
            for r in range(ps.shape[0]):
                for i in range(ps.shape[1]):
                    for c in ti.static(range(4)):
                        out[r, i, c] = 0.0
                for i in range(ps.shape[1]):
                    force, _, _, _, _ = half_pairs(ps, nb, nx_, ctl, ev, wall, out, r, i, box_length, 0.0, 0, False,
                                                   ps.shape[1])
                    out[r, i, 0] = force.x
                    out[r, i, 1] = force.y
        else:
            for r, i in ti.ndrange(ps.shape[0], ps.shape[1]):
                force, _, _, _, _ = full_pairs(ps, nb, nx_, ctl, ev, wall, r, i, box_length, 0.0, False,
                                               vec2(0.0, 0.0), 0.0, 0.0)
                out[r, i, 0] = force.x
                out[r, i, 1] = force.y

    # with Taichi's IR passes even under TAIFRIC_LIGHT_COMPILE=1: without them Taichi 1.7 aborts
    # in LLVM's StoreInst assertion compiling pair_forces (measured; ARCHITECTURE "Light compile")
    return {name: with_ir_passes(k) for name, k in
            dict(prime=prime, step=step, march=march, advance=advance, pair_forces=pair_forces).items()}


@functools.lru_cache(maxsize=None)
def all_pairs(clamp: bool = False):
    """The O(N²) reference: normal pair forces on every disc from every other (minimum image)."""
    @ti.kernel
    def kernel(pos: ti.types.ndarray(), vel: ti.types.ndarray(), radii: ti.types.ndarray(),
               out: ti.types.ndarray(), box_length: float, stiffness: float, damping: float):
        for i in range(pos.shape[0]):
            force = vec2(0.0, 0.0)
            for j in range(pos.shape[0]):
                if j != i:
                    sep = vec2(minimum_image(pos[i, 0] - pos[j, 0], box_length), pos[i, 1] - pos[j, 1])
                    touch = radii[i] + radii[j]
                    if sep.norm_sqr() < touch * touch:
                        dist = sep.norm()
                        overlap = touch - dist
                        f, _, _ = contact_force(sep / dist, overlap, vec2(vel[j, 0] - vel[i, 0], vel[j, 1] - vel[i, 1]),
                                                radii[i], 0.0, radii[j], 0.0, 0.0, stiffness, damping, 0.0, 0.0,
                                                clamp, False)
                        force += f
            out[i, 0] = force.x
            out[i, 1] = force.y
    return with_ir_passes(kernel)
