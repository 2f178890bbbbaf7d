"""A prototype Taichi kernel for the N = 1 normal-force scene: the state in registers.

Not part of the engine: it measures what the engine's design costs. It runs the same
problem as the peers (``peers.PeerProblem``: taifric's "rk4" or "verlet", same start,
same dt) with the engine's padded replica loop (one replica per block of 1024
iterations, so small ensembles use every thread), but

- the replica's state lives in local variables for the whole time loop (the engine
  reads and writes ``y[r, slot, q]`` ndarray elements for every stage, ~11 components
  and 8 slots per replica);
- the wall lookup is ``floor`` of the particle's x in each wall's frame (the engine walks a
  cell table of dynamic length through ndarrays);
- no per-step guard loop, records, stage schedule or contact flags.

The difference in ns per particle-step between this and ``taifric`` is the price of the
engine's generality; see RESULTS.md, "Peers".
"""


import functools

import numpy as np
import taichi as ti

BLOCK = 1024


@ti.func
def _contact(sx, sy, wv, vx, vy, K, eta, rsum):
    d = ti.sqrt(sx * sx + sy * sy)
    ov = rsum - d
    fx = 0.0
    fy = 0.0
    if ov > 0.0:
        nx = sx / d
        ny = sy / d
        f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
        fx = f * nx
        fy = f * ny
    return fx, fy


@ti.func
def _rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V):
    u = x - 1.0
    j0 = ti.floor(u)
    f1x, f1y = _contact(u - j0, y, 0.0, vx, vy, K, eta, rsum)
    f2x, f2y = _contact(u - (j0 + 1.0), y, 0.0, vx, vy, K, eta, rsum)
    uu = x - 1.0 - (s + X)
    k0 = ti.floor(uu)
    f3x, f3y = _contact(uu - k0, y - h, V, vx, vy, K, eta, rsum)
    f4x, f4y = _contact(uu - (k0 + 1.0), y - h, V, vx, vy, K, eta, rsum)
    Fx = f1x + f2x + f3x + f4x
    Fy = f1y + f2y + f3y + f4y
    return Fx / m, Fy / m, f3x + f4x


@ti.func
def _rhs_table(tab_wall: ti.template(), tab_cells: ti.template(), tab_count: ti.template(), cell_width,
               x, y, vx, vy, X, K, eta, r1, m, h, s, V):
    """_rhs with the engine's wall lookup: a cell table of candidates walked through ndarrays."""
    n_cells = tab_count.shape[1]
    Fx = 0.0
    Fy = 0.0
    R = 0.0
    for w in range(2):
        shift = 0.0
        if w == 1:
            shift = s + X
        u = x - 1.0 - shift
        c = ti.cast(ti.floor((u - ti.floor(u)) / cell_width), ti.i32)
        c = ti.min(ti.max(c, 0), n_cells - 1)
        for q in range(tab_count[w, c]):
            k = tab_cells[w, c, q, 0]
            image = ti.cast(ti.floor(u), ti.i32) + tab_cells[w, c, q, 1]
            cx = tab_wall[w, k, 0] + image
            cy = tab_wall[w, k, 1]
            if w == 1:
                cy += h
            sx = u - cx
            sy = y - cy
            d = ti.sqrt(sx * sx + sy * sy)
            ov = r1 + tab_wall[w, k, 2] - d
            if ov > 0.0:
                nx = sx / d
                ny = sy / d
                wv = 0.0
                if w == 1:
                    wv = V
                f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
                Fx += f * nx
                Fy += f * ny
                if w == 1:
                    R += f * nx
    return Fx / m, Fy / m, R


@ti.func
def _sync_flags(active: ti.template(), r, x, y, X, rsum, h, s):
    """The engine's per-step contact-flag pass (sync_contacts), for the cost experiment."""
    u = x - 1.0
    j0 = ti.floor(u)
    uu = x - 1.0 - (s + X)
    k0 = ti.floor(uu)
    for q in ti.static(range(2)):
        d0 = ti.sqrt((u - (j0 + q)) ** 2 + y ** 2)
        now0 = 1 if rsum - d0 > 0.0 else 0
        if now0 != active[r, q]:
            active[r, q] = now0
        d1 = ti.sqrt((uu - (k0 + q)) ** 2 + (y - h) ** 2)
        now1 = 1 if rsum - d1 > 0.0 else 0
        if now1 != active[r, 2 + q]:
            active[r, 2 + q] = now1


@functools.lru_cache(maxsize=None)
def build(verlet: bool, sync: bool = False, table: bool = False):
    @ti.func
    def rhs(tab_wall: ti.template(), tab_cells: ti.template(), tab_count: ti.template(), cell_width,
            x, y, vx, vy, X, K, eta, r1, rsum, m, h, s, V):
        out = ti.Vector([0.0, 0.0, 0.0])
        if ti.static(table):
            a, b, c = _rhs_table(tab_wall, tab_cells, tab_count, cell_width, x, y, vx, vy, X, K, eta, r1,
                                 m, h, s, V)
            out = ti.Vector([a, b, c])
        else:
            a, b, c = _rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V)
            out = ti.Vector([a, b, c])
        return out[0], out[1], out[2]

    @ti.kernel
    def advance(st: ti.types.ndarray(), par: ti.types.ndarray(), dt: ti.f64, n_steps: ti.i64,
                n_window: ti.i64, active: ti.types.ndarray(), tab_wall: ti.types.ndarray(),
                tab_cells: ti.types.ndarray(), tab_count: ti.types.ndarray(), cell_width: ti.f64):
        K = par[0]
        eta = par[1]
        r1 = par[2]
        rsum = par[2] + par[3]
        m = par[4]
        h = par[5]
        s = par[6]
        V = par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0
        ti.loop_config(block_dim=BLOCK)
        for it in range(st.shape[0] * BLOCK):
            if it % BLOCK == 0:
                r = it // BLOCK
                x = st[r, 0]
                y = st[r, 1]
                vx = st[r, 2]
                vy = st[r, 3]
                X = st[r, 4]
                IF = st[r, 5]
                if ti.static(verlet):
                    ax, ay, f = rhs(tab_wall, tab_cells, tab_count, cell_width, x, y, vx, vy, X, K, eta, r1, rsum, m, h, s, V)
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = 0.0
                        hx = vx + hh * ax
                        hy = vy + hh * ay
                        x = x + dt * hx
                        y = y + dt * hy
                        X = X + dt * V
                        bx, by, g = rhs(tab_wall, tab_cells, tab_count, cell_width, x, y, hx + hh * ax, hy + hh * ay, X, K, eta, r1, rsum, m, h, s, V)
                        vx = hx + hh * bx
                        vy = hy + hh * by
                        IF = IF + hh * (f + g)
                        ax = bx
                        ay = by
                        f = g
                        if ti.static(sync):
                            _sync_flags(active, r, x, y, X, rsum, h, s)
                        k += 1
                else:
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = 0.0
                        a1x, a1y, f1 = rhs(tab_wall, tab_cells, tab_count, cell_width, x, y, vx, vy, X, K, eta, r1, rsum, m, h, s, V)
                        v2x = vx + hh * a1x
                        v2y = vy + hh * a1y
                        a2x, a2y, f2 = rhs(tab_wall, tab_cells, tab_count, cell_width, x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V,
                                            K, eta, r1, rsum, m, h, s, V)
                        v3x = vx + hh * a2x
                        v3y = vy + hh * a2y
                        a3x, a3y, f3 = rhs(tab_wall, tab_cells, tab_count, cell_width, x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V,
                                            K, eta, r1, rsum, m, h, s, V)
                        v4x = vx + dt * a3x
                        v4y = vy + dt * a3y
                        a4x, a4y, f4 = rhs(tab_wall, tab_cells, tab_count, cell_width, x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V,
                                            K, eta, r1, rsum, m, h, s, V)
                        x += sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
                        y += sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
                        vx += sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
                        vy += sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
                        X += sixth * (V + 2.0 * V + 2.0 * V + V)
                        IF += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
                        if ti.static(sync):
                            _sync_flags(active, r, x, y, X, rsum, h, s)
                        k += 1
                st[r, 0] = x
                st[r, 1] = y
                st[r, 2] = vx
                st[r, 3] = vy
                st[r, 4] = X
                st[r, 5] = IF

    return advance


_TABLES = {}


def _tables():
    if not _TABLES:
        from taifric.geometry import PARTICLE_RADIUS, Wall, build_wall_tables
        w = Wall.regular(1.0)
        t = build_wall_tables(w, w, 1.0, reach=PARTICLE_RADIUS + 0.05)
        _TABLES.update(wall=t["wall"].astype(np.float64), cells=t["cells"], count=t["cell_count"],
                       width=float(t["cell_width"]))
    return _TABLES


def run(problem, threads=None, sync=False, table=False):
    """Advance ``problem`` (threads: those of the process's ti.init); final states [R, 6].

    Cost experiments: sync: also run the engine's per-step contact-flag pass; table: look the
    wall semicircles up in the engine's cell table (ndarrays, dynamic candidate loop)."""
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    active = np.zeros((st.shape[0], 4), np.int32)
    t = _tables()
    build(problem.integrator == "verlet", bool(sync), bool(table))(
        st, np.asarray(problem.par, np.float64), float(problem.dt), int(problem.n_steps),
        int(problem.n_window), active, t["wall"], t["cells"], t["count"], t["width"])
    return st


# ---------------------------------------------------------------------------- ndarray-state variant
# The same rk4 step, but the state and the stage derivatives live in an ndarray
# y[r, slot, component] (slots: state, k1..k4, tmp), written and read back at every stage, as
# in the engine. The only difference from ``build(False)``: where the numbers live.

@ti.func
def _rhs_slots(y: ti.template(), r, src, dst, K, eta, rsum, m, h, s, V):
    ax, ay, f = _rhs(y[r, src, 0], y[r, src, 1], y[r, src, 2], y[r, src, 3], y[r, src, 4],
                     K, eta, rsum, m, h, s, V)
    y[r, dst, 0] = y[r, src, 2]
    y[r, dst, 1] = y[r, src, 3]
    y[r, dst, 2] = ax
    y[r, dst, 3] = ay
    y[r, dst, 4] = V
    y[r, dst, 5] = f


@functools.lru_cache(maxsize=None)
def build_slots():
    @ti.kernel
    def advance(y: ti.types.ndarray(), par: ti.types.ndarray(), dt: ti.f64, n_steps: ti.i64,
                n_window: ti.i64):
        K = par[0]
        eta = par[1]
        rsum = par[2] + par[3]
        m = par[4]
        h = par[5]
        s = par[6]
        V = par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0
        ti.loop_config(block_dim=BLOCK)
        for it in range(y.shape[0] * BLOCK):
            if it % BLOCK == 0:
                r = it // BLOCK
                k = ti.i64(0)
                while k < n_steps:
                    if k == n_window:
                        y[r, 0, 5] = 0.0
                    for stage in range(4):
                        src = 0 if stage == 0 else 5
                        _rhs_slots(y, r, src, 1 + stage, K, eta, rsum, m, h, s, V)
                        if stage < 3:
                            c = hh if stage < 2 else dt
                            for q in range(y.shape[2]):
                                y[r, 5, q] = y[r, 0, q] + c * y[r, 1 + stage, q]
                    for q in range(y.shape[2]):
                        if q == 4:
                            y[r, 0, q] += sixth * (V + 2.0 * V + 2.0 * V + V)
                        else:
                            y[r, 0, q] += sixth * (y[r, 1, q] + 2.0 * y[r, 2, q] + 2.0 * y[r, 3, q] + y[r, 4, q])
                    k += 1

    return advance


def run_slots(problem):
    """rk4 only: the ndarray-state variant (see build_slots)."""
    if problem.integrator != "rk4":
        raise ValueError("the slot variant implements rk4")
    R = problem.state0.shape[0]
    y = np.zeros((R, 6, 6), np.float64)
    y[:, 0, :] = problem.state0
    build_slots()(y, np.asarray(problem.par, np.float64), float(problem.dt), int(problem.n_steps),
                  int(problem.n_window))
    return y[:, 0, :].copy()


# ---------------------------------------------------------------------------- replicas in lanes
# W replicas advance together: every variable is a W-vector, contacts are masked (ti.select)
# instead of branched on. With ti.init(real_matrix_scalarize=False) LLVM sees vector
# arithmetic and can emit SIMD; with the default (scalarized) it still interleaves W
# independent dependency chains.

@functools.lru_cache(maxsize=None)
def build_lanes(verlet: bool, width: int):
    vec = ti.types.vector(width, ti.f64)

    @ti.func
    def contact(sx, sy, wv, vx, vy, K, eta, rsum):
        d = ti.sqrt(sx * sx + sy * sy)
        ov = rsum - d
        nx = sx / d
        ny = sy / d
        f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
        f = ti.select(ov > 0.0, f, 0.0)
        return f * nx, f * ny

    @ti.func
    def rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V):
        u = x - 1.0
        j0 = ti.floor(u)
        ax_, ay_ = contact(u - j0, y, 0.0, vx, vy, K, eta, rsum)
        bx_, by_ = contact(u - (j0 + 1.0), y, 0.0, vx, vy, K, eta, rsum)
        uu = x - 1.0 - (s + X)
        k0 = ti.floor(uu)
        cx_, cy_ = contact(uu - k0, y - h, V, vx, vy, K, eta, rsum)
        dx_, dy_ = contact(uu - (k0 + 1.0), y - h, V, vx, vy, K, eta, rsum)
        Fx = 0.0 + ax_ + bx_ + cx_ + dx_
        Fy = 0.0 + ay_ + by_ + cy_ + dy_
        return Fx / m, Fy / m, 0.0 + cx_ + dx_

    @ti.kernel
    def advance(st: ti.types.ndarray(), par: ti.types.ndarray(), dt: ti.f64, n_steps: ti.i64,
                n_window: ti.i64):
        K = par[0]
        eta = par[1]
        rsum = par[2] + par[3]
        m = par[4]
        h = par[5]
        s = par[6]
        V = par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0
        R = st.shape[0]
        groups = (R + width - 1) // width
        ti.loop_config(block_dim=BLOCK)
        for it in range(groups * BLOCK):
            if it % BLOCK == 0:
                g0 = (it // BLOCK) * width
                x = vec(0.0)
                y = vec(0.0)
                vx = vec(0.0)
                vy = vec(0.0)
                X = vec(0.0)
                IF = vec(0.0)
                for l in ti.static(range(width)):
                    r = ti.min(g0 + l, R - 1)   # pad with copies of the last replica
                    x[l] = st[r, 0]
                    y[l] = st[r, 1]
                    vx[l] = st[r, 2]
                    vy[l] = st[r, 3]
                    X[l] = st[r, 4]
                    IF[l] = st[r, 5]
                if ti.static(verlet):
                    ax, ay, f = rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V)
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = vec(0.0)
                        hx = vx + hh * ax
                        hy = vy + hh * ay
                        x = x + dt * hx
                        y = y + dt * hy
                        X = X + dt * V
                        bx, by, g = rhs(x, y, hx + hh * ax, hy + hh * ay, X, K, eta, rsum, m, h, s, V)
                        vx = hx + hh * bx
                        vy = hy + hh * by
                        IF = IF + hh * (f + g)
                        ax = bx
                        ay = by
                        f = g
                        k += 1
                else:
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = vec(0.0)
                        a1x, a1y, f1 = rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V)
                        v2x = vx + hh * a1x
                        v2y = vy + hh * a1y
                        a2x, a2y, f2 = rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V, K, eta, rsum, m, h, s, V)
                        v3x = vx + hh * a2x
                        v3y = vy + hh * a2y
                        a3x, a3y, f3 = rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V, K, eta, rsum, m, h, s, V)
                        v4x = vx + dt * a3x
                        v4y = vy + dt * a3y
                        a4x, a4y, f4 = rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V, K, eta, rsum, m, h, s, V)
                        x += sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
                        y += sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
                        vx += sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
                        vy += sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
                        X += sixth * (V + 2.0 * V + 2.0 * V + V)
                        IF += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
                        k += 1
                for l in ti.static(range(width)):
                    r = g0 + l
                    if r < R:
                        st[r, 0] = x[l]
                        st[r, 1] = y[l]
                        st[r, 2] = vx[l]
                        st[r, 3] = vy[l]
                        st[r, 4] = X[l]
                        st[r, 5] = IF[l]

    return advance


def run_lanes(problem, width=8):
    """Advance ``problem`` with ``width`` replicas per lane group; final states [R, 6]."""
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    build_lanes(problem.integrator == "verlet", int(width))(
        st, np.asarray(problem.par, np.float64), float(problem.dt), int(problem.n_steps), int(problem.n_window))
    return st
