"""Baselines for the one-particle scene: NumPy (vectorised over replicas), Numba
(``@njit(parallel=True)`` over replicas) and a C reference compiled with ``-O3``.

Every peer implements exactly taifric's "rk4" (contacts re-evaluated at every stage)
and "verlet" (forces at the new positions with the predicted velocity v + dt a,
∫F dt by the trapezoid rule) for the N = 1 scene with the velocity drive. A peer takes
the packed initial states ``state0`` [R, 6] = (x̃, y, v_x, v_y, X, ∫F) and the scene
parameters ``par`` (K, η, r1, r2, m, h, s, V), advances ``n_steps`` steps of ``dt``,
resets ∫F at step ``n_window`` and returns the final states; ⟨F⟩ = ∫F / window.
"""
from __future__ import annotations

import numpy as np

from .scene import ModelProblem, PeerProblem, model_problem_from_simulation, problem_from_simulation  # noqa: F401

INTEGRATOR_CODES = {"rk4": 0, "verlet": 1}
