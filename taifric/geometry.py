"""Geometry: the periodic box and the two rough walls (docs/MODEL.md, "Geometry").

A wall is a list of semicircles over one box length L (centre x in box coordinates
[0, L), centre y offset, radius). The lower wall's semicircles sit at y = offset, the
upper wall's at y = h + offset, shifted in x by s + X(t). Box coordinates start at the
paper's x = 1, so the box is x in [1, 1 + L).

A particle looks only at the semicircles that can touch it: a cell table, built once
per run in Python, lists for every cell of width ``cell_width`` the (semicircle,
image shift) pairs within reach. Walls of another period, unequal periods, or
irregular roughness are just other tables: the kernels never change.

Contacts with a wall are keyed by (particle, wall, semicircle, image parity): with the
absolute image index j, semicircle k's images at x = cx_k + j L. Two images of one
semicircle can touch a particle at the same time only when L < 2 (r1 + r2), and then
they differ in parity; keys do not change when a particle crosses the box edge.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import taichi as ti

from .errors import ParameterError, check_positive

#: Paper values (docs/MODEL.md).
WALL_RADIUS = 0.5
PARTICLE_RADIUS = 0.425
UPPER_WALL_OFFSET = 0.2505
BOX_ORIGIN = 1.0  # the paper's box starts at x = 1


def critical_height(particle_radius=PARTICLE_RADIUS, wall_radius=WALL_RADIUS):
    """h_c = r1 + r2 + sqrt((r1 + r2)^2 - r2^2) (paper sec. 2, typo r1+r1 fixed), ≈ 1.7032."""
    s = particle_radius + wall_radius
    return s + math.sqrt(s * s - wall_radius * wall_radius)


def trough_height(particle_radius=PARTICLE_RADIUS, wall_radius=WALL_RADIUS, period=1.0):
    """Height of a disc resting in a trough between two touching semicircles, ≈ 0.778."""
    s = particle_radius + wall_radius
    return math.sqrt(s * s - (period / 2) ** 2)


@dataclasses.dataclass(frozen=True)
class Wall:
    """Semicircles of one wall over one box length.

    centres: x of each centre in box coordinates [0, L); heights: y offset of each
    centre (added to 0 for the lower wall, to h for the upper); radii: radius of each.
    """

    centres: tuple
    heights: tuple
    radii: tuple

    @staticmethod
    def regular(box_length: float, period: float = 1.0, radius: float = WALL_RADIUS) -> "Wall":
        """Evenly spaced semicircles (the paper: period 1, radius 0.5)."""
        check_positive("wall_period", period)
        check_positive("wall_radius", radius)
        n = box_length / period
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ParameterError(
                "box_length", f"{box_length} is not a whole number of wall periods ({period})",
                "a positive multiple of the wall period")
        n = int(round(n))
        return Wall(tuple(k * period for k in range(n)), (0.0,) * n, (radius,) * n)

    @property
    def count(self) -> int:
        return len(self.centres)


def build_wall_tables(lower: Wall, upper: Wall, box_length: float, reach: float,
                      cell_width: float = 0.25):
    """Arrays the kernels read: semicircles [2, S, 3] (x, y offset, r), the cell table, and
    for regular walls their period, radius, count and lookup reach (``geom`` [2, 4]).

    reach: the largest particle radius plus a margin. Returns a dict of NumPy arrays:
    ``wall`` [2, S, 3], ``wall_count`` [2], ``cells`` [2, n_cells, max_candidates, 2]
    (semicircle, image shift), ``cell_count`` [2, n_cells], and ``cell_width``.
    """
    L = float(box_length)
    walls = (lower, upper)
    S = max(w.count for w in walls)
    wall = np.zeros((2, S, 3))
    for w, wl in enumerate(walls):
        for k in range(wl.count):
            if not (0.0 <= wl.centres[k] < L):
                raise ParameterError("wall centres", f"{wl.centres[k]} outside the box", f"[0, {L})")
            wall[w, k] = (wl.centres[k], wl.heights[k], wl.radii[k])
    n_cells = max(1, int(math.ceil(L / cell_width - 1e-12)))
    cw = L / n_cells
    max_shift = int(math.ceil((reach + wall[:, :, 2].max()) / L)) + 1
    lists = [_cell_lists(wl, L, n_cells, cw, reach, max_shift) for wl in walls]
    # regular walls (evenly spaced equal semicircles at height offset 0) are looked up by floor()
    geom = np.zeros((2, 4))
    regular = True
    for w, wl in enumerate(walls):
        period = L / wl.count
        even = np.allclose(wl.centres, np.arange(wl.count) * period, rtol=0, atol=1e-12)
        flat = all(hh == 0.0 for hh in wl.heights) and len(set(wl.radii)) == 1
        regular = regular and even and flat
        geom[w] = (period, wl.radii[0], wl.count, reach + max(wl.radii))
    mc = max(1, max(len(l) for lw in lists for l in lw))
    cells = np.zeros((2, n_cells, mc, 2), dtype=np.int32)
    cell_count = np.zeros((2, n_cells), dtype=np.int32)
    for w in range(2):
        for a in range(n_cells):
            cell_count[w, a] = len(lists[w][a])
            for q, (k, shift) in enumerate(lists[w][a]):
                cells[w, a, q] = (k, shift)
    return dict(wall=wall, wall_count=np.array([lower.count, upper.count], dtype=np.int32),
                cells=cells, cell_count=cell_count, cell_width=cw, max_semicircles=S,
                geom=geom, regular=regular)


def _cell_lists(wall: Wall, box_length: float, n_cells: int, cell_width: float, reach: float,
                max_shift: int) -> list:
    """For each of the ``n_cells`` cells [a w, (a + 1) w) of the box, the (semicircle, image
    shift) pairs whose image at x = centre + shift L comes within ``reach`` + its radius of
    the cell, ordered by semicircle, then shift (the kernels' scan order).

    Each image visits only the cells around it (a few), not every cell: the cost is linear in
    the box length (a cell-by-semicircle double loop took 150 s at L = 2000, the many-disc
    layer's N = 8000). The test of an image against a cell is the exact one it always was."""
    lists = [[] for _ in range(n_cells)]
    for k in range(wall.count):
        radius = wall.radii[k]
        for shift in range(-max_shift, max_shift + 1):
            c = wall.centres[k] + shift * box_length
            first = max(0, int(math.floor((c - reach - radius) / cell_width)) - 2)
            last = min(n_cells - 1, int(math.floor((c + reach + radius) / cell_width)) + 2)
            for a in range(first, last + 1):   # a margin of 2 cells around the exact range
                lo, hi = a * cell_width, (a + 1) * cell_width
                gap = max(lo - c, c - hi, 0.0)
                if gap <= reach + radius:
                    lists[a].append((k, shift))
    return lists   # filled in k, then shift order: each cell's list is already in scan order


@ti.func
def wrap(x, length):
    """x mapped into [0, length): the periodic box lives here and nowhere else."""
    return x - length * ti.floor(x / length)


@ti.func
def minimum_image(dx, length):
    """Minimum-image separation along x in a periodic box of the given length."""
    return dx - length * ti.round(dx / length)


@ti.func
def parity(j):
    """0 for even j, 1 for odd j (also for negative j)."""
    return j - 2 * (j // 2)
