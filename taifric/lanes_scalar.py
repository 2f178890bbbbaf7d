"""The scalar engine's rk4-event pieces, called by the lanes kernel for one replica of a group.

rk4-event in lanes (:mod:`taifric.lanes`, ARCHITECTURE.md "Replicas in lanes") takes the
frozen-flag RK4 step masked in every lane and hands a lane to the scalar engine only for
what branches per replica: the flag sync at the start of a chunk and a step in which a
contact begins or ends. Here that scalar work, on replica ``r``'s row of the EngineState
arrays (its state in ``a.y[r, S_STATE]``): the very functions of the register engine
(:func:`taifric.flags.sync_flags`, :func:`taifric.event_rk4.rk4_event`), so the lane
gets the scalar engine's bits, flags, collision counts and event log.

``flags_follow_overlaps`` says whether a replica's flags are the ones a lane derives
from its state: flag = δ > 0 for every candidate contact, no other contact flagged. Only
then may the lane take the next step masked (it keeps no flag array, only which of its
candidates touch).
"""
from typing import NamedTuple

import taichi as ti

from . import layout as Lo
from .event_rk4 import rk4_event
from .flags import Log, sync_flags
from .kernels import body_vectors, load_replica, store_replica
from .rhs import Replica
from .scan import Geometry, Visitor, scan_contacts

#: what ``scalar_lane`` does: the chunk-start flag sync, or one event-located step
SYNC, EVENT_STEP = 0, 1
#: columns of the lanes kernel's ``lane_out[r, :]``: what the scalar work hands back to the lane
#: (F, δmax, clean, flags follow δ), and how many steps of the chunk it took (OUT_TAKEN)
OUT_F, OUT_DEEP, OUT_CLEAN, OUT_FOLLOWS, OUT_TAKEN = range(5)
OUT_SIZE = 5


class Arrays(NamedTuple):
    """The EngineState arrays and numbers the scalar pieces read (made with ti.static in the kernel)."""

    y: object
    xi: object
    active: object
    params: object
    sched: object
    body: object
    tab_wall: object
    tab_cells: object
    tab_count: object
    tab_geom: object
    ist: object
    events: object
    out: object          # lane_out [R, OUT_SIZE]
    walls: object        # scan.wall_table(tab_geom)
    box_length: object
    cell_width: object
    dt: object
    tolerance: object


_Count = ti.types.struct(mismatch=ti.i32, flagged=ti.i32)


@ti.func
def _tally(ctx: ti.template(), touching, flag):
    """Count a candidate whose flag is not δ > 0 (touching), and a flagged candidate."""
    if touching != flag:
        ctx.mismatch += 1
    if flag != 0:
        ctx.flagged += 1


class _Follow(Visitor):
    """Visitor: count candidates whose flag is not δ > 0, and the flagged candidates."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        _tally(ctx, 1 if env.radius[i] + radius_j - sep.norm() > 0.0 else 0, env.rep.active[env.rep.r, key])

    @staticmethod
    @ti.func
    def pair(ctx: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        _tally(ctx, 1 if env.radius[i] + env.radius[j] - sep.norm() > 0.0 else 0, env.rep.active[env.rep.r, key])


class _FollowEnv(NamedTuple):
    rep: object
    radius: object


@ti.func
def flags_follow_overlaps(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template()):
    """1 if the replica's flags are δ > 0 at y for every candidate contact of the scan and no
    other contact is flagged, else 0 (keys of one step's candidates must not alias:
    lanes.windows_alias)."""
    count = _Count(mismatch=0, flagged=0)
    env = ti.static(_FollowEnv(rep, geo.radius))
    scan_contacts(m, geo, y, _Follow, count, env)
    total = 0
    for c in range(rep.active.shape[1]):
        if rep.active[rep.r, c] != 0:
            total += 1
    return 1 if count.mismatch == 0 and total == count.flagged else 0


@ti.func
def scalar_lane(m: ti.template(), a: ti.template(), r, what: ti.template(), stage, s, synced):
    """Replica r, by the scalar register engine (m: kernels.Model): ``SYNC`` the flags as a
    chunk starts at step s, or take step s (``EVENT_STEP``, from the state in a.y[r, S_STATE],
    written back there). Hands back in a.out[r, :]: F and δmax of the step, whether it ended
    clean (the engine's ``synced`` for the next step), and whether the flags then follow δ."""
    radius, mass, inertia = body_vectors(m, a.body)
    height = a.params[r, Lo.P_HEIGHT]
    offset = a.params[r, Lo.P_OFFSET]
    stiffness = a.params[r, Lo.P_K]
    damping = a.params[r, Lo.P_ETA]
    stiffness_t = a.params[r, Lo.P_KT]
    external_force = a.params[r, Lo.P_FORCE]
    wall_mass = a.params[r, Lo.P_WALL_MASS]
    spring = a.params[r, Lo.P_SPRING]
    geo = ti.static(Geometry(a.tab_wall, a.tab_cells, a.tab_count, a.tab_geom, a.box_length, a.cell_width,
                             height, offset, radius, a.walls, m.n))
    # no tangential history entries: the lanes serve normal forces only (lanes.unsupported)
    rep = ti.static(Replica(r, stiffness, damping, stiffness_t, external_force, wall_mass, spring, mass, inertia,
                            a.xi, a.active, 0, m.n))
    log = ti.static(Log(a.events, a.ist, r))
    y = load_replica(m, a.y, Lo.S_STATE, r, m.n)
    clean = True
    if ti.static(what == SYNC):
        sync_flags(m, geo, rep, log, y, s * a.dt, a.tolerance)
    else:
        F, _, deep, _, clean = rk4_event(m, geo, rep, log, y, a.dt, s * a.dt, a.sched[r, stage, Lo.SCH_V],
                                         a.sched[r, stage, Lo.SCH_ETA_T], a.tolerance, synced)
        store_replica(m, a.y, Lo.S_STATE, r, y, m.n)
        a.out[r, OUT_F] = F
        a.out[r, OUT_DEEP] = deep
        a.out[r, OUT_TAKEN] += 1.0
    follows = 0
    if clean:
        follows = flags_follow_overlaps(m, geo, rep, y)
    a.out[r, OUT_CLEAN] = 1.0 if clean else 0.0
    a.out[r, OUT_FOLLOWS] = ti.cast(follows, float)
