"""Kernels of the many-disc engine: discs in parallel inside a replica, velocity Verlet.

``build(LayerFeatures)`` returns compiled kernels (cached per features):

- ``step``: ``steps_per_launch`` time steps of every running replica (one launch);
- ``prime``: builds the neighbour lists and the forces of the start state (before step 0
  and after every change of stage);
- ``pair_forces``: the pair forces alone from the neighbour list (tests compare them with
  the O(N²) loop of :func:`all_pairs`).

One step (for each replica r; each block is one parallel loop over discs or replicas, in
this order, so that no disc reads in a loop what another writes in it):

    A  (discs)    v½ = v + ½h a;  x += h v½;  v_pred = v½ + ½h a;  θ, ω the same; disc 0 moves
                  the upper wall the same way (X, and H under a load) and P += h v;
                  if a rebuild is due: the disc goes into its cell (atomic slot)
    L  (discs, only if a rebuild is due)  neighbour list of each disc: every j within
                  r_i + r_j + skin in the 3 × 3 cells (periodic in x), sorted by j; ξ, u_t
                  and contact flags carried over from the previous list
    F  (discs)    forces at the new positions with v_pred (contact.contact_force; walls by
                  the floor() rule of the small-N engine, pairs from the list); a = F/m;
                  v = v½ + ½h a; ξ ← ξ + h u_t while touching, ξ = 0 once a contact ends;
                  guard flags; the displacement after the next drift (stored per disc)
    G  (replicas) F = Σ upper-wall f_x, N = -Σ f_y, the deepest overlap and the largest
                  displacement (serial: the same at any thread count); wall acceleration (drives.wall_acceleration, and (N - P)/M in y
                  under a load); ∫F dt, ∫N dt by the trapezoid rule; guard status; a
                  rebuild is due when some disc will have moved more than skin/2

``step`` runs these as parallel loops over discs (``steps_per_launch`` steps per launch: large N);
``advance`` runs the same functions with one task per replica and the time loop inside (small N,
or many replicas: no launch per step). Both give the same numbers bit for bit.

Forces on i are summed over its own contacts (a full neighbour list: each pair is
evaluated twice, once from each side, with negated inputs, so f_ji = -f_ij bit for bit and
no atomics are needed). Every sum is in a fixed order (list sorted by j, serial wall sums),
so a run is bitwise the same on any number of threads.
"""

import dataclasses
import functools

import taichi as ti

from ..contact import contact_force, lever_arm, spring_energy
from ..drives import wall_acceleration
from ..geometry import BOX_ORIGIN, minimum_image, wrap
from ..runtime import with_ir_passes

vec2 = ti.math.vec2

# per-disc floats ps[r, i, :]: state, predicted velocities, accelerations, list origin,
# upper-wall force, elastic energy, and the body (radius, mass, moment of inertia)
# (what a neighbour reads comes first: one cache line)
(PX, PY, VPX, VPY, RAD, OMP, VX, VY, AX, AY, TH, OM, AL, XB, YB, FWX, FWY, EL,
 MASS, INER, D2, DEEP) = range(22)
NPS = 22
# per-replica floats wall[r, :]: the upper wall and bookkeeping, then the parameters
(W_X, W_V, W_VP, W_A, W_P, W_H, W_HV, W_HVP, W_HA, W_F, W_N, W_IF, W_IN, W_FMAX, W_FMIN,
 W_MAXD2, W_DEEP, W_STOP, W_STOPV, W_TIME) = range(20)
NW = 20
(P_K, P_ETA, P_KT, P_OFFSET, P_FORCE, P_MASS, P_SPRING, P_LOAD, P_V, P_ETAT,
 P_PERIOD0, P_RADIUS0, P_REACH0, P_PERIOD1, P_RADIUS1, P_REACH1) = range(NW, NW + 16)
NWALL = NW + 16
# per-replica integers ctl[r, :]
C_STATUS, C_BAD, C_REBUILD, C_REBUILDS, C_BEGINS, C_WINDOW = range(6)
NC = 6
# neighbour lists nb[b, r, i, :] (b = 0 the list, b = 1 the previous one while rebuilding):
# K entries 2 j + flag (flag: touching, with ``track``), then the count, then pair contacts now
# statuses (0..3 as in taifric.layout)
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
    TRACK = features.track
    SPL = features.steps_per_launch
    K = features.max_neighbours
    CAP = features.cell_capacity
    MW = WALL_SLOTS
    COUNT = K          # nb[b, r, i, COUNT]: entries in the list
    CONTACTS = K + 1   # nb[0, r, i, CONTACTS]: pair contacts touching now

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
                 ctl: ti.template(), r, i, box_length, cell_x, nx, cell_y, ny):
        """Put disc i in its cell (slot by atomic count) and keep its list as the previous one."""
        cx, cy = cell_of(ps, r, i, box_length, cell_x, nx, cell_y, ny)
        c = cy * nx + cx
        slot = ti.atomic_add(cells[r, c, 0], 1)
        if slot < CAP:
            cells[r, c, 1 + slot] = i
        else:
            ti.atomic_max(ctl[r, C_BAD], STATUS_CROWDED)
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
    def list_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                  ctl: ti.template(), r, i, box_length, cell_x, nx, cell_y, ny, skin):
        """Neighbour list of disc i: every j within r_i + r_j + skin in the 3 x 3 cells around it
        (periodic in x; fewer columns when the box has fewer than 3), sorted by j; ξ, u_t and
        contact flags carried over from the previous list."""
        cx, cy = cell_of(ps, r, i, box_length, cell_x, nx, cell_y, ny)
        span = ti.min(nx, 3)
        start = -1 if nx >= 3 else 0
        count = 0
        for oy in range(-1, 2):
            yy = cy + oy
            if 0 <= yy < ny:
                for ox in range(span):
                    c = yy * nx + (cx + start + ox + nx) % nx
                    for m in range(ti.min(cells[r, c, 0], CAP)):
                        j = cells[r, c, 1 + m]
                        if j != i:
                            reach = ps[r, i, RAD] + ps[r, j, RAD] + skin
                            if separation(ps, r, i, j, box_length).norm_sqr() < reach * reach:
                                if count < K:
                                    nb[0, r, i, count] = 2 * j
                                else:
                                    ti.atomic_max(ctl[r, C_BAD], STATUS_CROWDED)
                                count += 1
        count = ti.min(count, K)
        for a in range(1, count):  # insertion sort: the order of every force sum is fixed
            v = nb[0, r, i, a]
            b = a - 1
            while b >= 0 and nb[0, r, i, b] > v:
                nb[0, r, i, b + 1] = nb[0, r, i, b]
                b -= 1
            nb[0, r, i, b + 1] = v
        nb[0, r, i, COUNT] = count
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

    # ------------------------------------------------------------------ forces on one disc
    @ti.func
    def disc_forces(ps: ti.template(), nb: ti.template(), nx_: ti.template(), wx: ti.template(),
                    wall: ti.template(), ctl: ti.template(), r, i, box_length, h_xi, walls: ti.template()):
        """Force and torque on disc i at its position and predicted velocity (contact.contact_force).

        ξ of a touching contact advances by h_xi u_t (u_t of the previous evaluation) and is
        stored with the new u_t; a contact that does not touch gets ξ = u_t = 0 (the contact
        ends, as in the small-N engine). Returns (force, torque, upper-wall force on i,
        elastic energy, deepest overlap).
        """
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
        if ti.static(walls):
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
                    if ti.static(TANG):
                        wx[r, i, w, q, 0] = key
                        wx[r, i, w, q, 1] = xi_new
                        wx[r, i, w, q, 2] = slip_new
        contacts = 0
        for a in range(nb[0, r, i, COUNT]):
            j = nb[0, r, i, a] // 2
            radius_j = ps[r, j, RAD]
            sep = separation(ps, r, i, j, box_length)
            touch = radius_i + radius_j
            dist2 = sep.norm_sqr()
            if dist2 < touch * touch:
                dist = ti.sqrt(dist2)
                overlap = touch - dist
                xi_used = 0.0
                if ti.static(TANG):
                    xi_used = nx_[0, r, i, a, 0] + h_xi * nx_[0, r, i, a, 1]
                spin_j = 0.0
                if ti.static(ROT):
                    spin_j = ps[r, j, OMP]
                f, slip, ft = contact_force(sep / dist, overlap, vec2(ps[r, j, VPX], ps[r, j, VPY]) - vel_i,
                                            radius_i, spin_i, radius_j, spin_j, xi_used, stiffness, damping,
                                            stiffness_t, damping_t, CLAMP, TANG)
                force += f
                elastic += 0.5 * spring_energy(overlap, stiffness)  # each pair is seen from both sides
                deepest = ti.max(deepest, overlap)
                contacts += 1
                if ti.static(TANG):
                    nx_[0, r, i, a, 0] = xi_used
                    nx_[0, r, i, a, 1] = slip
                    elastic += 0.5 * spring_energy(xi_used, stiffness_t)
                    if ti.static(ROT):
                        torque += lever_arm(radius_i, overlap, CPOINT) * ft
                if ti.static(TRACK):
                    if nb[0, r, i, a] % 2 == 0 and j > i:
                        ti.atomic_add(ctl[r, C_BEGINS], 1)
                    nb[0, r, i, a] = 2 * j + 1
            else:
                if ti.static(TANG):
                    nx_[0, r, i, a, 0] = 0.0
                    nx_[0, r, i, a, 1] = 0.0
                if ti.static(TRACK):
                    nb[0, r, i, a] = 2 * j
        nb[0, r, i, CONTACTS] = contacts
        return force, torque, upper, elastic, deepest

    @ti.func
    def store_forces(ps: ti.template(), wall: ti.template(), r, i, force, torque, upper, elastic, deepest):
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
    def wall_forces(ps: ti.template(), wall: ti.template(), n, r):
        """F = Σ f_x and N = -Σ f_y of the upper wall's contacts (serial: a fixed order); also
        the deepest overlap and the largest displacement since the list build (no atomics)."""
        F = 0.0
        N = 0.0
        deep = wall[r, W_DEEP]
        d2 = 0.0
        for i in range(n):
            F += ps[r, i, FWX]
            N -= ps[r, i, FWY]
            deep = ti.max(deep, ps[r, i, DEEP])
            d2 = ti.max(d2, ps[r, i, D2])
        wall[r, W_DEEP] = deep
        wall[r, W_MAXD2] = d2
        return F, N

    @ti.func
    def wall_accelerations(wall: ti.template(), r, F, N):
        wall[r, W_A] = wall_acceleration(DRIVE, F, wall[r, P_FORCE], wall[r, P_MASS],
                                         wall[r, P_SPRING], wall[r, W_P], wall[r, W_X])
        if ti.static(LOAD):
            wall[r, W_HA] = (N - wall[r, P_LOAD]) / wall[r, P_MASS]

    @ti.func
    def clear_cells(cells: ti.template(), r):
        for c in range(cells.shape[1]):
            cells[r, c, 0] = 0

    # ------------------------------------------------------------------ kernels
    Arr = ti.types.ndarray()

    @ti.kernel
    def prime(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr,
              box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float):
        """Neighbour lists and forces (accelerations, F, N) of the current state (Verlet's refresh)."""
        R = ps.shape[0]
        n = ps.shape[1]
        for r in range(R):
            clear_cells(cells, r)
            wall[r, W_VP] = wall[r, W_V]
            wall[r, W_HVP] = wall[r, W_HV]
        for r, i in ti.ndrange(R, n):
            ps[r, i, VPX] = ps[r, i, VX]
            ps[r, i, VPY] = ps[r, i, VY]
            ps[r, i, OMP] = ps[r, i, OM]
            bin_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny)
        for r, i in ti.ndrange(R, n):
            list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin)
        for r, i in ti.ndrange(R, n):
            force, torque, upper, elastic, deepest = disc_forces(ps, nb, nx_, wx, wall, ctl, r, i, box_length,
                                                                 0.0, True)
            store_forces(ps, wall, r, i, force, torque, upper, elastic, deepest)
        for r in range(R):
            F, N = wall_forces(ps, wall, n, r)
            wall[r, W_F] = F
            wall[r, W_N] = N
            wall_accelerations(wall, r, F, N)
            ctl[r, C_REBUILD] = 0
            wall[r, W_MAXD2] = 0.0

    @ti.func
    def drift_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), cells: ti.template(),
                   wall: ti.template(), ctl: ti.template(), r, i, h, box_length, cell_x, nx, cell_y, ny):
        """A: half-kick and drift of disc i (disc 0 also moves the wall); binning if a rebuild is due."""
        if i == 0:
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
        if ctl[r, C_REBUILD] == 1:
            bin_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny)

    @ti.func
    def kick_disc(ps: ti.template(), nb: ti.template(), nx_: ti.template(), wx: ti.template(),
                  wall: ti.template(), ctl: ti.template(), r, i, h, box_length, overlap_limit, finite_bound):
        """F: forces at the new position with the predicted velocities; second half-kick; guard
        flags; the displacement after the next drift, from the list's origin."""
        force, torque, upper, elastic, deepest = disc_forces(ps, nb, nx_, wx, wall, ctl, r, i, box_length, h, True)
        # the same arithmetic as store_forces + v += h/2 a, from locals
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
            ti.atomic_max(ctl[r, C_BAD], bad)
        moved = h * (v + 0.5 * h * acc) + x - base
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
        ps[r, i, D2] = moved.norm_sqr()

    @ti.func
    def close_step(ps: ti.template(), cells: ti.template(), wall: ti.template(), ctl: ti.template(), r, n, h,
                   half_skin2):
        """G: wall forces and kick, integrals, guard; is a rebuild due at the next step?"""
        F_old = wall[r, W_F]
        N_old = wall[r, W_N]
        F, N = wall_forces(ps, wall, n, r)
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
        if wall[r, W_MAXD2] > half_skin2:
            ctl[r, C_REBUILD] = 1
            ctl[r, C_REBUILDS] += 1
            clear_cells(cells, r)
        wall[r, W_MAXD2] = 0.0
        if ctl[r, C_BAD] != 0:
            ctl[r, C_STATUS] = ctl[r, C_BAD]
            wall[r, W_STOP] = wall[r, W_TIME]
            wall[r, W_STOPV] = wall[r, W_DEEP]

    @ti.kernel
    def step(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr,
             box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float,
             dt: float, overlap_limit: float, finite_bound: float):
        """``steps_per_launch`` steps, discs in parallel: four parallel loops per step (module docstring)."""
        R = ps.shape[0]
        n = ps.shape[1]
        for _ in ti.static(range(SPL)):
            for r, i in ti.ndrange(R, n):
                if ctl[r, C_STATUS] == STATUS_OK:
                    drift_disc(ps, nb, nx_, cells, wall, ctl, r, i, dt, box_length, cell_x, nx, cell_y, ny)
            for r, i in ti.ndrange(R, n):
                if ctl[r, C_REBUILD] == 1 and ctl[r, C_STATUS] == STATUS_OK:
                    list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin)
            for r, i in ti.ndrange(R, n):
                if ctl[r, C_STATUS] == STATUS_OK:
                    kick_disc(ps, nb, nx_, wx, wall, ctl, r, i, dt, box_length, overlap_limit, finite_bound)
            for r in range(R):
                if ctl[r, C_STATUS] == STATUS_OK:
                    close_step(ps, cells, wall, ctl, r, n, dt, 0.25 * skin * skin)

    @ti.kernel
    def advance(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, cells: Arr, wall: Arr, ctl: Arr,
                box_length: float, cell_x: float, nx: ti.i32, cell_y: float, ny: ti.i32, skin: float,
                dt: float, overlap_limit: float, finite_bound: float, n_steps: ti.i32):
        """``n_steps`` steps, replicas in parallel (one task each, its discs in turn): the same
        per-disc functions in the same order as ``step``, so the same numbers bit for bit; no
        launch per step (small N, or many replicas)."""
        R = ps.shape[0]
        n = ps.shape[1]
        ti.loop_config(block_dim=REPLICA_BLOCK)
        for it in range(R * REPLICA_BLOCK):
            if it % REPLICA_BLOCK == 0:
                r = it // REPLICA_BLOCK
                for _ in range(n_steps):
                    if ctl[r, C_STATUS] == STATUS_OK:
                        for i in range(n):
                            drift_disc(ps, nb, nx_, cells, wall, ctl, r, i, dt, box_length, cell_x, nx, cell_y, ny)
                        if ctl[r, C_REBUILD] == 1:
                            for i in range(n):
                                list_disc(ps, nb, nx_, cells, ctl, r, i, box_length, cell_x, nx, cell_y, ny, skin)
                        for i in range(n):
                            kick_disc(ps, nb, nx_, wx, wall, ctl, r, i, dt, box_length, overlap_limit, finite_bound)
                        close_step(ps, cells, wall, ctl, r, n, dt, 0.25 * skin * skin)

    @ti.kernel
    def pair_forces(ps: Arr, nb: Arr, nx_: Arr, wx: Arr, wall: Arr, ctl: Arr, out: Arr, box_length: float):
        """out[r, i] = pair forces on disc i from its neighbour list (no walls, ξ as stored)."""
        for r, i in ti.ndrange(ps.shape[0], ps.shape[1]):
            force, _, _, _, _ = disc_forces(ps, nb, nx_, wx, wall, ctl, r, i, box_length, 0.0, False)
            out[r, i, 0] = force.x
            out[r, i, 1] = force.y

    # with Taichi's IR passes even under TAIFRIC_LIGHT_COMPILE=1: without them Taichi 1.7 aborts
    # in LLVM's StoreInst assertion compiling pair_forces (measured; ARCHITECTURE "Light compile")
    return {name: with_ir_passes(k) for name, k in
            dict(prime=prime, step=step, advance=advance, pair_forces=pair_forces).items()}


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
