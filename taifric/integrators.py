"""Integrators, chosen by name; each is compiled into the kernel (``ti.static``).

- ``verlet``: velocity Verlet; forces at the new positions with the predicted velocity
  v + dt a (the usual DEM choice for a velocity-dependent force); second order where
  smooth, first order at contact onsets and ends.
- ``rk4``: classic fourth-order Runge-Kutta; the contact set is re-evaluated at every
  stage, so the right-hand side jumps inside a step when a contact begins or ends.
- ``rk4-event``: RK4 with the contact set frozen over a sub-step, and the step split
  exactly where a contact begins or ends (the overlap δ crosses 0, located by the
  Illinois method on the RK4 map to a tolerance on δ). Between events the right-hand
  side is smooth, so RK4 keeps its fourth order. The default: see README "Choosing dt".

The kernel bodies live in :mod:`taifric.kernels`; this module holds the names and the
measured defaults.
"""
import numpy as np

from .errors import ParameterError

INTEGRATORS = ("rk4-event", "rk4", "verlet")
DEFAULT_INTEGRATOR = "rk4-event"
#: Default time steps (the work-precision diagram, README "Choosing dt"): rk4-event at
#: dt = 5e-3 has <F> error 1e-6 and trajectory error 1.4e-4 (N = 1); pair contacts are √2
#: stiffer, so runs with pairs take 2.5e-3. Plain rk4 and verlet never reach 1e-4 in <F> above
#: dt ~ 1e-6; their defaults keep the restitution within 1 %.
DEFAULT_DT = {"rk4-event": 5e-3, "rk4": 5e-4, "verlet": 2.5e-4}
DEFAULT_DT_WITH_PAIRS = {"rk4-event": 2.5e-3, "rk4": 5e-4, "verlet": 2.5e-4}


#: Tangential damping also limits dt: unstable above c / λ_t with λ_t = η_t (1/m + r²/I)
#: with rotation, η_t / m without (measured with K_t = 0.01 K, η_t = η at h = 1.5-1.64, N = 1, 2:
#: rk4-event unstable above dt = 2.2e-3 with rotation, 6.9e-3 without, λ_t dt = 0.78 and 0.80;
#: verlet 9.3e-4 and 2.0e-3, λ_t dt = 0.32 and 0.23). Refused above 3/4 of c / λ_t; the default
#: dt is at most half of it.
TANGENTIAL_STABILITY = {"rk4-event": 0.78, "rk4": 0.78, "verlet": 0.23}
TANGENTIAL_DEFAULT_FRACTION = 0.5


def tangential_rate(scene) -> float:
    """λ_t = η_t (1/m + r²/I) (η_t/m without rotation): the fastest tangential relaxation rate."""
    inv_mass = 1.0 / scene.mass + (scene.particle_radius ** 2 / scene.inertia if scene.rotation else 0.0)
    return max(scene.eta_t) * inv_mass


def default_dt(integrator: str, scenes) -> float:
    """The measured default time step of ``integrator`` for an ensemble (list of Scene)."""
    scenes = list(scenes)
    table = DEFAULT_DT_WITH_PAIRS if scenes[0].particles > 1 else DEFAULT_DT
    dt = table[integrator]
    rate = max(tangential_rate(s) for s in scenes)
    if rate > 0:
        dt = min(dt, TANGENTIAL_DEFAULT_FRACTION * TANGENTIAL_STABILITY[integrator] / rate)
    return dt
#: Refused above: factor × sqrt(m / (2 K)) (the pair contact, the stiffest). Measured limits
#: (taifric/bench/stability.py; a confined two-particle run at h = 1.46 binds first):
#: rk4-event 1.445, rk4 1.148, verlet 0.431 (dt 0.0134, 0.0106, 0.0040); refused at 3/4 of them.
STABILITY_FACTOR = {"rk4-event": 1.08, "rk4": 0.86, "verlet": 0.32}
#: Largest number of sub-steps per step for rk4-event (events beyond it are taken at the step end).
MAX_SUBSTEPS = 32


def check_integrator(name: str) -> str:
    if name not in INTEGRATORS:
        raise ParameterError("integrator", f"unknown integrator {name!r}", ", ".join(INTEGRATORS))
    return name


def stage_steps(stages, dt: float, max_steps: int) -> np.ndarray:
    """The protocol's stages (rows of begin, average-from, end, in t.u.) as step numbers of
    ``dt``, each boundary rounded to the nearest step; refused in one line when the run
    would pass ``max_steps`` steps (the kernels' counters) or a stage's averaging window
    holds no step."""
    steps = np.rint(np.array(stages, dtype=float) / dt)   # float first: a cast past int64 is garbage
    if not steps[-1, 2] <= max_steps:
        raise ParameterError("t_end", f"{steps[-1, 2]:.3g} steps of dt = {dt}", f"at most {max_steps} steps")
    if np.any(steps[:, 2] <= steps[:, 1]):
        shortest = float(np.min(np.diff(np.array(stages, dtype=float)[:, 1:], axis=1)))
        raise ParameterError("dt", f"{dt} leaves an empty averaging window", f"below the shortest window, {shortest:g}")
    return steps.astype(np.int64)
