"""Settled random packings of discs between the walls: the default start of a scene whose
N discs do not fit the paper's one row (docs/MODEL.md, "Initial conditions").

1. Sites: a triangular lattice over the channel, rows spaced so that discs of the largest
   radius r_max never touch (spacing s = L / floor(L / 2 r_max (1 + gap)) in x, rows offset by
   s/2, from y = r2 + r_max above the lower wall's crests to h - r2 - r_max below the upper
   wall's); its size is the most that fit (:func:`capacity`).
2. Placement: N of the sites, drawn at random (seeded by (seed, stream)), each disc jittered
   by at most (d_min - 2 r_max) / (2√2) per coordinate, so no two discs and no disc and wall
   overlap.
3. Relaxation: damped dynamics with the walls still (the many-disc engine, the scene's own
   contact law) from random velocities of amplitude ``shake`` for ``relax_time``; then every
   velocity is set to 0. Overlaps stay below ``MAX_OVERLAP`` r_min (tested).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from ..errors import ParameterError
from ..geometry import BOX_ORIGIN

#: relative clearance between lattice neighbours
GAP = 0.02
RELAX_TIME = 2.0
SHAKE = 0.1
#: a settled packing has no overlap deeper than this fraction of r_min (the stated δ)
MAX_OVERLAP = 0.01


def _lattice(box_length, height, r_max, wall_radius):
    d = 2.0 * r_max * (1.0 + GAP)
    per_row = int(box_length // d)
    y_lo = wall_radius + r_max * (1.0 + GAP)
    y_hi = height - wall_radius - r_max * (1.0 + GAP)
    if per_row < 1 or y_hi < y_lo:
        return per_row, 0, 0.0, 0.0, y_lo, d
    s = box_length / per_row
    dy = math.sqrt(max(0.0, d * d - (s / 2) ** 2)) if per_row > 1 else d
    rows = int((y_hi - y_lo) // dy) + 1 if dy > 0 else 1
    d_min = min(s, math.hypot(s / 2, dy)) if rows > 1 else s
    if per_row == 1:
        d_min = dy if rows > 1 else box_length
    return per_row, rows, s, dy, y_lo, d_min


def capacity(box_length: float, height: float, r_max: float, wall_radius: float = 0.5) -> int:
    """The most discs of radius <= r_max this generator places in a channel of L and h."""
    per_row, rows, *_ = _lattice(box_length, height, r_max, wall_radius)
    return per_row * rows


def particles_for_layers(layers: float, box_length: float, radius: float = 0.425) -> int:
    """N of a layer ``layers`` discs thick: rows of L / 2r discs (a close-packed row per layer)."""
    return int(round(layers * box_length / (2.0 * radius)))


def place(n, box_length, height, radii, wall_radius=0.5, seed=0, stream=0):
    """Positions [N, 2] of N discs on jittered lattice sites, without any overlap."""
    r_max = float(np.max(radii))
    per_row, rows, s, dy, y_lo, d_min = _lattice(box_length, height, r_max, wall_radius)
    cap = per_row * rows
    if n > cap:
        raise ParameterError("particles", f"{n} discs do not fit a channel of L = {box_length:g}, h = {height:g} "
                             f"(r_max = {r_max:.4g})", f"at most {cap} at this L and h; a larger h or L")
    rng = np.random.default_rng([int(seed), int(stream), 0x7061636B])  # "pack"
    sites = rng.choice(cap, size=n, replace=False)
    row, col = sites // per_row, sites % per_row
    x = BOX_ORIGIN + (col + 0.5 + 0.5 * (row % 2)) * s
    y = y_lo + row * dy
    a = max(0.0, (d_min - 2.0 * r_max * (1.0 + 1e-9)) / (2.0 * math.sqrt(2.0)))
    x = x + rng.uniform(-a, a, n)
    y_top = y_lo + (rows - 1) * dy
    y = np.clip(y + rng.uniform(-a, a, n), y_lo, max(y_lo, y_top))
    return np.stack([x, y], axis=1)


def random_packing(scene, relax_time: float = RELAX_TIME, shake: float = SHAKE):
    """(positions [N, 2], velocities [N, 2] = 0) of a settled random packing for ``scene``."""
    from ..scene import InitialState
    radii = scene.radii_array()
    pos = place(scene.particles, scene.length, scene.height, radii, scene.wall_radius, scene.seed, scene.stream)
    vel = np.zeros_like(pos)
    if relax_time > 0 and scene.particles > 1:
        from ..simulation import Protocol
        from .simulation import LayerSimulation, layer_stability_limit
        rng = np.random.default_rng([int(scene.seed), int(scene.stream), 0x72656C78])  # "relx"
        v0 = rng.uniform(-shake, shake, pos.shape)
        still = scene.replace(initial=InitialState.make(pos, v0), velocity=0.0, normal_load=None, drive="velocity",
                              perturb=0.0, eta_t=0.0, kt=0.0, rotation=False)
        dt = min(1e-3, 0.5 * layer_stability_limit(still))
        sim = LayerSimulation(still, Protocol(t_end=relax_time), dt=dt)
        sim.run()
        pos = sim.state()["positions"][0]
    return pos, vel


@functools.lru_cache(maxsize=64)
def _cached(scene_key, scene):
    return random_packing(scene)


def settled_packing(scene):
    """The default start for ``scene`` (cached per geometry, radii, seed and stream)."""
    key = (scene.particles, scene.length, scene.height, tuple(scene.radii_array()), scene.wall_radius,
           scene.wall_period, scene.stiffness, scene.damping, scene.clamp, scene.seed, scene.stream)
    pos, vel = _cached(key, scene.replace(velocity=0.0))
    return pos.copy(), vel.copy()
