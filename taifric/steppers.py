"""One step of the fixed-step integrators, written against one right-hand side.

``rk4(m, geo, rep, y, out, work, h, v, eta_t)`` (the end state into out; ``work`` the
:class:`Work` vectors of the replica, from :func:`workspace`) and ``verlet(m, geo, rep, y,
dydt, work, h, v, eta_t)`` take the state y as a local vector (registers) and call the right-hand
side of :mod:`taifric.rhs`;
the event-located RK4 is :mod:`taifric.event_rk4`. Names, defaults and the dt policy are
in :mod:`taifric.integrators`.

The tangential history ξ (tangential springs only) is integrated alongside, in the slots
of the local history entries ``rep.hist`` (:mod:`taifric.history`): S_STATE holds ξ, S_TMP a
stage's ξ, S_K1..S_K4 the rates, S_END the end of an RK4 step.
"""
from typing import NamedTuple

import taichi as ti

from . import history
from . import layout as Lo
from .rhs import derivative, derivative_into


@ti.func
def combine_xi(m: ti.template(), rep: ti.template(), dst: ti.template(), base: ti.template(), coeff,
               k: ti.template()):
    """ξ[dst] = ξ[base] + coeff ξ[k] (tangential springs only)."""
    if ti.static(m.tangential_spring):
        history.combine(m, rep, dst, base, coeff, k)


@ti.func
def copy_xi(m: ti.template(), rep: ti.template(), dst: ti.template(), src: ti.template()):
    if ti.static(m.tangential_spring):
        history.copy(m, rep, dst, src)


class Work(NamedTuple):
    """RK4's state vectors, made once per replica and call (:func:`workspace`) and reused by
    every step: with N a run-time number a vector made inside the step would be cleared (or
    copied) whole, padding and all, at every step."""

    stage: object     # the state of stages 2-4 (run-time N); Verlet's half-step velocities
    rates: object     # dy/dt of stages 2-4 (run-time N)
    weighted: object  # k1 + 2 k2 + 2 k3 + k4, summed left to right (run-time N)
    end: object       # the state at the end of a trial step (rk4_event)


@ti.func
def workspace(m: ti.template()):
    """A :class:`Work` of fresh state vectors (hold it with ``ti.static``: references, not copies)."""
    stage = m.state_vector(0.0)
    rates = m.state_vector(0.0)
    weighted = m.state_vector(0.0)
    end = m.state_vector(0.0)
    return ti.static(Work(stage, rates, weighted, end))  # (static: a plain NamedTuple of the four)


@ti.func
def scaled_into(m: ti.template(), n: ti.template(), out: ti.template(), x: ti.template(), a, z: ti.template()):
    """out = x + a z, in place, entry by entry over the n particles in use and the wall block (N a
    run-time number: the padding of the local vectors is neither cleared nor copied; out may be
    x or z)."""
    for i in ti.static(m.particles(n)):
        for c in ti.static(range(Lo.PARTICLE_STRIDE)):
            q = Lo.PARTICLE_STRIDE * i + c
            out[q] = x[q] + a * z[q]
    for c in ti.static(range(Lo.WALL_BLOCK)):
        out[m.wb + c] = x[m.wb + c] + a * z[m.wb + c]


@ti.func
def assign_state(m: ti.template(), n: ti.template(), out: ti.template(), x: ti.template()):
    """out = x: N compiled in, the whole vector; N a run-time number, the entries in use."""
    if ti.static(m.runtime):
        for i in ti.static(m.particles(n)):
            for c in ti.static(range(Lo.PARTICLE_STRIDE)):
                out[Lo.PARTICLE_STRIDE * i + c] = x[Lo.PARTICLE_STRIDE * i + c]
        for c in ti.static(range(Lo.WALL_BLOCK)):
            out[m.wb + c] = x[m.wb + c]
    else:
        out = x


@ti.func
def rk4_tableau(stages: ti.template(), env: ti.template(), y: ti.template(), h, v_now, eta_t_now):
    """Classic RK4 in whole vectors: y + h/6 (k1 + 2 k2 + 2 k3 + k4), the k's taken at y, y + h/2 k1,
    y + h/2 k2, y + h k3 and summed left to right. One tableau for the scalar engine (N compiled in:
    ``y`` a state vector) and the lanes (:mod:`taifric.lanes`: ``y`` a W-wide state block), each
    giving its right-hand side as ``stages``:

    - ``stages.derivative(env, stage, state, v_now, eta_t_now)`` → (k, F, N, δmax, E_el) at stage
      ``stage`` (0-3, compile time);
    - ``stages.staged(env, stage, coeff)`` once the next stage's state y + coeff k_stage is formed
      (the tangential history ξ follows it);
    - ``stages.finish(env, sixth)`` before the end state is formed (ξ's end).

    Returns (end state, F, N at y, δmax over the stages, E_el at y). The four stages are unrolled
    (measured: 15 % faster than a loop around one inlined right-hand side)."""
    k, F, N, deep_s, el = stages.derivative(env, 0, y, v_now, eta_t_now)
    deep = ti.max(0.0, deep_s)
    weighted = k  # k1 + 2 k2 + 2 k3 + k4, summed left to right
    stage_state = y + (0.5 * h) * k
    stages.staged(env, 0, 0.5 * h)
    for stage in ti.static(range(1, 4)):
        k, _, _, deep_s, _ = stages.derivative(env, stage, stage_state, v_now, eta_t_now)
        if ti.static(stage < 3):
            weighted = weighted + 2.0 * k
        else:
            weighted = weighted + k
        deep = ti.max(deep, deep_s)
        if ti.static(stage < 3):
            coeff = ti.static(0.5 if stage < 2 else 1.0) * h
            stage_state = y + coeff * k
            stages.staged(env, stage, coeff)
    sixth = h / 6.0
    stages.finish(env, sixth)
    return y + sixth * weighted, F, N, deep, el


class _StageEnv(NamedTuple):
    m: object
    geo: object
    rep: object


class _Stages:
    """The scalar engine's stages for :func:`rk4_tableau`: :func:`taifric.rhs.derivative` reading ξ
    from S_STATE (stage 1) or S_TMP and writing its rate to S_K1 + stage."""

    @staticmethod
    @ti.func
    def derivative(env: ti.template(), stage: ti.template(), state: ti.template(), v_now, eta_t_now):
        src = ti.static(Lo.S_STATE if stage == 0 else Lo.S_TMP)
        return derivative(env.m, env.geo, env.rep, state, src, ti.static(Lo.S_K1 + stage), v_now, eta_t_now)

    @staticmethod
    @ti.func
    def staged(env: ti.template(), stage: ti.template(), coeff):
        combine_xi(env.m, env.rep, Lo.S_TMP, Lo.S_STATE, coeff, ti.static(Lo.S_K1 + stage))

    @staticmethod
    @ti.func
    def finish(env: ti.template(), sixth):
        if ti.static(env.m.tangential_spring):
            history.rk4_end(env.m, env.rep, sixth)


@ti.func
def rk4(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), out: ti.template(),
        work: ti.template(), h, v_now, eta_t_now):
    """Classic RK4 from y (ξ in S_STATE) over h into out (out may be y); ξ at the end goes to S_END.

    Returns (F, N at the start, δmax over the stages, E_el at the start). N compiled in:
    :func:`rk4_tableau`'s whole-vector expressions (scalarised; ``work`` unused); N a run-time number:
    :func:`_rk4_in_place`, the same operations over the entries in use. (The element-wise form
    with N compiled in lost one stage's term under Taichi's full IR passes, measured, hence the
    two forms.)
    """
    F = 0.0
    N = 0.0
    deep = 0.0
    el = 0.0
    if ti.static(m.runtime):
        F, N, deep, el = _rk4_in_place(m, geo, rep, y, out, work, h, v_now, eta_t_now)
    else:
        out, F, N, deep, el = rk4_tableau(_Stages, ti.static(_StageEnv(m, geo, rep)), y, h, v_now, eta_t_now)
    return F, N, deep, el


@ti.func
def _rk4_in_place(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), out: ti.template(),
                  work: ti.template(), h, v_now, eta_t_now):
    """RK4 with N a run-time number: every vector of ``work`` written in place over the entries in
    use (``derivative_into``, ``scaled_into``), nothing cleared or copied whole. The operations of
    the compiled-in form, in its order (k1 is written straight into the weighted sum, stage 1
    reads y itself, and 1.0 k4 is k4 exactly), so the same bits."""
    F, N, deep_s, el = derivative_into(m, geo, rep, y, work.weighted, Lo.S_STATE, Lo.S_K1, v_now, eta_t_now)
    deep = ti.max(0.0, deep_s)
    scaled_into(m, geo.n, work.stage, y, 0.5 * h, work.weighted)
    combine_xi(m, rep, Lo.S_TMP, Lo.S_STATE, 0.5 * h, Lo.S_K1)
    for stage in ti.static(range(1, 4)):
        _, _, deep_s, _ = derivative_into(m, geo, rep, work.stage, work.rates, Lo.S_TMP, Lo.S_K1 + stage, v_now,
                                          eta_t_now)
        scaled_into(m, geo.n, work.weighted, work.weighted, ti.static(1.0 if stage == 3 else 2.0), work.rates)
        deep = ti.max(deep, deep_s)
        if ti.static(stage < 3):
            coeff = ti.static(0.5 if stage < 2 else 1.0) * h
            scaled_into(m, geo.n, work.stage, y, coeff, work.rates)
            combine_xi(m, rep, Lo.S_TMP, Lo.S_STATE, coeff, Lo.S_K1 + stage)
    sixth = h / 6.0
    if ti.static(m.tangential_spring):
        history.rk4_end(m, rep, sixth)
    scaled_into(m, geo.n, out, y, sixth, work.weighted)
    return F, N, deep, el


@ti.func
def verlet(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), dydt: ti.template(),
           work: ti.template(), h, v_now, eta_t_now):
    """Velocity Verlet over h, in place: y and dydt (dy/dt at y, kept between steps) advance.

    Positions (x, y, θ, X) advance with the half-step velocities (kept in ``work.stage``); forces
    are taken at the new positions with the predicted velocity v + h a; ξ advances by h u_t;
    ∫F dt and ∫N dt by the trapezoid rule. Entry by entry over the particles in use, so with N a
    run-time number no step copies or clears a padded vector: the new dy/dt is written over the
    old one, whose F and N the trapezoid has read first. Returns (F, N, δmax, E_el): F, N at the
    start, δ, E at the end.
    """
    F = dydt[m.wb + Lo.WIF]
    N = dydt[m.wb + Lo.WIN]
    for i in ti.static(m.particles(geo.n)):
        b = Lo.PARTICLE_STRIDE * i
        for c in ti.static([(Lo.PX, Lo.PVX), (Lo.PY, Lo.PVY), (Lo.PTH, Lo.POM)]):
            work.stage[b + c[1]] = y[b + c[1]] + 0.5 * h * dydt[b + c[1]]
            y[b + c[0]] = y[b + c[0]] + h * work.stage[b + c[1]]
            y[b + c[1]] = work.stage[b + c[1]] + 0.5 * h * dydt[b + c[1]]
    half_wall = y[m.wb + Lo.WV] + 0.5 * h * dydt[m.wb + Lo.WV]
    y[m.wb + Lo.WX] = y[m.wb + Lo.WX] + h * half_wall
    y[m.wb + Lo.WV] = half_wall + 0.5 * h * dydt[m.wb + Lo.WV]
    y[m.wb + Lo.WP] = y[m.wb + Lo.WP] + h * v_now
    combine_xi(m, rep, Lo.S_TMP, Lo.S_STATE, h, Lo.S_K1)
    _, _, deep, el = derivative_into(m, geo, rep, y, dydt, Lo.S_TMP, Lo.S_K2, v_now, eta_t_now)
    for i in ti.static(m.particles(geo.n)):
        b = Lo.PARTICLE_STRIDE * i
        for c in ti.static([Lo.PVX, Lo.PVY, Lo.POM]):
            y[b + c] = work.stage[b + c] + 0.5 * h * dydt[b + c]
    y[m.wb + Lo.WV] = half_wall + 0.5 * h * dydt[m.wb + Lo.WV]
    y[m.wb + Lo.WIF] = y[m.wb + Lo.WIF] + 0.5 * h * (F + dydt[m.wb + Lo.WIF])
    y[m.wb + Lo.WIN] = y[m.wb + Lo.WIN] + 0.5 * h * (N + dydt[m.wb + Lo.WIN])
    copy_xi(m, rep, Lo.S_STATE, Lo.S_TMP)
    copy_xi(m, rep, Lo.S_K1, Lo.S_K2)
    return F, N, deep, el
