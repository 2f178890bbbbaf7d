"""The general engine (the former engine): state in ndarray slots, N a runtime number.

It serves N above ``kernels.MAX_COMPILED_PARTICLES`` and Taichi set up without matrix
scalarization; the register engine (``taifric.kernels``) gives its bits, which
tests/test_engine.py checks. Callers go through ``kernels.build``, which hides the
positional arguments below behind an ``EngineState``.

The Taichi kernels: one ``advance`` kernel per set of compile-time features.

``build(features)`` returns a compiled kernel set for the model choices in
``features`` (integrator, drive, pairs, tangential forces, rotation, clamp, lever arm);
every number is a runtime argument, every array a ``ti.types.ndarray`` (compiled once
per dtype, reused for any shape). Kernel sets are cached per features tuple.

One call of ``advance`` moves every replica from step ``step_begin`` to ``step_end``.
The outermost loop runs over replicas (one replica per task: see ``REPLICA_BLOCK``),
the time loop is inside it, and the particles and wall semicircles are small inner
loops. The order of one step is in ARCHITECTURE.md ("One time step"). White noise
(Features.noise) enters at one point, after the integrator's step: taifric.noise.
"""

import functools

import taichi as ti

from . import layout as Lo
from .contact import (lever_arm, normal_force, slip_velocity, spring_energy,
                      tangential_force)
from .drives import wall_acceleration
from .geometry import BOX_ORIGIN, minimum_image, parity, wrap
from .integrators import MAX_SUBSTEPS
from .noise import accumulate_kinetic, apply_velocity_kick

# the compile-time choices are kernels.Features (the same key for both engines); this
# engine ignores ``particles`` (N is a runtime number here): kernels._general passes 0
from .kernels import REPLICA_BLOCK, Features  # noqa: E402

vec2 = ti.math.vec2


@functools.lru_cache(maxsize=None)
def build(features: Features):
    """Compile-time specialised kernels for ``features`` (cached)."""
    PAIRS = features.pairs
    TANG = features.tangential
    TSPRING = features.tangential_spring
    ROT = features.rotation
    CLAMP = features.clamp
    CPOINT = features.contact_lever
    DRIVE = features.drive
    DYNAMIC_WALL = DRIVE != "velocity"
    VERLET = features.integrator == "verlet"
    EVENT = features.integrator == "rk4-event"
    BLOCK = features.replica_block
    REGULAR = features.regular_walls
    NOISE = features.noise
    # contact flags are needed for rk4-event, tangential history resets and the collision log
    TRACK = EVENT or TANG or features.collisions
    THREAD_BLOCK = BLOCK if BLOCK > 1 else 128  # CUDA: 128 threads (replicas) per block

    # ------------------------------------------------------------------ geometry
    @ti.func
    def wall_frame(y: ti.template(), params: ti.template(), r, s, i, w, n):
        """x of particle i in the frame of wall w (unwrapped), and its y."""
        wb = Lo.PARTICLE_STRIDE * n
        shift = 0.0
        if w == 1:
            shift = params[r, Lo.P_OFFSET] + y[r, s, wb + Lo.WX]
        return y[r, s, Lo.PARTICLE_STRIDE * i + Lo.PX] - BOX_ORIGIN - shift, \
            y[r, s, Lo.PARTICLE_STRIDE * i + Lo.PY]

    @ti.func
    def candidate_range(tab_count: ti.template(), tab_geom: ti.template(), w, u, box_length,
                        cell_width, n_cells):
        """The semicircles of wall w that a particle at wall-frame x = u can touch: (first, count).

        Regular walls (compiled in): semicircles j with |u - j p| <= reach, from floor()
        arithmetic; otherwise the cell table's list for the particle's cell (first = cell).
        """
        first = 0
        count = 0
        if ti.static(REGULAR):
            period = tab_geom[w, Lo.G_PERIOD]
            reach = tab_geom[w, Lo.G_REACH]
            first = ti.cast(ti.ceil((u - reach) / period), ti.i32)
            count = ti.cast(ti.floor((u + reach) / period), ti.i32) - first + 1
        else:
            c = ti.cast(ti.floor(wrap(u, box_length) / cell_width), ti.i32)
            first = ti.min(ti.max(c, 0), n_cells - 1)
            count = tab_count[w, first]
        return first, count

    @ti.func
    def wall_candidate(tab_wall: ti.template(), tab_cells: ti.template(), tab_geom: ti.template(),
                       params: ti.template(), r, i, w, u, yy, first, q, box_length, n_semi):
        """Candidate q of the range from ``candidate_range`` for a particle at (u, yy).

        Returns the contact key, the vector from the semicircle centre to the particle,
        and the semicircle radius. The key (particle, wall, semicircle, image parity) is
        the same whichever lookup found the semicircle.
        """
        k = 0
        image = 0
        cx = 0.0
        cy = 0.0
        radius = 0.0
        if ti.static(REGULAR):
            j = first + q
            n_wall = ti.cast(tab_geom[w, Lo.G_COUNT], ti.i32)
            image = j // n_wall
            k = j - image * n_wall
            cx = j * tab_geom[w, Lo.G_PERIOD]
            radius = tab_geom[w, Lo.G_RADIUS]
        else:
            k = tab_cells[w, first, q, 0]
            image = ti.cast(ti.floor(u / box_length), ti.i32) + tab_cells[w, first, q, 1]
            cx = tab_wall[w, k, 0] + image * box_length
            cy = tab_wall[w, k, 1]
            radius = tab_wall[w, k, 2]
        if w == 1:
            cy += params[r, Lo.P_HEIGHT]
        key = ((i * 2 + w) * n_semi + k) * 2 + parity(image)
        return key, vec2(u - cx, yy - cy), radius

    @ti.func
    def pair_key(i, j, n, wall_keys):
        return wall_keys + i * n - i * (i + 1) // 2 + (j - i - 1)

    @ti.func
    def pair_separation(y: ti.template(), r, s, i, j, box_length):
        """x_i - x_j (minimum image in x)."""
        bi = Lo.PARTICLE_STRIDE * i
        bj = Lo.PARTICLE_STRIDE * j
        dx = minimum_image(y[r, s, bi + Lo.PX] - y[r, s, bj + Lo.PX], box_length)
        return vec2(dx, y[r, s, bi + Lo.PY] - y[r, s, bj + Lo.PY])

    # ------------------------------------------------------------------ forces
    @ti.func
    def contact_force(normal, overlap, relative_velocity, radius_i, spin_i, radius_j, spin_j,
                      displacement, stiffness, damping, stiffness_t, damping_t):
        """Force on i from a contact with j (paper eqs. 1 and 3, docs/MODEL.md signs).

        normal: unit vector from j to i; relative_velocity: v_j - v_i; displacement: ξ.
        Returns (force on i, slip rate u_t = dξ/dt, f_t, elastic energy of the contact).
        """
        f = normal_force(overlap, relative_velocity.dot(normal), stiffness, damping, CLAMP) * normal
        energy = spring_energy(overlap, stiffness)
        slip = 0.0
        ft = 0.0
        if ti.static(TANG):
            tangent = vec2(normal.y, -normal.x)
            slip = slip_velocity(relative_velocity, tangent, radius_i, spin_i, radius_j, spin_j)
            ft = tangential_force(displacement, slip, stiffness_t, damping_t)
            f += ft * tangent
            if ti.static(TSPRING):
                energy += spring_energy(displacement, stiffness_t)
        return f, slip, ft, energy

    @ti.func
    def evaluate(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
                 body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
                 tab_count: ti.template(), tab_geom: ti.template(), r, src, dst, n, box_length, cell_width,
                 velocity_now, eta_t_now):
        """Right-hand side: y[dst] = dy/dt at y[src]; xi[dst] = dξ/dt.

        Returns (F, N, deepest overlap, elastic energy). F, N: resistance and normal
        force on the upper wall (docs/MODEL.md, Observables).
        """
        n_semi = tab_wall.shape[1]
        n_cells = tab_count.shape[1]
        wall_keys = n * 2 * n_semi * 2
        wb = Lo.PARTICLE_STRIDE * n
        stiffness = params[r, Lo.P_K]
        damping = params[r, Lo.P_ETA]
        stiffness_t = params[r, Lo.P_KT]
        wall_velocity = y[r, src, wb + Lo.WV]
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            y[r, dst, b + Lo.PX] = y[r, src, b + Lo.PVX]
            y[r, dst, b + Lo.PY] = y[r, src, b + Lo.PVY]
            y[r, dst, b + Lo.PVX] = 0.0
            y[r, dst, b + Lo.PVY] = 0.0
            y[r, dst, b + Lo.PTH] = 0.0
            y[r, dst, b + Lo.POM] = 0.0
            if ti.static(ROT):
                y[r, dst, b + Lo.PTH] = y[r, src, b + Lo.POM]
        if ti.static(TANG):
            for c in range(xi.shape[2]):
                xi[r, dst, c] = 0.0
        resistance = 0.0
        normal_on_wall = 0.0
        deepest = 0.0
        elastic = 0.0
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            radius_i = body[i, 0]
            vel_i = vec2(y[r, src, b + Lo.PVX], y[r, src, b + Lo.PVY])
            spin_i = 0.0
            if ti.static(ROT):
                spin_i = y[r, src, b + Lo.POM]
            force_i = vec2(0.0, 0.0)
            torque_i = 0.0
            for w in range(2):
                u, yy = wall_frame(y, params, r, src, i, w, n)
                first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
                for q in range(count):
                    key, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                        first, q, box_length, n_semi)
                    dist = sep.norm()
                    overlap = radius_i + radius_j - dist
                    touching = overlap > 0.0
                    if ti.static(EVENT):
                        touching = active[r, key] != 0
                    if touching:
                        f, slip, ft, energy = contact_force(
                            sep / dist, overlap, vec2(wall_velocity * w, 0.0) - vel_i, radius_i, spin_i,
                            radius_j, 0.0, xi[r, src, key] if ti.static(TANG) else 0.0,
                            stiffness, damping, stiffness_t, eta_t_now)
                        elastic += energy
                        deepest = ti.max(deepest, overlap)
                        if ti.static(TANG):
                            xi[r, dst, key] = slip
                            if ti.static(ROT):
                                torque_i += lever_arm(radius_i, overlap, CPOINT) * ft
                        force_i += f
                        if w == 1:
                            resistance += f.x
                            normal_on_wall -= f.y
            y[r, dst, b + Lo.PVX] += force_i.x
            y[r, dst, b + Lo.PVY] += force_i.y
            y[r, dst, b + Lo.POM] += torque_i
            if ti.static(PAIRS):
                for j in range(i + 1, n):
                    bj = Lo.PARTICLE_STRIDE * j
                    key = pair_key(i, j, n, wall_keys)
                    radius_j = body[j, 0]
                    sep = pair_separation(y, r, src, i, j, box_length)
                    dist = sep.norm()
                    overlap = radius_i + radius_j - dist
                    touching = overlap > 0.0
                    if ti.static(EVENT):
                        touching = active[r, key] != 0
                    if touching:
                        spin_j = 0.0
                        if ti.static(ROT):
                            spin_j = y[r, src, bj + Lo.POM]
                        vel_j = vec2(y[r, src, bj + Lo.PVX], y[r, src, bj + Lo.PVY])
                        f, slip, ft, energy = contact_force(
                            sep / dist, overlap, vel_j - vel_i, radius_i, spin_i, radius_j, spin_j,
                            xi[r, src, key] if ti.static(TANG) else 0.0,
                            stiffness, damping, stiffness_t, eta_t_now)
                        elastic += energy
                        deepest = ti.max(deepest, overlap)
                        if ti.static(TANG):
                            xi[r, dst, key] = slip
                            if ti.static(ROT):
                                y[r, dst, b + Lo.POM] += lever_arm(radius_i, overlap, CPOINT) * ft
                                y[r, dst, bj + Lo.POM] += lever_arm(radius_j, overlap, CPOINT) * ft
                        y[r, dst, b + Lo.PVX] += f.x
                        y[r, dst, b + Lo.PVY] += f.y
                        y[r, dst, bj + Lo.PVX] -= f.x
                        y[r, dst, bj + Lo.PVY] -= f.y
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            y[r, dst, b + Lo.PVX] /= body[i, 1]
            y[r, dst, b + Lo.PVY] /= body[i, 1]
            if ti.static(ROT):
                y[r, dst, b + Lo.POM] /= body[i, 2]
            else:
                y[r, dst, b + Lo.POM] = 0.0
        y[r, dst, wb + Lo.WX] = wall_velocity
        y[r, dst, wb + Lo.WV] = wall_acceleration(
            DRIVE, resistance, params[r, Lo.P_FORCE], params[r, Lo.P_WALL_MASS],
            params[r, Lo.P_SPRING], y[r, src, wb + Lo.WP], y[r, src, wb + Lo.WX])
        y[r, dst, wb + Lo.WP] = velocity_now
        y[r, dst, wb + Lo.WIF] = resistance
        y[r, dst, wb + Lo.WIN] = normal_on_wall
        return resistance, normal_on_wall, deepest, elastic

    # ------------------------------------------------------------------ contact bookkeeping
    @ti.func
    def record_event(events: ti.template(), ist: ti.template(), r, t, pair, sign):
        e = ist[r, Lo.I_EVENTS]
        if e < events.shape[1]:
            events[r, e, 0] = t
            events[r, e, 1] = pair
            events[r, e, 2] = sign
        ist[r, Lo.I_EVENTS] = e + 1
        ist[r, Lo.I_EVENTS_TOTAL] += 1

    @ti.func
    def flag_for(overlap, flag, band):
        """Contact flag for overlap δ: 1 if δ > band, 0 if δ < -band, unchanged in between."""
        result = flag
        if overlap > band:
            result = 1
        elif overlap < -band:
            result = 0
        return result

    @ti.func
    def sync_contacts(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
                      body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
                      tab_count: ti.template(), tab_geom: ti.template(), events: ti.template(), ist: ti.template(),
                      r, s, n, box_length, cell_width, t, band):
        """Set each contact flag to δ > 0 at y[s]; a contact that begins or ends gets ξ = 0.

        Flags of contacts with |δ| <= band are kept (rk4-event accepts a located event
        on either side of δ = 0 within its tolerance). Pair contacts that begin or end
        are written to the collision-event buffer.
        """
        n_semi = tab_wall.shape[1]
        n_cells = tab_count.shape[1]
        wall_keys = n * 2 * n_semi * 2
        for i in range(n):
            radius_i = body[i, 0]
            for w in range(2):
                u, yy = wall_frame(y, params, r, s, i, w, n)
                first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
                for q in range(count):
                    key, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                        first, q, box_length, n_semi)
                    now = flag_for(radius_i + radius_j - sep.norm(), active[r, key], band)
                    if now != active[r, key]:
                        active[r, key] = now
                        if ti.static(TANG):
                            xi[r, s, key] = 0.0
            if ti.static(PAIRS):
                for j in range(i + 1, n):
                    key = pair_key(i, j, n, wall_keys)
                    sep = pair_separation(y, r, s, i, j, box_length)
                    now = flag_for(radius_i + body[j, 0] - sep.norm(), active[r, key], band)
                    if now != active[r, key]:
                        active[r, key] = now
                        if ti.static(TANG):
                            xi[r, s, key] = 0.0
                        record_event(events, ist, r, t, key - wall_keys, 2 * now - 1)

    @ti.func
    def contact_overlap(y: ti.template(), params: ti.template(), body: ti.template(),
                        tab_wall: ti.template(), tab_cells: ti.template(), tab_count: ti.template(), tab_geom: ti.template(),
                        r, s, n, key, box_length, cell_width):
        """δ of the contact ``key`` at y[s] (-1 if the pair is out of reach)."""
        n_semi = tab_wall.shape[1]
        n_cells = tab_count.shape[1]
        wall_keys = n * 2 * n_semi * 2
        overlap = -1.0
        if key >= wall_keys:
            p = key - wall_keys
            i = 0
            while p >= n - 1 - i:
                p -= n - 1 - i
                i += 1
            j = i + 1 + p
            overlap = body[i, 0] + body[j, 0] - pair_separation(y, r, s, i, j, box_length).norm()
        else:
            i = key // (4 * n_semi)
            w = (key // (2 * n_semi)) % 2
            u, yy = wall_frame(y, params, r, s, i, w, n)
            first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
            for q in range(count):
                k2, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                   first, q, box_length, n_semi)
                if k2 == key:
                    overlap = body[i, 0] + radius_j - sep.norm()
        return overlap

    @ti.func
    def earliest_crossing(y: ti.template(), active: ti.template(), params: ti.template(),
                          body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
                          tab_count: ti.template(), tab_geom: ti.template(), r, n, box_length, cell_width):
        """Contact whose δ changed sign between y[S_STATE] and y[S_END] first (linear estimate).

        Returns (key or -1, δ at the start, δ at the end).
        """
        n_semi = tab_wall.shape[1]
        n_cells = tab_count.shape[1]
        wall_keys = n * 2 * n_semi * 2
        best = -1
        best_frac = 2.0
        g0 = 0.0
        g1 = 0.0
        for i in range(n):
            radius_i = body[i, 0]
            for w in range(2):
                u, yy = wall_frame(y, params, r, Lo.S_END, i, w, n)
                first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
                for q in range(count):
                    key, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                        first, q, box_length, n_semi)
                    end = radius_i + radius_j - sep.norm()
                    if (1 if end > 0.0 else 0) != active[r, key]:
                        start = contact_overlap(y, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                                r, Lo.S_STATE, n, key, box_length, cell_width)
                        frac = start / (start - end) if start != end else 0.0
                        if frac < best_frac:
                            best_frac = frac
                            best = key
                            g0 = start
                            g1 = end
            if ti.static(PAIRS):
                for j in range(i + 1, n):
                    key = pair_key(i, j, n, wall_keys)
                    end = radius_i + body[j, 0] - pair_separation(y, r, Lo.S_END, i, j, box_length).norm()
                    if (1 if end > 0.0 else 0) != active[r, key]:
                        start = radius_i + body[j, 0] - pair_separation(y, r, Lo.S_STATE, i, j, box_length).norm()
                        frac = start / (start - end) if start != end else 0.0
                        if frac < best_frac:
                            best_frac = frac
                            best = key
                            g0 = start
                            g1 = end
        # also flagged contacts that left the candidate list entirely are not missed:
        # the cell table has a margin of reach, so a contact ends before it leaves.
        return best, g0, g1

    # ------------------------------------------------------------------ slot algebra
    @ti.func
    def combine(y: ti.template(), xi: ti.template(), r, dst, base, coeff, k):
        """y[dst] = y[base] + coeff * y[k] (and the same for ξ)."""
        for q in range(y.shape[2]):
            y[r, dst, q] = y[r, base, q] + coeff * y[r, k, q]
        if ti.static(TSPRING):
            for c in range(xi.shape[2]):
                xi[r, dst, c] = xi[r, base, c] + coeff * xi[r, k, c]

    @ti.func
    def copy_slot(y: ti.template(), xi: ti.template(), r, dst, src):
        for q in range(y.shape[2]):
            y[r, dst, q] = y[r, src, q]
        if ti.static(TSPRING):
            for c in range(xi.shape[2]):
                xi[r, dst, c] = xi[r, src, c]

    # ------------------------------------------------------------------ integrators
    @ti.func
    def rk4(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
            body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
            tab_count: ti.template(), tab_geom: ti.template(), r, n, box_length, cell_width, v_now, eta_t_now, h):
        """Classic RK4 from y[S_STATE] over h into y[S_END]. Returns (F, N, δmax, E_el) at the start.

        Stages k1..k4 go to slots S_K1..S_K4; one loop over the stages keeps a single
        inlined copy of ``evaluate`` (compile time).
        """
        F = 0.0
        N = 0.0
        deep = 0.0
        el = 0.0
        for stage in range(4):
            src = Lo.S_STATE if stage == 0 else Lo.S_TMP
            F_s, N_s, deep_s, el_s = evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                              r, src, Lo.S_K1 + stage, n, box_length, cell_width,
                                              v_now, eta_t_now)
            if stage == 0:
                F = F_s
                N = N_s
                el = el_s
            deep = ti.max(deep, deep_s)
            if stage < 3:
                combine(y, xi, r, Lo.S_TMP, Lo.S_STATE, (0.5 if stage < 2 else 1.0) * h, Lo.S_K1 + stage)
        sixth = h / 6.0
        for q in range(y.shape[2]):
            y[r, Lo.S_END, q] = y[r, Lo.S_STATE, q] + sixth * (
                y[r, Lo.S_K1, q] + 2.0 * y[r, Lo.S_K2, q] + 2.0 * y[r, Lo.S_K3, q] + y[r, Lo.S_K4, q])
        if ti.static(TSPRING):
            for c in range(xi.shape[2]):
                xi[r, Lo.S_END, c] = xi[r, Lo.S_STATE, c] + sixth * (
                    xi[r, Lo.S_K1, c] + 2.0 * xi[r, Lo.S_K2, c] + 2.0 * xi[r, Lo.S_K3, c] + xi[r, Lo.S_K4, c])
        return F, N, deep, el

    @ti.func
    def verlet(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
               body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
               tab_count: ti.template(), tab_geom: ti.template(), r, n, box_length, cell_width, v_now, eta_t_now, h):
        """Velocity Verlet over h; y[S_K1] holds dy/dt at the start and is updated.

        Positions (x, y, θ, X) advance with the half-step velocities; forces are taken at
        the new positions with the predicted velocity v + h a; ξ advances by h u_t;
        ∫F dt and ∫N dt by the trapezoid rule. Returns (F, N, δmax, E_el) at the start.
        """
        wb = Lo.PARTICLE_STRIDE * n
        F = y[r, Lo.S_K1, wb + Lo.WIF]
        N = y[r, Lo.S_K1, wb + Lo.WIN]
        copy_slot(y, xi, r, Lo.S_TMP, Lo.S_STATE)
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            for c in ti.static([(Lo.PX, Lo.PVX), (Lo.PY, Lo.PVY), (Lo.PTH, Lo.POM)]):
                half = y[r, Lo.S_STATE, b + c[1]] + 0.5 * h * y[r, Lo.S_K1, b + c[1]]
                y[r, Lo.S_TMP, b + c[0]] = y[r, Lo.S_STATE, b + c[0]] + h * half
                y[r, Lo.S_TMP, b + c[1]] = half + 0.5 * h * y[r, Lo.S_K1, b + c[1]]
                y[r, Lo.S_END, b + c[1]] = half
        half_wall = y[r, Lo.S_STATE, wb + Lo.WV] + 0.5 * h * y[r, Lo.S_K1, wb + Lo.WV]
        y[r, Lo.S_TMP, wb + Lo.WX] = y[r, Lo.S_STATE, wb + Lo.WX] + h * half_wall
        y[r, Lo.S_TMP, wb + Lo.WV] = half_wall + 0.5 * h * y[r, Lo.S_K1, wb + Lo.WV]
        y[r, Lo.S_TMP, wb + Lo.WP] = y[r, Lo.S_STATE, wb + Lo.WP] + h * v_now
        if ti.static(TSPRING):
            for c in range(xi.shape[2]):
                xi[r, Lo.S_TMP, c] = xi[r, Lo.S_STATE, c] + h * xi[r, Lo.S_K1, c]
        _, _, deep, el = evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, r,
                                  Lo.S_TMP, Lo.S_K2, n, box_length, cell_width, v_now, eta_t_now)
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            for c in ti.static([Lo.PVX, Lo.PVY, Lo.POM]):
                y[r, Lo.S_TMP, b + c] = y[r, Lo.S_END, b + c] + 0.5 * h * y[r, Lo.S_K2, b + c]
        y[r, Lo.S_TMP, wb + Lo.WV] = half_wall + 0.5 * h * y[r, Lo.S_K2, wb + Lo.WV]
        for c in ti.static([Lo.WIF, Lo.WIN]):
            y[r, Lo.S_TMP, wb + c] = y[r, Lo.S_STATE, wb + c] + 0.5 * h * (
                y[r, Lo.S_K1, wb + c] + y[r, Lo.S_K2, wb + c])
        copy_slot(y, xi, r, Lo.S_STATE, Lo.S_TMP)
        for q in range(y.shape[2]):
            y[r, Lo.S_K1, q] = y[r, Lo.S_K2, q]
        if ti.static(TSPRING):
            for c in range(xi.shape[2]):
                xi[r, Lo.S_K1, c] = xi[r, Lo.S_K2, c]
        return F, N, deep, el

    @ti.func
    def rk4_event(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
                  body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
                  tab_count: ti.template(), tab_geom: ti.template(), events: ti.template(), ist: ti.template(),
                  r, n, box_length, cell_width, v_now, eta_t_now, h, t, tolerance, synced):
        """RK4 over h with the step split where a contact begins or ends.

        Sub-step: freeze the contact set and take RK4 to the end of the step. If some δ
        changed sign against its flag, bracket the earliest crossing [ta, tb] and shrink
        it by the Illinois method, each trial an RK4 step from the sub-step start; accept
        the state at tb (just past the crossing), flip that contact's flag (ξ = 0), and go
        on with the rest of the step. Written as one loop around a single ``rk4`` call.
        ``synced``: the flags already match δ at the start (the previous step ended on a
        clean scan). Returns (F, N, δmax, E_el, whether the end state is clean).
        """
        n_semi = tab_wall.shape[1]
        wall_keys = n * 2 * n_semi * 2
        remaining = h
        elapsed = 0.0
        F = 0.0
        N = 0.0
        deep = 0.0
        el = 0.0
        sub = 0
        first = True
        need_sync = not synced
        clean = False
        searching = False
        finalizing = False
        key = -1
        new_flag = 0
        ta = 0.0
        tb = 0.0
        ga = 0.0
        gb = 0.0
        side = 0
        iterations = 0
        trial = remaining
        while remaining > 0.0:
            if need_sync:
                sync_contacts(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, events, ist,
                              r, Lo.S_STATE, n, box_length, cell_width, t + elapsed, tolerance)
                need_sync = False
            F1, N1, d1, e1 = rk4(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, r, n,
                                 box_length, cell_width, v_now, eta_t_now, trial)
            if first:
                F = F1
                N = N1
                el = e1
                first = False
            deep = ti.max(deep, d1)
            accept = False
            toggle = False
            if finalizing:
                accept = True
                toggle = True
            elif not searching:
                key, ga, gb = earliest_crossing(y, active, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                                r, n, box_length, cell_width)
                if key < 0 or sub >= MAX_SUBSTEPS - 1:
                    accept = True
                    clean = key < 0
                elif (1 if ga > 0.0 else 0) != active[r, key]:
                    # δ was already across 0 (inside the tolerance band) at the sub-step start:
                    # flip the flag there and redo the sub-step
                    active[r, key] = 1 - active[r, key]
                    if ti.static(TANG):
                        xi[r, Lo.S_STATE, key] = 0.0
                    if key >= wall_keys:
                        record_event(events, ist, r, t + elapsed, key - wall_keys, 2 * active[r, key] - 1)
                    sub += 1
                else:
                    searching = True
                    new_flag = 1 - active[r, key]
                    ta = 0.0
                    tb = trial
                    side = 0
                    iterations = 0
                    if ti.abs(gb) < tolerance:
                        accept = True
                        toggle = True
            else:
                iterations += 1
                gm = contact_overlap(y, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                     r, Lo.S_END, n, key, box_length, cell_width)
                at_tb = (1 if gm > 0.0 else 0) == new_flag
                if at_tb:
                    tb = trial
                    gb = gm
                    if side == -1:
                        ga *= 0.5
                    side = -1
                else:
                    ta = trial
                    ga = gm
                    if side == 1:
                        gb *= 0.5
                    side = 1
                if ti.abs(gm) < tolerance:
                    # δ = 0 to the tolerance: accept this state on either side of the root
                    accept = True
                    toggle = True
                elif tb - ta <= 1e-13 * h or iterations >= 40:
                    if at_tb:
                        accept = True
                        toggle = True
                    else:
                        finalizing = True
                        trial = tb
            if accept:
                copy_slot(y, xi, r, Lo.S_STATE, Lo.S_END)
                if toggle:
                    active[r, key] = new_flag
                    if ti.static(TANG):
                        xi[r, Lo.S_STATE, key] = 0.0
                    if key >= wall_keys:
                        record_event(events, ist, r, t + elapsed + trial, key - wall_keys, 2 * new_flag - 1)
                    remaining -= trial
                    elapsed += trial
                else:
                    remaining = 0.0
                sub += 1
                searching = False
                finalizing = False
                need_sync = True
                trial = remaining
            elif searching and not finalizing:
                tm = (ta * gb - tb * ga) / (gb - ga)
                if not (tm > ta and tm < tb):
                    tm = 0.5 * (ta + tb)
                trial = tm
        return F, N, deep, el, clean

    # ------------------------------------------------------------------ recording
    @ti.func
    def contact_tally(y: ti.template(), active: ti.template(), params: ti.template(), body: ti.template(),
                      tab_wall: ti.template(), tab_cells: ti.template(), tab_count: ti.template(),
                      tab_geom: ti.template(), rec: ti.template(), rec_cols: ti.template(),
                      r, row, n, box_length, cell_width):
        """Record columns contacts, contact_load at y[S_STATE]: per particle, the contacts the
        force acts through (as in evaluate) and Σ |f_n| (contact.normal_force), in the register
        engine's order of operations (rhs.contact_tally), so both engines record the same bits."""
        n_semi = tab_wall.shape[1]
        n_cells = tab_count.shape[1]
        wall_keys = n * 2 * n_semi * 2
        wb = Lo.PARTICLE_STRIDE * n
        s = Lo.S_STATE
        stiffness = params[r, Lo.P_K]
        damping = params[r, Lo.P_ETA]
        wall_velocity = y[r, s, wb + Lo.WV]
        c_col = rec_cols[Lo.Q_CONTACTS]
        l_col = rec_cols[Lo.Q_LOAD]
        for i in range(n):
            if c_col >= 0:
                rec[r, row, c_col + i] = 0.0
            if l_col >= 0:
                rec[r, row, l_col + i] = 0.0
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            radius_i = body[i, 0]
            vel_i = vec2(y[r, s, b + Lo.PVX], y[r, s, b + Lo.PVY])
            for w in range(2):
                u, yy = wall_frame(y, params, r, s, i, w, n)
                first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
                for q in range(count):
                    key, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                        first, q, box_length, n_semi)
                    dist = sep.norm()
                    overlap = radius_i + radius_j - dist
                    touching = overlap > 0.0
                    if ti.static(EVENT):
                        touching = active[r, key] != 0
                    if touching:
                        relative = vec2(wall_velocity * w, 0.0) - vel_i
                        fn = normal_force(overlap, relative.dot(sep / dist), stiffness, damping, CLAMP)
                        if c_col >= 0:
                            rec[r, row, c_col + i] += 1.0
                        if l_col >= 0:
                            rec[r, row, l_col + i] += ti.abs(fn)
            if ti.static(PAIRS):
                for j in range(i + 1, n):
                    bj = Lo.PARTICLE_STRIDE * j
                    key = pair_key(i, j, n, wall_keys)
                    sep = pair_separation(y, r, s, i, j, box_length)
                    dist = sep.norm()
                    overlap = radius_i + body[j, 0] - dist
                    touching = overlap > 0.0
                    if ti.static(EVENT):
                        touching = active[r, key] != 0
                    if touching:
                        relative = vec2(y[r, s, bj + Lo.PVX], y[r, s, bj + Lo.PVY]) - vel_i
                        fn = ti.abs(normal_force(overlap, relative.dot(sep / dist), stiffness, damping, CLAMP))
                        if c_col >= 0:
                            rec[r, row, c_col + i] += 1.0
                            rec[r, row, c_col + j] += 1.0
                        if l_col >= 0:
                            rec[r, row, l_col + i] += fn
                            rec[r, row, l_col + j] += fn

    @ti.func
    def record(y: ti.template(), xi: ti.template(), active: ti.template(), params: ti.template(),
               body: ti.template(), tab_wall: ti.template(), tab_cells: ti.template(),
               tab_count: ti.template(), tab_geom: ti.template(), rec: ti.template(), rec_cols: ti.template(),
               r, row, n, box_length, cell_width, v_now, eta_t_now):
        """Write the requested quantities of y[S_STATE] into rec[r, row, :]."""
        wb = Lo.PARTICLE_STRIDE * n
        F, N, _, elastic = evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, r,
                                    Lo.S_STATE, Lo.S_AUX, n, box_length, cell_width, v_now, eta_t_now)
        if rec_cols[Lo.Q_F] >= 0:
            rec[r, row, rec_cols[Lo.Q_F]] = F
        if rec_cols[Lo.Q_N] >= 0:
            rec[r, row, rec_cols[Lo.Q_N]] = N
        if rec_cols[Lo.Q_X] >= 0:
            rec[r, row, rec_cols[Lo.Q_X]] = y[r, Lo.S_STATE, wb + Lo.WX]
        if rec_cols[Lo.Q_WV] >= 0:
            rec[r, row, rec_cols[Lo.Q_WV]] = y[r, Lo.S_STATE, wb + Lo.WV]
        if rec_cols[Lo.Q_P] >= 0:
            rec[r, row, rec_cols[Lo.Q_P]] = y[r, Lo.S_STATE, wb + Lo.WP]
        if rec_cols[Lo.Q_E] >= 0:
            kinetic = 0.0
            for i in range(n):
                b = Lo.PARTICLE_STRIDE * i
                kinetic += 0.5 * body[i, 1] * (y[r, Lo.S_STATE, b + Lo.PVX] ** 2 + y[r, Lo.S_STATE, b + Lo.PVY] ** 2)
                kinetic += 0.5 * body[i, 2] * y[r, Lo.S_STATE, b + Lo.POM] ** 2
            rec[r, row, rec_cols[Lo.Q_E]] = kinetic + elastic
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            if rec_cols[Lo.Q_POS] >= 0:
                rec[r, row, rec_cols[Lo.Q_POS] + 2 * i] = y[r, Lo.S_STATE, b + Lo.PX]
                rec[r, row, rec_cols[Lo.Q_POS] + 2 * i + 1] = y[r, Lo.S_STATE, b + Lo.PY]
            if rec_cols[Lo.Q_VEL] >= 0:
                rec[r, row, rec_cols[Lo.Q_VEL] + 2 * i] = y[r, Lo.S_STATE, b + Lo.PVX]
                rec[r, row, rec_cols[Lo.Q_VEL] + 2 * i + 1] = y[r, Lo.S_STATE, b + Lo.PVY]
            if rec_cols[Lo.Q_ANG] >= 0:
                rec[r, row, rec_cols[Lo.Q_ANG] + i] = y[r, Lo.S_STATE, b + Lo.PTH]
            if rec_cols[Lo.Q_SPIN] >= 0:
                rec[r, row, rec_cols[Lo.Q_SPIN] + i] = y[r, Lo.S_STATE, b + Lo.POM]
        if rec_cols[Lo.Q_GAP] >= 0:
            p = 0
            for i in range(n):
                for j in range(i + 1, n):
                    rec[r, row, rec_cols[Lo.Q_GAP] + p] = pair_separation(
                        y, r, Lo.S_STATE, i, j, box_length).norm() - body[i, 0] - body[j, 0]
                    p += 1
        if rec_cols[Lo.Q_CONTACTS] >= 0 or rec_cols[Lo.Q_LOAD] >= 0:
            contact_tally(y, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, rec, rec_cols,
                          r, row, n, box_length, cell_width)

    # ------------------------------------------------------------------ the kernel
    @ti.kernel
    def advance(y: ti.types.ndarray(), xi: ti.types.ndarray(), active: ti.types.ndarray(),
                params: ti.types.ndarray(), sched: ti.types.ndarray(), stage_steps: ti.types.ndarray(),
                body: ti.types.ndarray(), tab_wall: ti.types.ndarray(), tab_cells: ti.types.ndarray(),
                tab_count: ti.types.ndarray(), tab_geom: ti.types.ndarray(), acc: ti.types.ndarray(), ist: ti.types.ndarray(),
                fst: ti.types.ndarray(), rec: ti.types.ndarray(), rec_cols: ti.types.ndarray(),
                events: ti.types.ndarray(), noise_key: ti.types.ndarray(),
                n: ti.i32, box_length: float, cell_width: float, dt: float,
                step_begin: ti.i64, step_end: ti.i64, rec_every: ti.i64, rec_first: ti.i64,
                overlap_limit: float, finite_bound: float, tolerance: float):
        """Advance every running replica from step_begin to step_end (see ARCHITECTURE.md)."""
        n_stages = stage_steps.shape[0]
        wb = Lo.PARTICLE_STRIDE * n
        ti.loop_config(block_dim=THREAD_BLOCK)
        for it in range(y.shape[0] * BLOCK):
            if it % BLOCK == 0:
                r = it // BLOCK
                if ist[r, Lo.I_STATUS] == Lo.STATUS_OK:
                    stage = ist[r, Lo.I_STAGE]
                    if ti.static(TRACK):
                        sync_contacts(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, events,
                                      ist, r, Lo.S_STATE, n, box_length, cell_width, step_begin * dt, tolerance)
                    synced = True
                    # Verlet keeps dy/dt of the state in S_K1 between calls (and in
                    # checkpoints), so chunk boundaries do not change a trajectory
                    refresh = step_begin == 0
                    s = step_begin
                    while s < step_end:
                        while stage < n_stages - 1 and s >= stage_steps[stage, Lo.ST_END]:
                            stage += 1
                        t = s * dt
                        v_now = sched[r, stage, Lo.SCH_V]
                        eta_t_now = sched[r, stage, Lo.SCH_ETA_T]
                        if s == stage_steps[stage, Lo.ST_START]:
                            if ti.static(not DYNAMIC_WALL):
                                y[r, Lo.S_STATE, wb + Lo.WV] = v_now
                            refresh = True
                        if s == stage_steps[stage, Lo.ST_WINDOW]:
                            y[r, Lo.S_STATE, wb + Lo.WIF] = 0.0
                            y[r, Lo.S_STATE, wb + Lo.WIN] = 0.0
                            acc[r, stage, Lo.A_FMAX] = -1e300
                            acc[r, stage, Lo.A_FMIN] = 1e300
                            acc[r, stage, Lo.A_KX] = 0.0
                            acc[r, stage, Lo.A_KY] = 0.0
                            for i in range(n):
                                acc[r, stage, Lo.ACC_FIXED + i] = y[r, Lo.S_STATE, Lo.PARTICLE_STRIDE * i + Lo.PX]
                        if rec_every > 0 and s % rec_every == 0:
                            record(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, rec,
                                   rec_cols, r, ti.cast(s // rec_every - rec_first, ti.i32), n,
                                   box_length, cell_width, v_now, eta_t_now)
                        F = 0.0
                        deep = 0.0
                        if ti.static(EVENT):
                            F, _, deep, _, synced = rk4_event(y, xi, active, params, body, tab_wall, tab_cells,
                                                              tab_count, tab_geom, events, ist, r, n, box_length,
                                                              cell_width, v_now, eta_t_now, dt, t, tolerance,
                                                              synced)
                        elif ti.static(VERLET):
                            if refresh:
                                evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                         r, Lo.S_STATE, Lo.S_K1, n, box_length, cell_width, v_now, eta_t_now)
                                refresh = False
                            F, _, deep, _ = verlet(y, xi, active, params, body, tab_wall, tab_cells,
                                                   tab_count, tab_geom, r, n, box_length, cell_width, v_now,
                                                   eta_t_now, dt)
                            if ti.static(TRACK):
                                sync_contacts(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                              events, ist, r, Lo.S_STATE, n, box_length, cell_width, t + dt, 0.0)
                        else:
                            F, _, deep, _ = rk4(y, xi, active, params, body, tab_wall, tab_cells,
                                                tab_count, tab_geom, r, n, box_length, cell_width, v_now,
                                                eta_t_now, dt)
                            copy_slot(y, xi, r, Lo.S_STATE, Lo.S_END)
                            if ti.static(TRACK):
                                sync_contacts(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom,
                                              events, ist, r, Lo.S_STATE, n, box_length, cell_width, t + dt, 0.0)
                        if ti.static(NOISE):
                            # white noise: an impulse after the full step (taifric.noise)
                            kicked = apply_velocity_kick(y, params, noise_key, r, n, s, dt)
                            if ti.static(VERLET):  # its stored dy/dt must see the kick
                                if kicked:
                                    evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count,
                                             tab_geom, r, Lo.S_STATE, Lo.S_K1, n, box_length, cell_width,
                                             v_now, eta_t_now)
                        if s >= stage_steps[stage, Lo.ST_WINDOW]:
                            acc[r, stage, Lo.A_FMAX] = ti.max(acc[r, stage, Lo.A_FMAX], F)
                            acc[r, stage, Lo.A_FMIN] = ti.min(acc[r, stage, Lo.A_FMIN], F)
                            accumulate_kinetic(y, acc, body, r, stage, n, dt)
                        fst[r, Lo.F_DEEPEST] = ti.max(fst[r, Lo.F_DEEPEST], deep)
                        # guard: a replica that blows up stops alone, with time and cause
                        bad = 0
                        for q in range(wb + 2):
                            if not (ti.abs(y[r, Lo.S_STATE, q]) <= finite_bound):
                                bad = Lo.STATUS_NONFINITE
                        if bad == 0 and deep > overlap_limit:
                            bad = Lo.STATUS_OVERLAP
                        if bad == 0:
                            for i in range(n):
                                height_i = y[r, Lo.S_STATE, Lo.PARTICLE_STRIDE * i + Lo.PY]
                                if height_i < 0.0 or height_i > params[r, Lo.P_HEIGHT]:
                                    bad = Lo.STATUS_ESCAPED
                        if bad != 0:
                            ist[r, Lo.I_STATUS] = bad
                            ist[r, Lo.I_STOP_STEP] = ti.cast(s + 1, ti.i32)
                            fst[r, Lo.F_STOP_VALUE] = deep
                            break
                        if s + 1 == stage_steps[stage, Lo.ST_END]:
                            window = (stage_steps[stage, Lo.ST_END] - stage_steps[stage, Lo.ST_WINDOW]) * dt
                            acc[r, stage, Lo.A_F] = y[r, Lo.S_STATE, wb + Lo.WIF] / window
                            acc[r, stage, Lo.A_N] = y[r, Lo.S_STATE, wb + Lo.WIN] / window
                            for i in range(n):
                                acc[r, stage, Lo.ACC_FIXED + n + i] = (
                                    y[r, Lo.S_STATE, Lo.PARTICLE_STRIDE * i + Lo.PX]
                                    - acc[r, stage, Lo.ACC_FIXED + i]) / window
                        s += 1
                    ist[r, Lo.I_STAGE] = stage

    @ti.kernel
    def probe(y: ti.types.ndarray(), xi: ti.types.ndarray(), active: ti.types.ndarray(),
              params: ti.types.ndarray(), sched: ti.types.ndarray(), body: ti.types.ndarray(),
              tab_wall: ti.types.ndarray(), tab_cells: ti.types.ndarray(), tab_count: ti.types.ndarray(), tab_geom: ti.types.ndarray(),
              out: ti.types.ndarray(), n: ti.i32, box_length: float, cell_width: float):
        """out[r] = (F, N, deepest overlap, elastic energy) at y[r, S_STATE] (flags from δ > 0)."""
        for r in range(y.shape[0]):
            for c in range(active.shape[1]):
                active[r, c] = 0
            n_semi = tab_wall.shape[1]
            n_cells = tab_count.shape[1]
            for i in range(n):
                for w in range(2):
                    u, yy = wall_frame(y, params, r, Lo.S_STATE, i, w, n)
                    first, count = candidate_range(tab_count, tab_geom, w, u, box_length, cell_width, n_cells)
                    for q in range(count):
                        key, sep, radius_j = wall_candidate(tab_wall, tab_cells, tab_geom, params, r, i, w, u, yy,
                                                            first, q, box_length, n_semi)
                        if body[i, 0] + radius_j - sep.norm() > 0.0:
                            active[r, key] = 1
                if ti.static(PAIRS):
                    for j in range(i + 1, n):
                        sep = pair_separation(y, r, Lo.S_STATE, i, j, box_length)
                        if body[i, 0] + body[j, 0] - sep.norm() > 0.0:
                            active[r, pair_key(i, j, n, n * 4 * n_semi)] = 1
            stage = 0
            F, N, deep, el = evaluate(y, xi, active, params, body, tab_wall, tab_cells, tab_count, tab_geom, r,
                                      Lo.S_STATE, Lo.S_AUX, n, box_length, cell_width,
                                      sched[r, stage, Lo.SCH_V], sched[r, stage, Lo.SCH_ETA_T])
            out[r, 0] = F
            out[r, 1] = N
            out[r, 2] = deep
            out[r, 3] = el

    return {"advance": advance, "probe": probe}
