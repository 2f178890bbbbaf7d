"""The problem a peer solves, taken from a taifric Simulation (same scene, dt, start)."""
from __future__ import annotations

import dataclasses
from typing import Optional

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


# ---------------------------------------------------------------------------- the whole model
#: MODEL.md's numbers, written here again on purpose: the C reference must not take them
#: from the engine it checks.
MODEL_K, MODEL_ETA = 0.42e4, 83.9
MODEL_R1, MODEL_R2, MODEL_S = 0.425, 0.5, 0.2505
MODEL_MASS = 4.0 * MODEL_R1 ** 2           # m = 4 r1^2
MODEL_INERTIA = 0.5 * MODEL_MASS * MODEL_R1 ** 2   # I = m r1^2 / 2 (paper sec. 4)


@dataclasses.dataclass
class ModelProblem:
    """A velocity-driven run of the whole model for ``ref_model.c`` (and the Warp/JAX peers).

    positions, velocities: [R, N, 2]; spins: [R, N] or None. One stage of ``n_steps``
    steps of ``dt``, ∫F and ∫N reset at step ``n_window``. Lengths in wall periods.
    """

    integrator: str                 # "rk4", "verlet" or "rk4-event"
    positions: np.ndarray
    velocities: np.ndarray
    dt: float
    n_steps: int
    n_window: int
    height: float
    velocity: float
    box_length: float
    kt: float = 0.0
    eta_t: float = 0.0
    rotation: bool = False
    lever: str = "radius"           # or "contact": r - δ/2
    clamp: bool = False
    stiffness: float = MODEL_K
    damping: float = MODEL_ETA
    particle_radius: float = MODEL_R1
    wall_radius: float = MODEL_R2
    mass: float = MODEL_MASS
    inertia: float = MODEL_INERTIA
    upper_offset: float = MODEL_S
    spins: Optional[np.ndarray] = None
    reach_margin: float = 0.05      # candidate semicircles: |u - j| <= r1 + r2 + margin
    tolerance: float = 1e-12        # rk4-event: |δ| at an accepted event
    substeps: int = 0               # set by a run

    @property
    def particles(self) -> int:
        return self.positions.shape[1]

    @property
    def replicas(self) -> int:
        return self.positions.shape[0]

    @property
    def window(self) -> float:
        return (self.n_steps - self.n_window) * self.dt

    @property
    def tangential(self) -> bool:
        return self.kt != 0.0 or self.eta_t != 0.0

    @property
    def state0(self) -> np.ndarray:
        """[R, 6 N + 3]: per particle (x̃, y, v_x, v_y, θ = 0, ω), then X = 0, ∫F = ∫N = 0."""
        R, n = self.replicas, self.particles
        st = np.zeros((R, 6 * n + 3))
        for i in range(n):
            st[:, 6 * i:6 * i + 2] = self.positions[:, i]
            st[:, 6 * i + 2:6 * i + 4] = self.velocities[:, i]
            if self.spins is not None:
                st[:, 6 * i + 5] = self.spins[:, i]
        return st

    def par_vector(self) -> np.ndarray:
        return np.array([self.particles, self.box_length, self.stiffness, self.damping, self.kt, self.eta_t,
                         self.particle_radius, self.wall_radius, self.mass, self.inertia, self.height,
                         self.upper_offset, self.velocity, float(self.rotation), float(self.tangential),
                         float(self.lever == "contact"), float(self.clamp),
                         self.particle_radius + self.wall_radius + self.reach_margin, self.tolerance], np.float64)

    def F_mean(self, state: np.ndarray) -> np.ndarray:
        return state[:, 6 * self.particles + 1] / self.window

    def N_mean(self, state: np.ndarray) -> np.ndarray:
        return state[:, 6 * self.particles + 2] / self.window

    def particle_states(self, state: np.ndarray) -> np.ndarray:
        """[R, N, 6]: (x̃, y, v_x, v_y, θ, ω) of each particle."""
        return state[:, :6 * self.particles].reshape(self.replicas, self.particles, 6)


def model_problem_from_simulation(sim) -> ModelProblem:
    """The ModelProblem of a velocity-driven, one-stage taifric run (same start, dt, window)."""
    from taifric import layout as Lo
    sc = sim.scenes[0]
    if sc.drive != "velocity" or len(sim.stage_steps) != 1:
        raise ValueError("the model reference implements one stage of the velocity drive")
    for s in sim.scenes:
        for name in ("height", "stiffness", "damping", "upper_offset", "velocity", "kt", "eta_t", "rotation",
                     "lever", "clamp", "length"):
            if getattr(s, name) != getattr(sc, name):
                raise ValueError(f"the model reference needs one {name} for all replicas")
    n = sim.n_particles
    y = np.asarray(sim.y[:, Lo.S_STATE, :], np.float64)
    part = y[:, :6 * n].reshape(len(y), n, 6)
    start, window, end = sim.stage_steps[0]
    return ModelProblem(sim.integrator, part[:, :, 0:2].copy(), part[:, :, 2:4].copy(), float(sim.dt), int(end),
                        int(window), sc.height, sc.velocity[0], sc.length, kt=sc.kt, eta_t=sc.eta_t[0],
                        rotation=sc.rotation, lever=sc.lever, clamp=sc.clamp, stiffness=sc.stiffness,
                        damping=sc.damping, particle_radius=sc.particle_radius, wall_radius=sc.wall_radius,
                        mass=sc.mass, inertia=sc.inertia, upper_offset=sc.upper_offset,
                        spins=part[:, :, 5].copy(), tolerance=float(sim.event_tolerance))
