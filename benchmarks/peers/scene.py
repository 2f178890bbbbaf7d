"""The problem a peer solves, taken from a taifric Simulation (same scene, dt, start)."""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class PeerProblem:
    integrator: str          # "rk4" or "verlet"
    state0: np.ndarray       # [R, 6] (x̃, y, vx, vy, X, ∫F), float64
    par: np.ndarray          # [8] K, η, r1, r2, m, h, s, V
    dt: float
    n_steps: int
    n_window: int

    @property
    def replicas(self) -> int:
        return self.state0.shape[0]

    @property
    def window(self) -> float:
        return (self.n_steps - self.n_window) * self.dt

    def F_mean(self, state: np.ndarray) -> np.ndarray:
        return state[:, 5] / self.window


def problem_from_simulation(sim) -> PeerProblem:
    """The peer problem of a one-particle, velocity-driven, normal-force-only taifric run."""
    from taifric import layout as Lo
    sc = sim.scenes[0]
    if sim.n_particles != 1 or sc.drive != "velocity" or sim.features.tangential or sim.features.clamp:
        raise ValueError("peers implement the one-particle normal-force scene with the velocity drive")
    if sim.integrator not in ("rk4", "verlet"):
        raise ValueError(f"peers implement rk4 and verlet, not {sim.integrator}")
    if len(sim.stage_steps) != 1 or sc.length != 1.0:
        raise ValueError("peers implement one stage and L = 1")
    for s in sim.scenes:
        for name in ("height", "stiffness", "damping", "upper_offset", "velocity"):
            if getattr(s, name) != getattr(sc, name):
                raise ValueError(f"peers need one {name} for all replicas")
    wb = Lo.PARTICLE_STRIDE
    y = np.asarray(sim.y[:, Lo.S_STATE, :], np.float64)
    state0 = np.stack([y[:, Lo.PX], y[:, Lo.PY], y[:, Lo.PVX], y[:, Lo.PVY],
                       y[:, wb + Lo.WX], y[:, wb + Lo.WIF]], axis=1).copy()
    par = np.array([sc.stiffness, sc.damping, sc.particle_radius, sc.wall_radius, sc.mass,
                    sc.height, sc.upper_offset, sc.velocity[0]], np.float64)
    start, window, end = sim.stage_steps[0]
    return PeerProblem(sim.integrator, state0, par, float(sim.dt), int(end), int(window))
