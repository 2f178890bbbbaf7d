"""The contact scan: every contact a replica can have, visited once (one place for the keys).

``scan_contacts(m, geo, y, visitor, ctx, env)`` walks, for each particle i, the few wall
semicircles it can touch (regular walls by ``floor()`` arithmetic, any other wall through
the cell table of :func:`taifric.geometry.build_wall_tables`), then the pairs i < j
(minimum image in x), and calls the visitor at each candidate:

- ``visitor.wall(ctx, env, key, i, w, sep, radius_j)``: wall w (0 lower, 1 upper), sep the
  vector from the semicircle's centre to particle i;
- ``visitor.after_walls(ctx, env, i)``: after the walls of particle i, before its pairs;
- ``visitor.pair(ctx, env, key, i, j, sep)``: pair i < j, sep = x_i - x_j.

w is a compile-time integer; i and j are too when N is compiled in (``m.n``), else run-time
values (N a run-time number, ``geo.n``: the loops run at run time, taifric.loops); ``ctx`` is the visitor's
mutable accumulator (a Taichi struct, passed by reference), ``env`` read-only values. The
right-hand side, the contact-flag sync, the event search and the overlap probe are four
visitors of this one scan.

Contact keys (index into the flag array ``active[r, :]`` and the tangential history
``xi[r, slot, :]``): (particle, wall, semicircle, image parity) for walls, then one key
per pair; they do not change when a particle crosses the box edge (geometry.py).

``geo`` is a :class:`Geometry` (a NamedTuple made inside the kernel with ``ti.static``):
the wall tables, the box, and the replica's height and upper-wall offset.
"""
from typing import NamedTuple

import taichi as ti

from . import layout as Lo
from .geometry import BOX_ORIGIN, minimum_image, parity, wrap

vec2 = ti.math.vec2

#: Candidates of one wall lookup that the scan unrolls for a visitor with ``unrolled = True``
#: (the force visitor of rk4 and verlet without tangential springs; the paper's walls list 1 or
#: 2 per disc, wider lookups run the rest in a loop): unrolled, a step's candidates are
#: independent straight-line code that the CPU overlaps, where a loop of run-time length ran
#: them one after another. Every visitor unrolled made the rk4-event K_t kernel's cold compile
#: 9x longer (measured: ARCHITECTURE.md, "State in registers").
UNROLLED_CANDIDATES = 2


class Geometry(NamedTuple):
    """What the scan reads (made once per replica inside the kernel)."""

    tab_wall: object    # ndarray [2, S, 3]: semicircle x, y offset, radius
    tab_cells: object   # ndarray [2, n_cells, max_candidates, 2]: (semicircle, image shift)
    tab_count: object   # ndarray [2, n_cells]
    tab_geom: object    # ndarray [2, 4]: regular walls' period, radius, count, reach
    box_length: object  # L
    cell_width: object
    height: object      # h of this replica
    offset: object      # s: x offset of the upper wall
    radius: object      # local vector [N]: particle radii
    walls: object       # local matrix [2, 5]: tab_geom's period, radius, count, reach, and 1 / period
    n: object           # N: m.n compiled in, or the state's (run time: kernels.Model.count)


@ti.func
def wall_table(tab_geom: ti.template()):
    """tab_geom [2, 4] as a local matrix [2, 5], with 1 / period in the last column."""
    walls = ti.Matrix.zero(float, 2, 5)
    for w in ti.static(range(2)):
        for c in ti.static(range(4)):
            walls[w, c] = tab_geom[w, c]
        walls[w, 4] = 1.0 / tab_geom[w, Lo.G_PERIOD]
    return walls


@ti.func
def wall_key(m: ti.template(), geo: ti.template(), i: ti.template(), w: ti.template(), k, image):
    """Key of particle i's contact with image ``image`` of semicircle k of wall w."""
    return ((i * 2 + w) * geo.tab_wall.shape[1] + k) * 2 + parity(image)


@ti.func
def wall_keys(m: ti.template(), geo: ti.template()):
    """Number of wall keys (the first pair key)."""
    return geo.n * 4 * geo.tab_wall.shape[1]


@ti.func
def pair_key(m: ti.template(), geo: ti.template(), i: ti.template(), j: ti.template()):
    """Key of the pair i < j: after every wall key, pairs in row order (0,1), (0,2), ..."""
    return wall_keys(m, geo) + i * geo.n - i * (i + 1) // 2 + (j - i - 1)


@ti.func
def wall_frame(m: ti.template(), geo: ti.template(), y: ti.template(), i: ti.template(), w: ti.template()):
    """x of particle i in the frame of wall w (unwrapped), and its y."""
    shift = 0.0
    if ti.static(w == 1):
        shift = geo.offset + y[m.wb + Lo.WX]
    return y[Lo.PARTICLE_STRIDE * i + Lo.PX] - BOX_ORIGIN - shift, y[Lo.PARTICLE_STRIDE * i + Lo.PY]


@ti.func
def candidate_range(m: ti.template(), geo: ti.template(), w: ti.template(), u):
    """The semicircles of wall w that a particle at wall-frame x = u can touch: (first, count,
    first_j).

    Regular walls (compiled in): semicircles j with |u - j p| <= reach, from floor()
    arithmetic, j = first .. first + count - 1, and first_j the first j as a float (the
    candidates' centres come from it: see :func:`wall_candidate`); otherwise the cell
    table's list for the particle's cell (first = cell; first_j unused).
    """
    first = 0
    count = 0
    first_j = 0.0
    if ti.static(m.regular):
        # u / p as u * (1 / p): at most one ulp apart, which moves a candidate only at the
        # edge of the reach, where no contact is (the reach has a margin)
        inverse_period = geo.walls[w, 4]
        reach = geo.walls[w, Lo.G_REACH]
        first_j = ti.ceil((u - reach) * inverse_period)
        first = ti.cast(first_j, ti.i32)
        count = ti.cast(ti.floor((u + reach) * inverse_period), ti.i32) - first + 1
    else:
        c = ti.cast(ti.floor(wrap(u, geo.box_length) / geo.cell_width), ti.i32)
        first = ti.min(ti.max(c, 0), geo.tab_count.shape[1] - 1)
        count = geo.tab_count[w, first]
    return first, count, first_j


@ti.func
def wall_candidate(m: ti.template(), geo: ti.template(), i: ti.template(), w: ti.template(), u, yy, first,
                   first_j, q):
    """Candidate q of the range from ``candidate_range`` for a particle at (u, yy).

    Returns the contact key, the vector from the semicircle centre to the particle,
    and the semicircle radius; the key is the same whichever lookup found the semicircle.
    A regular wall's centre is x = j p with j = first_j + q taken as a float: the number
    the i32 j = first + q converts back to wherever that cast is defined (|j| < 2^31), so the
    same bits, without a float-int-float round trip in the chain from the state to the
    forces (measured: ARCHITECTURE.md, "State in registers"; the i32 j gives the key only).
    """
    image = 0
    k = 0
    cx = 0.0
    cy = 0.0
    radius = 0.0
    if ti.static(m.regular):
        j = first + q
        n_wall = ti.cast(geo.walls[w, Lo.G_COUNT], ti.i32)
        image = j // n_wall
        k = j - image * n_wall
        cx = (first_j + q) * geo.walls[w, Lo.G_PERIOD]
        radius = geo.walls[w, Lo.G_RADIUS]
    else:
        k = geo.tab_cells[w, first, q, 0]
        image = ti.cast(ti.floor(u / geo.box_length), ti.i32) + geo.tab_cells[w, first, q, 1]
        cx = geo.tab_wall[w, k, 0] + image * geo.box_length
        cy = geo.tab_wall[w, k, 1]
        radius = geo.tab_wall[w, k, 2]
    if ti.static(w == 1):
        cy += geo.height
    return wall_key(m, geo, i, w, k, image), vec2(u - cx, yy - cy), radius


@ti.func
def pair_separation(m: ti.template(), geo: ti.template(), y: ti.template(), i: ti.template(), j: ti.template()):
    """x_i - x_j (minimum image in x)."""
    bi = Lo.PARTICLE_STRIDE * i
    bj = Lo.PARTICLE_STRIDE * j
    dx = minimum_image(y[bi + Lo.PX] - y[bj + Lo.PX], geo.box_length)
    return vec2(dx, y[bi + Lo.PY] - y[bj + Lo.PY])


@ti.func
def squared_distance(sx, sy):
    """|s|² = s_x² + s_y², the radicand of ``Matrix.norm()`` (sqrt(x² + y² + eps), eps = 0: the
    same operations); scalars or W-vectors (taifric.lanes)."""
    return sx * sx + sy * sy + 0.0


#: Relative margin of ``reach_squared`` over (r_i + r_j)²: above the rounding of |s|² and of the
#: square itself in float32 and float64 (a few units of 6e-8 at most).
REACH_SQUARED_MARGIN = 1e-6


@ti.func
def reach_squared(radius_sum):
    """A bound on |s|² below which a contact of reach r_i + r_j = ``radius_sum`` may touch.

    δ = radius_sum - |s| > 0 needs |s| < radius_sum, hence |s|² < radius_sum² (``|s|`` is the
    rounded square root of the rounded |s|², and rounding is monotone): a contact whose |s|²
    is at least this bound does not touch, in any precision, so no square root or division
    is needed to know it (the lanes' acting slots, the force visitor of :mod:`taifric.rhs`)."""
    return radius_sum * radius_sum * (1.0 + REACH_SQUARED_MARGIN)


@ti.func
def may_touch(sep, radius_sum):
    """False only where the contact of separation ``sep`` (a vec2) and reach ``radius_sum``
    cannot touch (δ <= 0): :func:`reach_squared`."""
    return squared_distance(sep.x, sep.y) < reach_squared(radius_sum)


@ti.func
def scan_walls(m: ti.template(), geo: ti.template(), y: ti.template(), i: ti.template(), w: ti.template(),
               visitor: ti.template(), ctx: ti.template(), env: ti.template()):
    """Visit the candidate semicircles of wall w for particle i, in lookup order; for a visitor
    whose ``unrolled`` is True the first UNROLLED_CANDIDATES unrolled (each visited if the
    lookup lists it), the rest in a loop."""
    u, yy = wall_frame(m, geo, y, i, w)
    first, count, first_j = candidate_range(m, geo, w, u)
    unrolled = ti.static(UNROLLED_CANDIDATES if getattr(visitor, "unrolled", False) else 0)
    for q in ti.static(range(unrolled)):
        if q < count:
            key, sep, radius_j = wall_candidate(m, geo, i, w, u, yy, first, first_j, q)
            visitor.wall(ctx, env, key, i, w, sep, radius_j)
    for q in range(unrolled, count):
        key, sep, radius_j = wall_candidate(m, geo, i, w, u, yy, first, first_j, q)
        visitor.wall(ctx, env, key, i, w, sep, radius_j)


@ti.func
def scan_contacts(m: ti.template(), geo: ti.template(), y: ti.template(), visitor: ti.template(),
                  ctx: ti.template(), env: ti.template()):
    """Visit every candidate contact of state y: walls of particle 0, its pairs, walls of 1, ..."""
    for i in ti.static(m.particles(geo.n)):
        for w in ti.static(range(2)):
            scan_walls(m, geo, y, i, w, visitor, ctx, env)
        visitor.after_walls(ctx, env, i)
        if ti.static(m.pairs):
            for j in ti.static(m.partners(i, geo.n)):
                visitor.pair(ctx, env, pair_key(m, geo, i, j), i, j, pair_separation(m, geo, y, i, j))


class Visitor:
    """Base of the scan's visitors: every callback does nothing; a visitor overrides the ones
    it needs (signatures as in the module docstring)."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        pass

    @staticmethod
    @ti.func
    def after_walls(ctx: ti.template(), env: ti.template(), i: ti.template()):
        pass

    @staticmethod
    @ti.func
    def pair(ctx: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        pass


# ---------------------------------------------------------------------------- overlap probe
class _OverlapOf(Visitor):
    """Visitor: δ of the one contact ``ctx.key`` (left at -1 if it is out of reach)."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        if key == ctx.key:
            ctx.overlap = env.radius[i] + radius_j - sep.norm()

    @staticmethod
    @ti.func
    def pair(ctx: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        if key == ctx.key:
            ctx.overlap = env.radius[i] + env.radius[j] - sep.norm()


@ti.func
def overlap_of(m: ti.template(), geo: ti.template(), y: ti.template(), key):
    """δ = r_i + r_j - |x_i - x_j| of the contact ``key`` at y (-1 if out of reach)."""
    probe = m.Overlap(key=key, overlap=-1.0)
    scan_contacts(m, geo, y, _OverlapOf, probe, geo)
    return probe.overlap


@ti.func
def wall_overlap_of(m: ti.template(), geo: ti.template(), y: ti.template(), i: ti.template(),
                    w: ti.template(), key):
    """δ of the wall contact ``key`` of particle i with wall w at y (-1 if out of reach)."""
    probe = m.Overlap(key=key, overlap=-1.0)
    scan_walls(m, geo, y, i, w, _OverlapOf, probe, geo)
    return probe.overlap
