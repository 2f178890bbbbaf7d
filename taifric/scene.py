"""Scenes: one replica's physics (docs/MODEL.md), validated when made.

A :class:`Scene` holds every number of one replica: walls, particles, contact law,
drive, per-stage schedules of v and η_t, and the initial condition (the docs/MODEL.md
default, or explicit, plus a seeded perturbation). An ensemble is a list of scenes;
:func:`sweep` and :func:`replicate` build the usual ones.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Optional, Sequence

import numpy as np

from .contact import NORMAL_DAMPING, NORMAL_STIFFNESS
from .drives import DEFAULT_SPRING, DEFAULT_WALL_MASS, DRIVES
from .errors import ParameterError, check_finite, check_positive, check_range
from .geometry import (BOX_ORIGIN, PARTICLE_RADIUS, UPPER_WALL_OFFSET, WALL_RADIUS, Wall,
                       critical_height)

LEVERS = ("radius", "contact")
#: Largest N of a scene (the many-disc engine, taifric.layer); the small-N engine takes up to 64.
MAX_PARTICLES = 100_000
#: Largest relative spread of per-disc radii (uniform within r1 (1 ± polydispersity)).
MAX_POLYDISPERSITY = 0.5


def _as_tuple(value):
    if np.ndim(value) == 0:
        return (float(value),)
    return tuple(float(v) for v in value)


@dataclasses.dataclass(frozen=True)
class InitialState:
    """Explicit initial condition. Shapes: positions [N, 2] (x̃, y), velocities [N, 2],
    angles [N], spins [N]; wall_position X(0), wall_velocity dX/dt(0) (dynamic drives)."""

    positions: tuple
    velocities: tuple
    angles: Optional[tuple] = None
    spins: Optional[tuple] = None
    wall_position: float = 0.0
    wall_velocity: float = 0.0

    @staticmethod
    def make(positions, velocities, angles=None, spins=None, wall_position=0.0, wall_velocity=0.0):
        p = np.asarray(positions, float).reshape(-1, 2)
        v = np.asarray(velocities, float).reshape(-1, 2)
        if p.shape != v.shape:
            raise ParameterError("initial velocities", f"shape {v.shape} differs from positions {p.shape}",
                                 "one (v_x, v_y) per particle")
        tup = lambda a: tuple(map(tuple, a))
        return InitialState(tup(p), tup(v),
                            None if angles is None else tuple(np.asarray(angles, float).ravel()),
                            None if spins is None else tuple(np.asarray(spins, float).ravel()),
                            float(wall_position), float(wall_velocity))


@dataclasses.dataclass(frozen=True)
class Scene:
    """One replica. Lengths in units of the wall period (semicircle diameter 1), time in
    the paper's units; defaults are the paper's (docs/MODEL.md).

    velocity and eta_t are a number or one value per schedule stage (the paper's ramp:
    ``velocity=(0.01, 0.02, ...)``). drive: "velocity" (X' = v), "force"
    (M X'' = F_ex - F), "spring" (M X'' = -F + k (∫v dt - X)).

    noise: white-noise amplitude σ on every velocity component (dv = (F/m) dt + σ dW,
    velocity per √time; docs/MODEL.md, Noise; taifric.noise); noise_spin: σ_ω on ω with
    rotation (default σ / r1). Its random numbers are keyed by (seed, stream), like the
    initial perturbation.
    """

    particles: int = 1
    height: float = 1.64
    velocity: object = 0.02
    drive: str = "velocity"
    force: float = 0.0
    wall_mass: float = DEFAULT_WALL_MASS
    spring: float = DEFAULT_SPRING
    stiffness: float = NORMAL_STIFFNESS
    damping: float = NORMAL_DAMPING
    kt: float = 0.0
    eta_t: object = 0.0
    rotation: bool = False
    clamp: bool = False
    lever: str = "radius"
    box_length: Optional[float] = None
    particle_radius: float = PARTICLE_RADIUS
    wall_radius: float = WALL_RADIUS
    wall_period: float = 1.0
    upper_wall_period: Optional[float] = None
    upper_offset: float = UPPER_WALL_OFFSET
    initial: Optional[InitialState] = None
    perturb: float = 0.0
    seed: int = 0
    stream: int = 0
    noise: float = 0.0
    noise_spin: Optional[float] = None
    #: per-disc radii (N values), or None: all r1 (or drawn with ``polydispersity``)
    radii: Optional[tuple] = None
    #: radii uniform within r1 (1 ± polydispersity), drawn from ``seed`` (the same in every stream)
    polydispersity: float = 0.0
    #: normal load P on an upper wall free in y (mass wall_mass): h(t) is then measured;
    #: None: the wall stays at y = height (the paper)
    normal_load: Optional[float] = None

    def __post_init__(self):
        if isinstance(self.particles, bool) or not isinstance(self.particles, (int, np.integer)) \
                or not 1 <= self.particles <= MAX_PARTICLES:
            raise ParameterError("particles", f"got {self.particles!r}", f"integers 1..{MAX_PARTICLES}")
        object.__setattr__(self, "particles", int(self.particles))
        object.__setattr__(self, "velocity", _as_tuple(self.velocity))
        object.__setattr__(self, "eta_t", _as_tuple(self.eta_t))
        check_positive("height", self.height)
        check_finite("velocity", self.velocity)
        if self.drive not in DRIVES:
            raise ParameterError("drive", f"unknown drive {self.drive!r}", ", ".join(DRIVES))
        check_finite("force", self.force)
        check_positive("wall_mass", self.wall_mass)
        check_positive("spring", self.spring, allow_zero=True)
        check_positive("stiffness", self.stiffness)
        check_positive("damping", self.damping, allow_zero=True)
        check_positive("kt", self.kt, allow_zero=True)
        check_positive("eta_t", self.eta_t, allow_zero=True)
        check_range("particle_radius", self.particle_radius, 0.0, 5.0, lo_open=True)
        check_range("wall_radius", self.wall_radius, 0.0, 5.0, lo_open=True)
        check_positive("wall_period", self.wall_period)
        if self.upper_wall_period is not None:
            check_positive("upper_wall_period", self.upper_wall_period)
        check_finite("upper_offset", self.upper_offset)
        check_positive("perturb", self.perturb, allow_zero=True)
        check_positive("noise", self.noise, allow_zero=True)
        if self.noise_spin is not None:
            check_positive("noise_spin", self.noise_spin, allow_zero=True)
        for name in ("seed", "stream"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ParameterError(name, f"got {value!r}", "integers >= 0")
        if self.lever not in LEVERS:
            raise ParameterError("lever", f"unknown lever arm {self.lever!r}", ", ".join(LEVERS))
        for name in ("rotation", "clamp"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(name, f"must be true or false, got {getattr(self, name)!r}", "bool")
        check_range("polydispersity", self.polydispersity, 0.0, MAX_POLYDISPERSITY, hi_open=True)
        if self.radii is not None:
            radii = np.asarray(self.radii, float).ravel()
            if radii.shape != (self.particles,):
                raise ParameterError("radii", f"{radii.size} values for {self.particles} particles",
                                     f"{self.particles} positive radii")
            check_range("radii", radii, 0.0, 5.0, lo_open=True)
            if self.polydispersity > 0:
                raise ParameterError("polydispersity", f"got {self.polydispersity} with explicit radii",
                                     "0 when radii are given")
            object.__setattr__(self, "radii", tuple(float(r) for r in radii))
        if self.normal_load is not None:
            check_positive("normal_load", self.normal_load)
            object.__setattr__(self, "normal_load", float(self.normal_load))
        L = self.length
        check_positive("box_length", L)
        # a whole number of wall periods (raises otherwise)
        self.walls()
        if self.particles > 1 and L < 4 * self.largest_radius:
            raise ParameterError("box_length", f"{L} too short for {self.particles} particles "
                                 "(a pair would touch two images)", f">= {4 * self.largest_radius}")
        if self.initial is not None:
            p = np.asarray(self.initial.positions)
            if p.shape != (self.particles, 2):
                raise ParameterError("initial positions", f"shape {p.shape}", f"({self.particles}, 2)")
            check_finite("initial positions", p)
            check_finite("initial velocities", self.initial.velocities)
            for name in ("angles", "spins"):
                a = getattr(self.initial, name)
                if a is not None and len(a) != self.particles:
                    raise ParameterError(f"initial {name}", f"{len(a)} values", f"{self.particles}")

    # ---------------------------------------------------------------- derived
    @property
    def length(self) -> float:
        """Box length L (default: one wall period per particle, L = N as in docs/MODEL.md)."""
        return float(self.particles) * self.wall_period if self.box_length is None else float(self.box_length)

    @property
    def mass(self) -> float:
        """m = 4 r1^2 (paper sec. 2)."""
        return 4.0 * self.particle_radius ** 2

    @property
    def inertia(self) -> float:
        """I = m r1^2 / 2 (paper sec. 4)."""
        return 0.5 * self.mass * self.particle_radius ** 2

    def radii_array(self) -> np.ndarray:
        """Radius of every disc [N]: ``radii``, else r1 (1 + p u) with u uniform in [-1, 1]
        drawn from ``seed`` (p = polydispersity), else r1."""
        if self.radii is not None:
            return np.array(self.radii, float)
        if self.polydispersity > 0:
            rng = np.random.default_rng([int(self.seed), 0x7261646969])  # "radii": not a stream
            return self.particle_radius * (1.0 + self.polydispersity * rng.uniform(-1.0, 1.0, self.particles))
        return np.full(self.particles, float(self.particle_radius))

    @property
    def largest_radius(self) -> float:
        if self.radii is not None:
            return max(self.radii)
        return self.particle_radius * (1.0 + self.polydispersity)

    @property
    def uniform_radii(self) -> bool:
        return self.radii is None and self.polydispersity == 0

    @property
    def many_disc(self) -> bool:
        """Needs the many-disc engine (taifric.layer): N > 64, per-disc radii or a normal load."""
        return self.particles > 64 or not self.uniform_radii or self.normal_load is not None

    def fits_one_row(self) -> bool:
        """The docs/MODEL.md start (one row at y = h/2, spacing L/N) leaves neighbours apart."""
        return self.particles == 1 or self.length / self.particles >= 2.0 * self.largest_radius

    @property
    def spin_noise(self) -> float:
        """σ_ω actually applied: noise_spin, default σ / r1 (the same kick at the rim); 0
        without rotation."""
        if not self.rotation:
            return 0.0
        return self.noise / self.particle_radius if self.noise_spin is None else float(self.noise_spin)

    @property
    def critical_height(self) -> float:
        return critical_height(self.particle_radius, self.wall_radius)

    def walls(self):
        lower = Wall.regular(self.length, self.wall_period, self.wall_radius)
        upper = Wall.regular(self.length, self.upper_wall_period or self.wall_period, self.wall_radius)
        return lower, upper

    def replace(self, **changes) -> "Scene":
        return dataclasses.replace(self, **changes)

    def initial_state(self):
        """(positions [N,2], velocities [N,2], angles [N], spins [N], X0, V0) as arrays.

        Default (docs/MODEL.md): x_i = 1.05 + i L/N (N = 2: the paper's 1.05, 2.102),
        y = h/2, v = (-0.05, -0.05); when N discs do not fit that one row, a settled random
        packing at rest (taifric.layer.packing, seeded by (seed, stream)); then the seeded uniform perturbation of amplitude
        ``perturb`` on every coordinate and velocity component (stream ``stream`` of
        seed ``seed``: the same whatever else is in the ensemble or how many threads run).
        """
        n = self.particles
        if self.initial is None and not self.fits_one_row():
            from .layer.packing import settled_packing
            pos, vel = settled_packing(self)
            ang = np.zeros(n)
            spin = np.zeros(n)
            X0, V0 = 0.0, 0.0
        elif self.initial is None:
            x = BOX_ORIGIN + 0.05 + np.arange(n) * self.length / n
            if n == 2 and self.length == 2.0:
                x = np.array([1.05, 2.102])
            pos = np.stack([x, np.full(n, self.height / 2)], axis=1)
            vel = np.full((n, 2), -0.05)
            ang = np.zeros(n)
            spin = np.zeros(n)
            X0, V0 = 0.0, 0.0
        else:
            ini = self.initial
            pos = np.array(ini.positions, float)
            vel = np.array(ini.velocities, float)
            ang = np.zeros(n) if ini.angles is None else np.array(ini.angles, float)
            spin = np.zeros(n) if ini.spins is None else np.array(ini.spins, float)
            X0, V0 = ini.wall_position, ini.wall_velocity
        if self.perturb > 0:
            rng = np.random.default_rng([int(self.seed), int(self.stream)])
            pos = pos + rng.uniform(-self.perturb, self.perturb, pos.shape)
            vel = vel + rng.uniform(-self.perturb, self.perturb, vel.shape)
        if not self.rotation:
            ang = np.zeros(n)
            spin = np.zeros(n)
        return pos, vel, ang, spin, X0, V0

    @staticmethod
    def from_parameters(d: dict) -> "Scene":
        """Inverse of :meth:`parameters` (result and checkpoint files)."""
        d = dict(d)
        known = {f.name for f in dataclasses.fields(Scene)}
        unknown = set(d) - known
        if unknown:
            raise ParameterError("scene parameters", f"unknown names {sorted(unknown)}", "Scene fields")
        if d.get("initial") is not None:
            d["initial"] = InitialState.make(**d["initial"])
        d["velocity"] = tuple(d["velocity"])
        d["eta_t"] = tuple(d["eta_t"])
        if d.get("radii") is not None:
            d["radii"] = tuple(d["radii"])
        return Scene(**d)

    def parameters(self) -> dict:
        """All parameters as plain JSON-able values."""
        d = dataclasses.asdict(self)
        d["box_length"] = self.length
        d["velocity"] = list(self.velocity)
        d["eta_t"] = list(self.eta_t)
        if self.radii is not None:
            d["radii"] = list(self.radii)
        if self.initial is not None:
            d["initial"] = {k: (list(map(list, v)) if k in ("positions", "velocities") else v)
                            for k, v in dataclasses.asdict(self.initial).items()}
        return d


def scene_list(scenes) -> list:
    """A Scene or a list of them as a non-empty list of Scenes (what both engines take),
    or a one-line error."""
    if isinstance(scenes, Scene):
        scenes = [scenes]
    scenes = list(scenes)
    if not scenes:
        raise ParameterError("replicas", "no scene given", ">= 1")
    for s in scenes:
        if not isinstance(s, Scene):
            raise ParameterError("scenes", f"expected Scene, got {type(s).__name__}", "Scene objects")
    return scenes


def sweep(base: Scene, **values) -> list:
    """Outer product of the listed values, one scene each (the CLI's ``--sweep``).

    >>> len(sweep(Scene(), height=[1.64, 1.68], velocity=[0.01, 0.05]))
    4
    """
    names = list(values)
    return [base.replace(**dict(zip(names, combo)))
            for combo in itertools.product(*(values[k] for k in names))]


def replicate(base: Scene, count: int, perturb: Optional[float] = None, seed: Optional[int] = None) -> list:
    """``count`` copies of a scene, each with its own perturbation stream 0..count-1."""
    if count < 1:
        raise ParameterError("replicas", f"got {count}", ">= 1")
    changes = {}
    if perturb is not None:
        changes["perturb"] = perturb
    if seed is not None:
        changes["seed"] = seed
    return [base.replace(stream=k, **changes) for k in range(count)]
