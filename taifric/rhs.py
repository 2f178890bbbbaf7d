"""The right-hand side dy/dt of one replica (paper eqs. 1-4 summed over its contacts, the drive).

``derivative(m, geo, rep, y, xi_src, xi_dst, v_now, eta_t_now)`` takes the state y (a local
vector in the layout of :mod:`taifric.layout`) and returns (dy/dt, F, N, deepest overlap,
elastic energy); ``derivative_into(m, geo, rep, y, dydt, ...)`` writes dy/dt into a vector of
the caller instead, over the entries in use only (the run-time-N RK4's form). F and N are the
resistance and the normal force on the upper wall (MODEL.md, Observables). With tangential
springs it writes dξ/dt of every contact into slot ``xi_dst`` of the history entries
``rep.hist`` (ξ itself is read from slot ``xi_src``), kept in local variables for the whole
call (:mod:`taifric.history`).

Which contacts act: δ > 0 at y, or, for rk4-event, the frozen contact flags.

``contact_tally(m, geo, rep, y)``: per particle, the contacts that act and Σ |f_n| over
them (the record columns ``contacts`` and ``contact_load``, for pictures): the same scan,
the same test of which contacts act, the same normal-force law.
"""
from typing import NamedTuple

import taichi as ti

from . import layout as Lo
from .contact import lever_arm, normal_force, slip_velocity, spring_energy, tangential_force
from .drives import wall_acceleration
from . import history
from .scan import Visitor, may_touch, scan_contacts

vec2 = ti.math.vec2


class Replica(NamedTuple):
    """One replica's numbers and arrays, as the kernel loaded them (read-only here)."""

    r: object            # replica index
    stiffness: object    # K
    damping: object      # η
    stiffness_t: object  # K_t
    external_force: object
    wall_mass: object
    spring: object
    mass: object         # local vector [N]
    inertia: object      # local vector [N]
    xi: object           # ndarray [R, NSLOT, C]: tangential displacement ξ and its rates (between calls)
    active: object       # ndarray [R, C]: contact flags
    hist: object         # local struct: the history entries of the call (taifric.history)
    n: object            # N: m.n compiled in, or the state's (run time; the same as Geometry.n)


class _Env(NamedTuple):
    rep: object
    y: object
    radius: object
    xi_src: object
    xi_dst: object
    damping_t: object
    wall_velocity: object
    dydt: object  # the rates the force visitor sums into (a caller's local vector; None: the tally)


@ti.func
def contact_force(m: ti.template(), normal, overlap, relative_velocity, radius_i, spin_i, radius_j, spin_j,
                  displacement, stiffness, damping, stiffness_t, damping_t):
    """Force on i from a contact with j (paper eqs. 1 and 3, MODEL.md signs).

    normal: unit vector from j to i; relative_velocity: v_j - v_i; displacement: ξ.
    Returns (force on i, slip rate u_t = dξ/dt, f_t, elastic energy of the contact).
    """
    f = normal_force(overlap, relative_velocity.dot(normal), stiffness, damping, m.clamp) * normal
    energy = spring_energy(overlap, stiffness)
    slip = 0.0
    ft = 0.0
    if ti.static(m.tangential):
        tangent = vec2(normal.y, -normal.x)
        slip = slip_velocity(relative_velocity, tangent, radius_i, spin_i, radius_j, spin_j)
        ft = tangential_force(displacement, slip, stiffness_t, damping_t)
        f += ft * tangent
        if ti.static(m.tangential_spring):
            energy += spring_energy(displacement, stiffness_t)
    return f, slip, ft, energy


@ti.func
def _touching(m: ti.template(), env: ti.template(), key, overlap):
    touching = overlap > 0.0
    if ti.static(m.event):
        touching = env.rep.active[env.rep.r, key] != 0
    return touching


@ti.func
def _may_act(m: ti.template(), sep, radius_sum):
    """Whether a candidate contact may act, before its square root: where δ > 0 decides, only
    within scan.may_touch's |s|² bound (a candidate out of reach costs no square root); under
    rk4-event's frozen flags every candidate (a flagged contact acts at any δ)."""
    may = True
    if ti.static(not m.event):
        may = may_touch(sep, radius_sum)
    return may


def tally_visitor(m):
    """Visitor: per particle, count the contacts that act and add |f_n| (contact.normal_force)."""

    class Tally(Visitor):
        @staticmethod
        @ti.func
        def wall(acc: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
            b = Lo.PARTICLE_STRIDE * i
            dist = sep.norm()
            overlap = env.radius[i] + radius_j - dist
            if _touching(m, env, key, overlap):
                relative = vec2(env.wall_velocity * w, 0.0) - vec2(env.y[b + Lo.PVX], env.y[b + Lo.PVY])
                fn = normal_force(overlap, relative.dot(sep / dist), env.rep.stiffness, env.rep.damping, m.clamp)
                acc.count[i] += 1.0
                acc.load[i] += ti.abs(fn)

        @staticmethod
        @ti.func
        def pair(acc: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
            b = Lo.PARTICLE_STRIDE * i
            bj = Lo.PARTICLE_STRIDE * j
            dist = sep.norm()
            overlap = env.radius[i] + env.radius[j] - dist
            if _touching(m, env, key, overlap):
                relative = vec2(env.y[bj + Lo.PVX], env.y[bj + Lo.PVY]) - vec2(env.y[b + Lo.PVX], env.y[b + Lo.PVY])
                fn = ti.abs(normal_force(overlap, relative.dot(sep / dist), env.rep.stiffness, env.rep.damping,
                                         m.clamp))
                acc.count[i] += 1.0
                acc.count[j] += 1.0
                acc.load[i] += fn
                acc.load[j] += fn

    return Tally


@ti.func
def contact_tally(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template()):
    """(contacts [N], Σ |f_n| [N]) of each particle at y: the record columns contacts, contact_load."""
    acc = m.Tally(count=m.particle_vector(0.0), load=m.particle_vector(0.0))
    wall_velocity = y[m.wb + Lo.WV]
    env = ti.static(_Env(rep, y, geo.radius, 0, 0, 0.0, wall_velocity, None))
    scan_contacts(m, geo, y, m.tally_visitor, acc, env)
    return acc.count, acc.load


def _visitor(m):
    """The force visitor of the contact scan (one per compiled model: it reads m's flags)."""

    class Forces:
        # the scan unrolls the first candidates of a wall for this visitor (scan.UNROLLED_CANDIDATES),
        # not under rk4-event or tangential springs: there it cost compile time, not saved run time
        unrolled = not (m.event or m.tangential_spring)

        @staticmethod
        @ti.func
        def wall(acc: ti.template(), env: ti.template(), key, i: ti.template(), w: ti.template(), sep, radius_j):
            b = Lo.PARTICLE_STRIDE * i
            radius_i = env.radius[i]
            if _may_act(m, sep, radius_i + radius_j):
                dist = sep.norm()
                overlap = radius_i + radius_j - dist
                if _touching(m, env, key, overlap):
                    vel_i = vec2(env.y[b + Lo.PVX], env.y[b + Lo.PVY])
                    spin_i = 0.0
                    if ti.static(m.rotation):
                        spin_i = env.y[b + Lo.POM]
                    entry = -1
                    xi = 0.0
                    if ti.static(m.tangential_spring):
                        entry = history.wall_entry(m, env.rep, i, w, key)
                        xi = history.wall_get(env.rep, entry, env.xi_src)
                    f, slip, ft, energy = contact_force(
                        m, sep / dist, overlap, vec2(env.wall_velocity * w, 0.0) - vel_i, radius_i, spin_i,
                        radius_j, 0.0, xi, env.rep.stiffness, env.rep.damping, env.rep.stiffness_t, env.damping_t)
                    acc.elastic += energy
                    acc.deepest = ti.max(acc.deepest, overlap)
                    if ti.static(m.tangential_spring):
                        history.wall_put(env.rep, entry, env.xi_dst, slip)
                    if ti.static(m.tangential and m.rotation):
                        acc.torque += lever_arm(radius_i, overlap, m.contact_lever) * ft
                    acc.force += f
                    if ti.static(w == 1):
                        acc.resistance += f.x
                        acc.normal -= f.y

        @staticmethod
        @ti.func
        def after_walls(acc: ti.template(), env: ti.template(), i: ti.template()):
            b = Lo.PARTICLE_STRIDE * i
            env.dydt[b + Lo.PVX] += acc.force.x
            env.dydt[b + Lo.PVY] += acc.force.y
            env.dydt[b + Lo.POM] += acc.torque
            acc.force = vec2(0.0, 0.0)
            acc.torque = 0.0

        @staticmethod
        @ti.func
        def pair(acc: ti.template(), env: ti.template(), key, i: ti.template(), j: ti.template(), sep):
            b = Lo.PARTICLE_STRIDE * i
            bj = Lo.PARTICLE_STRIDE * j
            radius_i = env.radius[i]
            radius_j = env.radius[j]
            if _may_act(m, sep, radius_i + radius_j):
                dist = sep.norm()
                overlap = radius_i + radius_j - dist
                if _touching(m, env, key, overlap):
                    spin_i = 0.0
                    spin_j = 0.0
                    if ti.static(m.rotation):
                        spin_i = env.y[b + Lo.POM]
                        spin_j = env.y[bj + Lo.POM]
                    vel_i = vec2(env.y[b + Lo.PVX], env.y[b + Lo.PVY])
                    vel_j = vec2(env.y[bj + Lo.PVX], env.y[bj + Lo.PVY])
                    xi = 0.0
                    if ti.static(m.tangential_spring):
                        xi = env.rep.hist.val[env.xi_src, history.pair_entry(m, env.rep, i, j)]
                    f, slip, ft, energy = contact_force(
                        m, sep / dist, overlap, vel_j - vel_i, radius_i, spin_i, radius_j, spin_j, xi,
                        env.rep.stiffness, env.rep.damping, env.rep.stiffness_t, env.damping_t)
                    acc.elastic += energy
                    acc.deepest = ti.max(acc.deepest, overlap)
                    if ti.static(m.tangential_spring):
                        env.rep.hist.val[env.xi_dst, history.pair_entry(m, env.rep, i, j)] = slip
                    if ti.static(m.tangential and m.rotation):
                        env.dydt[b + Lo.POM] += lever_arm(radius_i, overlap, m.contact_lever) * ft
                        env.dydt[bj + Lo.POM] += lever_arm(radius_j, overlap, m.contact_lever) * ft
                    env.dydt[b + Lo.PVX] += f.x
                    env.dydt[b + Lo.PVY] += f.y
                    env.dydt[bj + Lo.PVX] -= f.x
                    env.dydt[bj + Lo.PVY] -= f.y

    return Forces


@ti.func
def derivative(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(), xi_src: ti.template(),
               xi_dst: ti.template(), v_now, eta_t_now):
    """dy/dt at y (and dξ/dt into slot xi_dst of rep.hist, ξ read from slot xi_src: layout's slot
    numbers, compile time); returns (dy/dt, F, N, δmax, E_el): :func:`derivative_into` a fresh
    vector (its padding, with N a run-time number, zero)."""
    dydt = m.state_vector(0.0)
    F, N, deep, elastic = derivative_into(m, geo, rep, y, dydt, xi_src, xi_dst, v_now, eta_t_now)
    return dydt, F, N, deep, elastic


@ti.func
def derivative_into(m: ti.template(), geo: ti.template(), rep: ti.template(), y: ti.template(),
                    dydt: ti.template(), xi_src: ti.template(), xi_dst: ti.template(), v_now, eta_t_now):
    """dy/dt at y written into the caller's vector dydt (dydt must not be y), every entry in use:
    the 6 components of each of the state's particles and the wall block; with N a run-time
    number the padding after the state's particles is left as it was (no stage of a step
    clears or copies the whole padded vector). dξ/dt into slot xi_dst of rep.hist, ξ read from
    slot xi_src. Returns (F, N, δmax, E_el). The force components start at 0.0 and sum the
    contacts in the scan's order, as a cleared vector would."""
    acc = m.ForceSum(force=vec2(0.0, 0.0), torque=0.0, resistance=0.0, normal=0.0, deepest=0.0, elastic=0.0)
    wall_velocity = y[m.wb + Lo.WV]
    for i in ti.static(m.particles(geo.n)):
        b = Lo.PARTICLE_STRIDE * i
        dydt[b + Lo.PX] = y[b + Lo.PVX]
        dydt[b + Lo.PY] = y[b + Lo.PVY]
        if ti.static(m.rotation):
            dydt[b + Lo.PTH] = y[b + Lo.POM]
        else:
            dydt[b + Lo.PTH] = 0.0
        for c in ti.static((Lo.PVX, Lo.PVY, Lo.POM)):  # the force sums
            dydt[b + c] = 0.0
    if ti.static(m.tangential_spring):
        history.clear(m, rep, xi_dst)
    env = ti.static(_Env(rep, y, geo.radius, xi_src, xi_dst, eta_t_now, wall_velocity, dydt))
    scan_contacts(m, geo, y, m.force_visitor, acc, env)
    for i in ti.static(m.particles(geo.n)):
        b = Lo.PARTICLE_STRIDE * i
        dydt[b + Lo.PVX] = dydt[b + Lo.PVX] / rep.mass[i]
        dydt[b + Lo.PVY] = dydt[b + Lo.PVY] / rep.mass[i]
        if ti.static(m.rotation):
            dydt[b + Lo.POM] = dydt[b + Lo.POM] / rep.inertia[i]
        else:
            dydt[b + Lo.POM] = 0.0
    dydt[m.wb + Lo.WX] = wall_velocity
    dydt[m.wb + Lo.WV] = wall_acceleration(m.drive, acc.resistance, rep.external_force, rep.wall_mass,
                                           rep.spring, y[m.wb + Lo.WP], y[m.wb + Lo.WX])
    dydt[m.wb + Lo.WP] = v_now
    dydt[m.wb + Lo.WIF] = acc.resistance
    dydt[m.wb + Lo.WIN] = acc.normal
    return acc.resistance, acc.normal, acc.deepest, acc.elastic
