"""Event-located RK4: RK4 over a step split exactly where a contact begins or ends.

Sub-step: freeze the contact flags and take RK4 to the end of the step. If some δ changed
sign against its flag, bracket the earliest crossing [ta, tb] and shrink it by the
Illinois method, each trial an RK4 step from the sub-step start; accept the state at tb
(just past the crossing), flip that contact's flag (ξ = 0), and go on with the rest of the
step (at most ``integrators.MAX_SUBSTEPS`` sub-steps). Written as one loop around a single
``steppers.rk4`` call, a state machine:

    scan      RK4 over `trial` done: find the earliest crossing (or accept: no event)
    search    Illinois iterations on δ(trial) of that contact, until |δ| < tolerance
    finalize  the bracket is at round-off but tb is not past the root: one last RK4 to tb
"""
from typing import NamedTuple

import taichi as ti

from . import layout as Lo
from .flags import record_event, set_flag, sync_flags
from .integrators import MAX_SUBSTEPS
from .scan import Visitor, overlap_of, pair_separation, scan_contacts, wall_keys, wall_overlap_of
from .steppers import assign_state, copy_xi, rk4, workspace


class _CrossingEnv(NamedTuple):
    m: object
    geo: object
    rep: object
    start: object   # the state at the sub-step start
    radius: object


class _Crossing(Visitor):
    """Visitor over the end state: the contact whose δ changed sign first (linear estimate)."""

    @staticmethod
    @ti.func
    def wall(best: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
        end = env.radius[i] + radius_j - sep.norm()
        if (1 if end > 0.0 else 0) != env.rep.active[env.rep.r, key]:
            start = wall_overlap_of(env.m, env.geo, env.start, i, w, key)
            _consider(best, key, start, end)

    @staticmethod
    @ti.func
    def pair(best: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
        end = env.radius[i] + env.radius[j] - sep.norm()
        if (1 if end > 0.0 else 0) != env.rep.active[env.rep.r, key]:
            start = env.radius[i] + env.radius[j] - pair_separation(env.m, env.geo, env.start, i, j).norm()
            _consider(best, key, start, end)


@ti.func
def _consider(best: ti.template(), key, start, end):
    frac = start / (start - end) if start != end else 0.0
    if frac < best.frac:
        best.frac = frac
        best.key = key
        best.start = start
        best.end = end


@ti.func
def earliest_crossing(m: ti.template(), geo: ti.template(), rep: ti.template(), start: ti.template(),
                      end: ti.template()):
    """Contact whose δ changed sign against its flag between start and end, first by a linear
    estimate: (key or -1, δ at the start, δ at the end). A flagged contact cannot leave the
    candidate list unseen: the lookup reach has a margin, so a contact ends before it leaves."""
    best = m.Crossing(key=-1, frac=2.0, start=0.0, end=0.0)
    env = ti.static(_CrossingEnv(m, geo, rep, start, geo.radius))
    scan_contacts(m, geo, end, _Crossing, best, env)
    return best.key, best.start, best.end


@ti.func
def rk4_event(m: ti.template(), geo: ti.template(), rep: ti.template(), log: ti.template(), y: ti.template(),
              h, t, v_now, eta_t_now, tolerance, synced):
    """Advance y (in place) over h with event location. ``synced``: the flags already match δ
    at the start (the previous step ended on a clean scan). Returns (F, N, δmax, E_el at the
    start, whether the end state is clean). RK4's vectors made here (the lanes' scalar steps:
    N compiled in, where they are registers); the kernel's step loop calls
    :func:`rk4_event_with` with vectors made once per call."""
    work = ti.static(workspace(m))
    return rk4_event_with(m, geo, rep, log, y, work, h, t, v_now, eta_t_now, tolerance, synced)


@ti.func
def rk4_event_with(m: ti.template(), geo: ti.template(), rep: ti.template(), log: ti.template(), y: ti.template(),
                   work: ti.template(), h, t, v_now, eta_t_now, tolerance, synced):
    """:func:`rk4_event` with the caller's steppers.Work vectors (each trial's end state goes to
    work.end)."""
    first_pair = wall_keys(m, geo)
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
            sync_flags(m, geo, rep, log, y, t + elapsed, tolerance)
            need_sync = False
        F1, N1, d1, e1 = rk4(m, geo, rep, y, work.end, work, trial, v_now, eta_t_now)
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
            key, ga, gb = earliest_crossing(m, geo, rep, y, work.end)
            if key < 0 or sub >= MAX_SUBSTEPS - 1:
                accept = True
                clean = key < 0
            elif (1 if ga > 0.0 else 0) != rep.active[rep.r, key]:
                # δ was already across 0 (inside the tolerance band) at the sub-step start:
                # flip the flag there and redo the sub-step
                set_flag(m, rep, key, 1 - rep.active[rep.r, key], first_pair)
                if key >= first_pair:
                    record_event(log, t + elapsed, key - first_pair, 2 * rep.active[rep.r, key] - 1)
                sub += 1
            else:
                searching = True
                new_flag = 1 - rep.active[rep.r, key]
                ta = 0.0
                tb = trial
                side = 0
                iterations = 0
                if ti.abs(gb) < tolerance:
                    accept = True
                    toggle = True
        else:
            iterations += 1
            gm = overlap_of(m, geo, work.end, key)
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
            assign_state(m, geo.n, y, work.end)
            copy_xi(m, rep, Lo.S_STATE, Lo.S_END)
            if toggle:
                set_flag(m, rep, key, new_flag, first_pair)
                if key >= first_pair:
                    record_event(log, t + elapsed + trial, key - first_pair, 2 * new_flag - 1)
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
