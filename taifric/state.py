"""EngineState: every array and number the kernels read or write, in one named object.

``Simulation`` packs its scenes into one ``EngineState``; the kernels of
:func:`taifric.kernels.build` take it whole (``advance(state, step_begin, step_end, rec,
rec_first)``), so the order of the kernel arguments lives in one place (``arrays``,
``numbers``). Shapes (R replicas, S stages, D = 6 N + 5, C contact keys; layout.py):
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class EngineState:
    """Arrays the kernels advance (y, xi, active, acc, ist, fst, events) and read (the rest)."""

    y: np.ndarray            # [R, NSLOT, D] state (slot S_STATE) and integrator slots
    xi: np.ndarray           # [R, NSLOT, C] tangential displacement ξ per contact key, and its rates
    active: np.ndarray       # [R, C] int32 contact flags
    params: np.ndarray       # [R, NPARAM] per-replica numbers (h, F_ex, M, k, K, η, K_t, s)
    sched: np.ndarray        # [R, S, 2] v and η_t of every stage
    stage_steps: np.ndarray  # [S, 3] int64 first step, first averaged step, end step of every stage
    body: np.ndarray         # [N, 3] radius, mass, moment of inertia
    tab_wall: np.ndarray     # wall tables (geometry.build_wall_tables)
    tab_cells: np.ndarray
    tab_count: np.ndarray
    tab_geom: np.ndarray
    acc: np.ndarray          # [R, S, ACC_FIXED + N] stage accumulators
    ist: np.ndarray          # [R, NIST] int32 status, event counters, stage, stop step
    fst: np.ndarray          # [R, NFST] guard stop value, deepest overlap
    rec_cols: np.ndarray     # [len(RECORDABLE)] int32 column of each recorded quantity (-1: off)
    events: np.ndarray       # [R, max_events, 3] collision events of the current chunk
    noise_key: np.ndarray    # [R] int64 counter-based noise key of each replica (taifric.noise)
    n_particles: int
    box_length: float
    cell_width: float
    dt: float
    rec_every: int           # record every this many steps (0: no records)
    overlap_limit: float     # guard: deepest overlap accepted (length units)
    finite_bound: float      # guard: |state| above this is non-finite
    tolerance: float         # rk4-event: event tolerance on δ

    def arrays(self) -> tuple:
        """The arrays, in the order of the kernels' ndarray arguments."""
        return (self.y, self.xi, self.active, self.params, self.sched, self.stage_steps, self.body,
                self.tab_wall, self.tab_cells, self.tab_count, self.tab_geom, self.acc, self.ist, self.fst,
                self.rec_cols, self.events, self.noise_key)

    def numbers(self) -> tuple:
        """The runtime numbers, in the order of the kernels' scalar arguments."""
        return (float(self.box_length), float(self.cell_width), float(self.dt), int(self.rec_every),
                float(self.overlap_limit), float(self.finite_bound), float(self.tolerance))
