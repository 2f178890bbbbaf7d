"""White noise on the particle velocities (MODEL.md, Noise) and the temperature it gives.

The noise is drag-free (it favours no frame): every particle and component gets

    dv = (F/m) dt + σ dW,        dω = (τ/I) dt + σ_ω dW   (rotation on; σ_ω = σ / r1 unless set)

with σ in velocity units per √time (so a free particle has Var v(t) = σ² t). The kernels
add it as an impulse after each full step of the deterministic integrator (Lie splitting):

    y_{n+1} = Φ_dt(y_n),   then   v_{n+1} += σ √dt ξ_n,   ω_{n+1} += σ_ω √dt ξ'_n,

ξ independent standard normals. For every integrator this is weak order 1 and strong order
1/2 in dt (the noise is additive, so the Euler–Maruyama increment is exact for a free
particle: Var v(n dt) = σ² n dt with no discretisation error). Integrator by integrator:

- rk4-event, rk4: the kick comes between steps; positions do not move, so the contact
  flags stay valid (rk4-event's "synced" scan still holds).
- verlet: its stored derivative dy/dt (slot S_K1, forces at the predicted velocity) would
  belong to the un-kicked velocity (damping forces depend on velocity); the kernel
  re-evaluates it at the kicked state (one more force evaluation per step, only in a
  replica with σ > 0), so the next half-kick uses forces at the actual state and chunk
  boundaries still change nothing.

Random numbers come from a counter-based generator: a replica's 64-bit key is a hash of its
scene's (seed, stream) (:func:`stream_key`, computed here in Python), and draw c of
particle i at step s is u = uniform(mix64(key ⊕ mix64(counter))), counter = 4 (s N + i) + c,
mix64 the splitmix64 finaliser. Nothing depends on the thread count, on the chunking of a
run, on resume or on the replica's place in the ensemble: a replica draws the same bits
alone or among others. Two uniforms make two normals by Box–Muller (draws 0, 1 → ξ_x, ξ_y;
draws 2, 3 → ξ_ω). Two scenes with the same (seed, stream) get the same noise (common
random numbers, e.g. a sweep over h); :func:`taifric.scene.replicate` gives streams 0..R-1.

The kinetic temperature measured in each averaging window (:func:`accumulate_kinetic`, the
Result's ``stage_temperature``) is k T = (1 / 2N) Σ_i m (⟨v_x,i²⟩ − V_i² + ⟨v_y,i²⟩): the
velocity variance about each particle's mean drift V_i, per translational degree of
freedom, in the paper's energy units (K δ length). A noise-free run has a nonzero value
too (the deterministic motion over the bumps): compare noisy runs with it.
"""

import math

import taichi as ti

from . import layout as Lo

MASK64 = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15
MIX_A = 0xBF58476D1CE4E5B9
MIX_B = 0x94D049BB133111EB
#: uniform draws per particle and step (ξ_x, ξ_y from one Box–Muller pair, ξ_ω from the next)
DRAWS_PER_PARTICLE = 4
TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------- Python reference
def mix64(z: int) -> int:
    """splitmix64's finaliser (a bijection of 64-bit integers), in Python."""
    z &= MASK64
    z = ((z ^ (z >> 30)) * MIX_A) & MASK64
    z = ((z ^ (z >> 27)) * MIX_B) & MASK64
    return z ^ (z >> 31)


def stream_key(seed: int, stream: int) -> int:
    """The 64-bit key of a scene's noise, from its (seed, stream); as a signed int64 value
    (the bits are what matter; the kernel reinterprets them as unsigned)."""
    key = mix64(mix64((int(seed) * GOLDEN + 1) & MASK64) ^ ((int(stream) + 1) * MIX_B & MASK64))
    return key - (1 << 64) if key >= 1 << 63 else key


def uniform_reference(key: int, counter: int) -> float:
    """Python twin of :func:`uniform` (tests compare the kernel's bits with it)."""
    z = mix64((key & MASK64) ^ mix64(counter))
    return ((z >> 11) + 0.5) * 2.0 ** -53


def gaussian_pair_reference(key: int, counter: int):
    """Python twin of :func:`gaussian_pair`."""
    u1 = uniform_reference(key, counter)
    u2 = uniform_reference(key, counter + 1)
    rad = math.sqrt(-2.0 * math.log(u1))
    return rad * math.cos(TWO_PI * u2), rad * math.sin(TWO_PI * u2)


# ---------------------------------------------------------------------- Taichi functions
@ti.func
def mix64_ti(z):
    """splitmix64's finaliser on a ti.u64."""
    z = (z ^ (z >> ti.u64(30))) * ti.u64(MIX_A)
    z = (z ^ (z >> ti.u64(27))) * ti.u64(MIX_B)
    return z ^ (z >> ti.u64(31))


@ti.func
def uniform(key, counter):
    """A uniform number in (0, 1) (53 bits, never 0 or 1) for draw ``counter`` of stream ``key``."""
    z = mix64_ti(ti.cast(key, ti.u64) ^ mix64_ti(ti.cast(counter, ti.u64)))
    return (ti.cast(z >> ti.u64(11), ti.f64) + 0.5) * (2.0 ** -53)


@ti.func
def gaussian_pair(key, counter):
    """Two independent standard normals from draws counter, counter + 1 (Box–Muller)."""
    u1 = uniform(key, counter)
    u2 = uniform(key, counter + 1)
    rad = ti.sqrt(-2.0 * ti.log(u1))
    return rad * ti.cos(TWO_PI * u2), rad * ti.sin(TWO_PI * u2)


@ti.func
def apply_velocity_kick(y: ti.template(), params: ti.template(), noise_key: ti.template(), r, n, step, dt):
    """v += σ √dt ξ and ω += σ_ω √dt ξ' on y[r, S_STATE] after step ``step`` (the one place
    the kernels add noise). σ = params[r, P_NOISE], σ_ω = params[r, P_NOISE_SPIN] (0 without
    rotation); a replica with σ = σ_ω = 0 draws nothing and is left bitwise as it was.
    Returns whether it kicked (Verlet then refreshes its stored derivative)."""
    sigma = params[r, Lo.P_NOISE]
    sigma_spin = params[r, Lo.P_NOISE_SPIN]
    kicked = sigma > 0.0 or sigma_spin > 0.0
    if kicked:
        key = noise_key[r]
        for i in range(n):
            b = Lo.PARTICLE_STRIDE * i
            dvx, dvy, dw = particle_kick(key, step, n, i, sigma, sigma_spin, dt)
            if sigma > 0.0:
                y[r, Lo.S_STATE, b + Lo.PVX] += dvx
                y[r, Lo.S_STATE, b + Lo.PVY] += dvy
            if sigma_spin > 0.0:
                y[r, Lo.S_STATE, b + Lo.POM] += dw
    return kicked


@ti.func
def particle_kick(key, step, n, i, sigma, sigma_spin, dt):
    """(Δv_x, Δv_y, Δω) = (σ √dt ξ_x, σ √dt ξ_y, σ_ω √dt ξ_ω) of particle i of N = n at step
    ``step``: draws 0, 1 (and 2 with σ_ω > 0) of its counter. Both engines add it."""
    root = ti.sqrt(dt)
    counter = (ti.cast(step, ti.i64) * n + i) * DRAWS_PER_PARTICLE
    dvx = 0.0
    dvy = 0.0
    dw = 0.0
    if sigma > 0.0:
        gx, gy = gaussian_pair(key, counter)
        dvx = sigma * root * gx
        dvy = sigma * root * gy
    if sigma_spin > 0.0:
        gw, _ = gaussian_pair(key, counter + 2)
        dw = sigma_spin * root * gw
    return dvx, dvy, dw


@ti.func
def kick_registers(m: ti.template(), y: ti.template(), n: ti.template(), sigma, sigma_spin, key, step, dt):
    """The register engine's :func:`apply_velocity_kick`: the same draws added, in the same
    order, to the local state vector y of n particles (N compiled in or a run-time number)."""
    kicked = sigma > 0.0 or sigma_spin > 0.0
    if kicked:
        for i in ti.static(m.particles(n)):
            b = Lo.PARTICLE_STRIDE * i
            dvx, dvy, dw = particle_kick(key, step, n, i, sigma, sigma_spin, dt)
            if sigma > 0.0:
                y[b + Lo.PVX] += dvx
                y[b + Lo.PVY] += dvy
            if sigma_spin > 0.0:
                y[b + Lo.POM] += dw
    return kicked


@ti.func
def accumulate_kinetic(y: ti.template(), acc: ti.template(), body: ti.template(), r, stage, n, dt):
    """acc[r, stage, A_KX / A_KY] += Σ_i m v_x,i² dt / Σ_i m v_y,i² dt with the state at the
    end of a step in the averaging window, after the kick (a right Riemann sum; the
    temperature is formed in results.py)."""
    kx = 0.0
    ky = 0.0
    for i in range(n):
        b = Lo.PARTICLE_STRIDE * i
        kx += body[i, 1] * y[r, Lo.S_STATE, b + Lo.PVX] ** 2
        ky += body[i, 1] * y[r, Lo.S_STATE, b + Lo.PVY] ** 2
    acc[r, stage, Lo.A_KX] += kx * dt
    acc[r, stage, Lo.A_KY] += ky * dt
