"""Observables of a sheared layer, sampled from snapshots only when asked (``observe=``).

- ``profiles``: density ρ(y) (disc centres per unit area) and mean velocity v_x(y) across
  the layer, in ``bins`` slabs of [0, y_max], averaged over the samples of each stage's window;
- ``coordination``: mean number of pair contacts per disc, z;
- ``collisions``: pair contacts that begin, per disc and time unit, over each window
  (counted in the kernels, every step);
- ``height``: h(t) of a load-controlled upper wall (a time series, ``series["height"]``).

⟨F⟩, ⟨N⟩ and μ are the stage averages every run has (``Result.stage_F_mean`` ...).
"""
from __future__ import annotations

import numpy as np

from ..errors import ParameterError

OBSERVABLES = ("profiles", "coordination", "collisions", "height")
DEFAULT_BINS = 40


def check_observables(names) -> tuple:
    names = tuple(names)
    for q in names:
        if q not in OBSERVABLES:
            raise ParameterError("observe", f"unknown observable {q!r}", ", ".join(OBSERVABLES))
    return names


class Sampler:
    """Accumulates profiles and coordination numbers per replica and stage."""

    def __init__(self, replicas: int, stages: int, box_length: float, y_max: float, bins: int = DEFAULT_BINS):
        if int(bins) != bins or bins < 1:
            raise ParameterError("bins", f"got {bins!r}", "integers >= 1")
        self.edges = np.linspace(0.0, y_max, int(bins) + 1)
        self.box_length = box_length
        shape = (replicas, stages, int(bins))
        self.count = np.zeros(shape)
        self.vx_sum = np.zeros(shape)
        self.samples = np.zeros((replicas, stages))
        self.contacts = np.zeros((replicas, stages))

    def add(self, stage: int, y, vx, contacts, running):
        """One snapshot: y, vx [R, N], pair contacts per disc [R, N]; running [R] bool."""
        for r in np.nonzero(running)[0]:
            k = np.clip(np.searchsorted(self.edges, y[r], side="right") - 1, 0, len(self.edges) - 2)
            self.count[r, stage] += np.bincount(k, minlength=len(self.edges) - 1)
            self.vx_sum[r, stage] += np.bincount(k, weights=vx[r], minlength=len(self.edges) - 1)
            self.samples[r, stage] += 1
            self.contacts[r, stage] += contacts[r].mean()

    def results(self) -> dict:
        width = np.diff(self.edges)
        with np.errstate(divide="ignore", invalid="ignore"):
            density = self.count / (self.samples[:, :, None] * width * self.box_length)
            velocity = np.where(self.count > 0, self.vx_sum / self.count, np.nan)
            coordination = self.contacts / self.samples
        return dict(profile_y=0.5 * (self.edges[1:] + self.edges[:-1]), density_profile=density,
                    velocity_profile=velocity, coordination=coordination)
