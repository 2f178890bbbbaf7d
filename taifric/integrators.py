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
from .errors import ParameterError

INTEGRATORS = ("rk4-event", "rk4", "verlet")
DEFAULT_INTEGRATOR = "rk4-event"
#: Default time steps (chosen from the work-precision benchmark, README "Choosing dt").
DEFAULT_DT = {"rk4-event": 2e-3, "rk4": 5e-4, "verlet": 5e-4}
#: Refused above: factor × sqrt(m / (2 K)) (the pair contact, the stiffest). Measured limits
#: (benchmarks/stability.py; a confined two-particle run at h = 1.46 binds first):
#: rk4-event 1.445, rk4 1.148, verlet 0.431 (dt 0.0134, 0.0106, 0.0040); refused at 3/4 of them.
STABILITY_FACTOR = {"rk4-event": 1.08, "rk4": 0.86, "verlet": 0.32}
#: Largest number of sub-steps per step for rk4-event (events beyond it are taken at the step end).
MAX_SUBSTEPS = 32


def check_integrator(name: str) -> str:
    if name not in INTEGRATORS:
        raise ParameterError("integrator", f"unknown integrator {name!r}", ", ".join(INTEGRATORS))
    return name
