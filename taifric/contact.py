"""Contact laws: normal spring-dashpot (paper eq. 1) and tangential spring-dashpot (eqs. 2-4).

Conventions (docs/MODEL.md): for bodies i and j in contact, ``normal`` is the unit vector
from j to i, ``overlap`` δ = r_i + r_j - |x_i - x_j| > 0, ``tangent`` t = (n_y, -n_x),
ω counter-clockwise positive. Every function returns the force on body i; body j gets
the opposite. Units: lengths in wall radii·2 (the semicircle period is 1), time in the
paper's units, masses with m = 4 r1^2.
"""
import taichi as ti

#: Paper values (sec. 2).
NORMAL_STIFFNESS = 0.42e4
NORMAL_DAMPING = 83.9


@ti.func
def normal_force(overlap, approach_speed, stiffness, damping, clamp: ti.template()):
    """Magnitude along n of the normal force on i: K δ + η (v_j - v_i)·n  (eq. 1, sign fixed).

    approach_speed = (v_j - v_i)·n, positive while the bodies approach. With
    ``clamp`` the force is max(0, ·): a linear dashpot otherwise pulls slightly as the
    bodies separate (the paper does not clamp).
    """
    f = stiffness * overlap + damping * approach_speed
    if ti.static(clamp):
        f = ti.max(f, 0.0)
    return f


@ti.func
def slip_velocity(relative_velocity, tangent, radius_i, spin_i, radius_j, spin_j):
    """u_t = (v_j - v_i)·t - r_i ω_i - r_j ω_j: slip of j's surface against i's (eq. 3).

    relative_velocity = v_j - v_i. For a wall semicircle ω_j = 0.
    """
    return relative_velocity.dot(tangent) - radius_i * spin_i - radius_j * spin_j


@ti.func
def tangential_force(displacement, slip, stiffness_t, damping_t):
    """f_t = K_t ξ + η_t u_t along t on i (eq. 3); ξ = ∫ u_t dt since the contact began."""
    return stiffness_t * displacement + damping_t * slip


@ti.func
def lever_arm(radius, overlap, contact_point: ti.template()):
    """Lever arm of the tangential force: r_i (paper), or r_i - δ/2 (LAMMPS) when ``contact_point``."""
    arm = radius
    if ti.static(contact_point):
        arm = radius - 0.5 * overlap
    return arm


@ti.func
def spring_energy(overlap, stiffness):
    """Elastic energy K δ^2 / 2 stored in a contact (normal or tangential)."""
    return 0.5 * stiffness * overlap * overlap


@ti.func
def contact_force(normal, overlap, relative_velocity, radius_i, spin_i, radius_j, spin_j,
                  displacement, stiffness, damping, stiffness_t, damping_t,
                  clamp: ti.template(), tangential: ti.template()):
    """Force on i from one contact with j: eq. 1 along n plus, with ``tangential``, eq. 3 along t.

    normal: unit vector n from j to i; relative_velocity: v_j - v_i; displacement: ξ.
    Returns (force vector on i, slip rate u_t = dξ/dt, f_t). Used by the many-disc engine
    (taifric.layer); it composes the laws above exactly as ``kernels.contact_force`` does.
    """
    f = normal_force(overlap, relative_velocity.dot(normal), stiffness, damping, clamp) * normal
    slip = 0.0
    ft = 0.0
    if ti.static(tangential):
        tangent = ti.math.vec2(normal.y, -normal.x)
        slip = slip_velocity(relative_velocity, tangent, radius_i, spin_i, radius_j, spin_j)
        ft = tangential_force(displacement, slip, stiffness_t, damping_t)
        f += ft * tangent
    return f, slip, ft
