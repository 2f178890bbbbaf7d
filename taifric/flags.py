"""Contact flags: which contacts are on, kept in step with δ; the collision log.

A flag per contact key (``active[r, key]``, keys in :mod:`taifric.scan`) says whether the
contact acts. rk4-event freezes them over a sub-step; the tangential history ξ of a
contact restarts at 0 when its flag changes; pair contacts that begin or end are logged
(time, pair, +1 begin / -1 end). Both are visitors of the one contact scan.
"""
from typing import NamedTuple

import taichi as ti

from . import history
from . import layout as Lo
from .scan import Visitor, scan_contacts, wall_keys


class Log(NamedTuple):
    """Where collision events go: events[r, e, (t, pair, sign)], counters in ist[r, :]."""

    events: object
    ist: object
    r: object


@ti.func
def record_event(log: ti.template(), t, pair, sign):
    """Append (t, pair, sign) to the replica's event buffer (counted even when it is full)."""
    e = log.ist[log.r, Lo.I_EVENTS]
    if e < log.events.shape[1]:
        log.events[log.r, e, 0] = t
        log.events[log.r, e, 1] = pair
        log.events[log.r, e, 2] = sign
    log.ist[log.r, Lo.I_EVENTS] = e + 1
    log.ist[log.r, Lo.I_EVENTS_TOTAL] += 1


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
def set_flag(m: ti.template(), rep: ti.template(), key, flag, first_pair):
    """Flag ``key`` to ``flag``; a contact that begins or ends restarts its history ξ at 0
    (tangential springs: without them ξ is never read). first_pair: the first pair key."""
    rep.active[rep.r, key] = flag
    if ti.static(m.tangential_spring):
        history.reset(m, rep, key, first_pair)


class _SyncEnv(NamedTuple):
    m: object
    rep: object
    log: object
    radius: object
    t: object
    band: object
    first_pair: object


class _Sync(Visitor):
    """Visitor: each flag to δ > 0 (kept within the band); pairs that change are logged."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        flag = env.rep.active[env.rep.r, key]
        now = flag_for(env.radius[i] + radius_j - sep.norm(), flag, env.band)
        if now != flag:
            set_flag(env.m, env.rep, key, now, env.first_pair)

    @staticmethod
    @ti.func
    def pair(ctx: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        flag = env.rep.active[env.rep.r, key]
        now = flag_for(env.radius[i] + env.radius[j] - sep.norm(), flag, env.band)
        if now != flag:
            set_flag(env.m, env.rep, key, now, env.first_pair)
            record_event(env.log, env.t, key - env.first_pair, 2 * now - 1)


@ti.func
def sync_flags(m: ti.template(), geo: ti.template(), rep: ti.template(), log: ti.template(), y: ti.template(),
               t, band):
    """Set each contact flag to δ > 0 at y (flags with |δ| <= band are kept: rk4-event accepts a
    located event on either side of δ = 0 within its tolerance); ξ = 0 where a flag changes."""
    unused = 0
    env = ti.static(_SyncEnv(m, rep, log, geo.radius, t, band, wall_keys(m, geo)))
    scan_contacts(m, geo, y, _Sync, unused, env)


class _Init(Visitor):
    """Visitor: flag every contact with δ > 0 (the start of a run)."""

    @staticmethod
    @ti.func
    def wall(ctx: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        if env.radius[i] + radius_j - sep.norm() > 0.0:
            env.rep.active[env.rep.r, key] = 1

    @staticmethod
    @ti.func
    def pair(ctx: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        if env.radius[i] + env.radius[j] - sep.norm() > 0.0:
            env.rep.active[env.rep.r, key] = 1


@ti.func
def init_flags(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template()):
    """All flags from δ > 0 at y (every other flag cleared)."""
    for c in range(rep.active.shape[1]):
        rep.active[rep.r, c] = 0
    unused = 0
    env = ti.static(_SyncEnv(m, rep, None, geo.radius, 0.0, 0.0, 0))
    scan_contacts(m, geo, y, _Init, unused, env)
