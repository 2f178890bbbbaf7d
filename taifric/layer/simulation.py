"""The many-disc engine: an ensemble of large scenes advanced by the kernels of
:mod:`taifric.layer.kernels` (discs in parallel, velocity Verlet, cell + neighbour lists).

    sim = LayerSimulation(Scene(particles=400, box_length=100, height=5, velocity=0.05),
                          Protocol(t_end=50), observe=("profiles", "coordination"))
    result = sim.run()            # a taifric.Result; result.observables: profiles, z, ...

``LayerSimulation.run`` in pseudocode:

    pack scenes -> per-replica arrays; start states (one row, or a settled packing)
    prime: neighbour lists, forces of the start (a start deeper than the guard is refused)
    for each stage:  set v, η_t (and V = v for the velocity drive); prime again (Verlet refresh)
        step in launches of ``steps_per_launch`` steps; at the window start: ∫F, ∫N, x̃ reset
        at record / sample steps: copy the state out (series, profiles, z)
    Result: stage ⟨F⟩, ⟨N⟩, μ, F_max/min, V_i; series; observables; status
"""
from __future__ import annotations

import math
import os
from typing import Optional, Sequence

import numpy as np
import taichi as ti

from .. import layout as Lo
from .. import runtime
from ..errors import ParameterError, check_positive
from ..geometry import BOX_ORIGIN, build_wall_tables
from ..integrators import (DEFAULT_DT_WITH_PAIRS, STABILITY_FACTOR, TANGENTIAL_STABILITY, TANGENTIAL_DEFAULT_FRACTION,
                           stage_steps)
from ..scene import Scene, scene_list
from . import kernels as K
from .observables import DEFAULT_BINS, Sampler, check_observables

#: skin of the neighbour lists, in units of r1: lists are rebuilt when a disc moved skin/2
DEFAULT_SKIN = 0.25
#: steps per kernel launch (taifric/bench/layer.py measured 1 vs 4 vs 16: see renders/bench/LAYER.md)
DEFAULT_STEPS_PER_LAUNCH = 4
#: quantities a layer run can record (``record=``), besides observables
RECORDABLE = ("F", "N", "X", "wall_velocity", "pull", "energy", "position", "velocity", "angle", "spin",
              "height", "contacts")
DEFAULT_OVERLAP_LIMIT = 0.9
#: spatial sorting: every this many steps the discs of each replica are reordered in memory by
#: cell (x-major), so that neighbours lie close in memory (renders/bench/LAYER.md measures it)
DEFAULT_SORT_EVERY = 4000
#: below this N the state fits the cache anyway: no sorting
SORT_FROM = 500
#: "discs" (march: a replica's discs over the threads) from this N on for fewer replicas than threads
#: on the CPU, when the machine has those threads idle (``default_parallel``; always on CUDA); below it,
#: with one thread, and for as many replicas as threads, "replicas" (one task per replica, the time
#: loop inside). Both give the same bits (march sums in the replicas' order), so the choice changes
#: only the speed. Measured idle, one replica, replicas on one thread against march on two. The Xeon
#: (renders/bench/LAYER-THREADS.md history, f532b51, before march's one-thread cut): 0.89/1.00/1.16/1.16x
#: at N = 3·10^3/10^4/3·10^4/10^5. The AMD VM after it (renders/bench/LAYER-TWO-THREADS.md, both paths
#: in one process, median of 3): 0.74x at 300, 1.25-1.89x from 10^3 to 10^5 (1.40x at 10^4). 10^4: won
#: on the AMD VM by 1.4x, level on the Xeon before the cut (which took 1.15-1.25x off march's time).
DISCS_PARALLEL_FROM = 10_000
PARALLEL = ("discs", "replicas")
#: kernels of discs in parallel: "march" (the CPU's: one task per thread for a whole launch, meeting at
#: spin barriers; half lists) and "step" (CUDA's: a parallel loop per phase, full lists)
DISCS_KERNELS = ("march", "step")
#: pair events (begin or end) each replica's log holds between two drains (``collisions``)
DEFAULT_MAX_EVENTS = 1 << 16
#: a bound, with a wide margin, on pair events per disc and step (a dense layer sheared at v ~ 1 has
#: about 1e-3): with the log on, a launch is cut to max_events / (this n) steps so that the log
#: does not overflow; events beyond it would be counted in ``events_lost``, never silently dropped
EVENTS_PER_DISC_STEP = 0.02
#: densest packing fraction of discs in the plane (hexagonal), for list and cell sizes
_HEX = math.pi / (2 * math.sqrt(3))


def default_parallel(particles: int, replicas: int, threads: int, cuda: bool, load: float) -> str:
    """The parallel mode for ``parallel=None``: "discs" on CUDA, and on the CPU for fewer replicas
    than threads (a thread idle otherwise) from N = DISCS_PARALLEL_FROM on, if the load average
    leaves the threads idle (march's tasks wait for each other at every phase: one that waits for
    a core stalls them all, several times slower than "replicas" on a busy machine, measured);
    else "replicas"."""
    if cuda:
        return "discs"
    idle = load <= runtime.available_cores() - threads + 0.5
    return "discs" if replicas < threads and particles >= DISCS_PARALLEL_FROM and idle else "replicas"


def _same(scenes, names):
    for name in names:
        vals = {str(getattr(s, name)) for s in scenes}
        if len(vals) > 1:
            raise ParameterError(name, f"differs between replicas ({sorted(vals)})",
                                 "one value per ensemble (compiled in or shared); run separate ensembles")


def layer_stability_limit(scene: Scene) -> float:
    """Largest accepted dt (Verlet): 0.32 sqrt(m_min / 2K) for the lightest pair, and 3/4 of
    the tangential-damping limit (integrators.TANGENTIAL_STABILITY) of the lightest disc."""
    radii = scene.radii_array()
    m = 4.0 * radii.min() ** 2
    limit = STABILITY_FACTOR["verlet"] * math.sqrt(m / 2.0 / scene.stiffness)
    rate = max(scene.eta_t) * (1.0 / m + (2.0 / m if scene.rotation else 0.0))
    if rate > 0:
        limit = min(limit, 0.75 * TANGENTIAL_STABILITY["verlet"] / rate)
    return limit


def layer_default_dt(scene: Scene) -> float:
    dt = DEFAULT_DT_WITH_PAIRS["verlet"]
    radii = scene.radii_array()
    dt = min(dt, DEFAULT_DT_WITH_PAIRS["verlet"] * radii.min() / scene.particle_radius)
    rate = max(scene.eta_t) * (1.0 / (4 * radii.min() ** 2)) * (3.0 if scene.rotation else 1.0)
    if rate > 0:
        dt = min(dt, TANGENTIAL_DEFAULT_FRACTION * TANGENTIAL_STABILITY["verlet"] / rate)
    return dt


class LayerSimulation:
    """Many discs per replica (N up to 10^5), velocity Verlet, any Protocol.

    scenes: a Scene or a list (model choices and radii shared). dt: default 2.5e-4 (the
    small-N engine's Verlet default, scaled by r_min/r1). record: names from ``RECORDABLE``
    every ``record_every`` time units. observe: names from observables.OBSERVABLES, sampled
    every ``sample_every`` time units in each stage's window (default 100 samples per window).
    skin: neighbour-list skin in units of r1. steps_per_launch: steps per kernel launch.
    collisions: log pair contact events (begin / end), as the small engine's ``collisions``
    (``Result.events``: (t, pair index, ±1), t at the end of the step that saw the change);
    max_events: events a replica holds between two drains. parallel: "replicas" (one task
    per replica, half neighbour lists) or "discs" (a replica's discs spread over the threads);
    discs_kernel: how discs in parallel run, "march" (the CPU's default: one task per thread for
    a whole launch, half lists, bit for bit the replicas' numbers on any number of threads) or
    "step" (CUDA's: a parallel loop per phase, full lists: bit for bit the replicas' numbers
    without tangential forces, to round-off with them).
    sort_every: reorder the discs in memory by cell at step 0 and every this many steps (0: never; default
    ``DEFAULT_SORT_EVERY`` from N = ``SORT_FROM`` on). Sorting changes only the order of the
    force sums (round-off); every output is in the discs' own order.
    """

    integrator = "verlet"

    def __init__(self, scenes, protocol, dt: Optional[float] = None, record: Sequence[str] = (),
                 record_every: Optional[float] = None, observe: Sequence[str] = (),
                 sample_every: Optional[float] = None, bins: int = DEFAULT_BINS,
                 skin: float = DEFAULT_SKIN, steps_per_launch: int = DEFAULT_STEPS_PER_LAUNCH,
                 overlap_limit: float = DEFAULT_OVERLAP_LIMIT, collisions: bool = False,
                 parallel: Optional[str] = None, sort_every: Optional[int] = None,
                 max_events: int = DEFAULT_MAX_EVENTS, discs_kernel: Optional[str] = None):
        runtime.ensure_init()
        scenes = scene_list(scenes)
        _same(scenes, ("particles", "drive", "rotation", "clamp", "lever", "box_length", "wall_period",
                       "upper_wall_period", "particle_radius", "wall_radius", "radii", "polydispersity"))
        if len({s.normal_load is None for s in scenes}) > 1:
            raise ParameterError("normal_load", "set in some replicas only", "all or none")
        radii = scenes[0].radii_array()
        for s in scenes[1:]:
            if not np.array_equal(s.radii_array(), radii):
                raise ParameterError("radii", "differ between replicas (polydispersity drawn from another seed)",
                                     "one seed for the radii of an ensemble")
        first = scenes[0]
        self.scenes = scenes
        self.protocol = protocol
        self.dt = layer_default_dt(first) if dt is None else dt
        check_positive("dt", self.dt)
        limit = min(layer_stability_limit(s) for s in scenes)
        if self.dt > limit:
            raise ParameterError("dt", f"{self.dt} above the stability limit of verlet for the stiffest "
                                 "contact", f"(0, {limit:.4g}]")
        check_positive("skin", skin)
        check_positive("overlap_limit", overlap_limit)
        if int(steps_per_launch) != steps_per_launch or not 1 <= steps_per_launch <= 64:
            raise ParameterError("steps_per_launch", f"got {steps_per_launch!r}", "integers 1..64")
        if sort_every is None:
            sort_every = DEFAULT_SORT_EVERY if first.particles >= SORT_FROM else 0
        if int(sort_every) != sort_every or sort_every < 0:
            raise ParameterError("sort_every", f"got {sort_every!r}", "integers >= 0 (0: never sort)")
        self.sort_every = int(sort_every)
        self.record_names = tuple(record)
        for q in self.record_names:
            if q not in RECORDABLE:
                raise ParameterError("record", f"unknown quantity {q!r}", ", ".join(RECORDABLE))
        self.observe = check_observables(observe)
        if "height" in self.observe and first.normal_load is None:
            raise ParameterError("observe", "height is measured only under a normal load",
                                 "normal_load > 0, or leave height out")
        self.collisions = bool(collisions)
        if int(max_events) != max_events or not 1 <= max_events <= 1 << 26:
            raise ParameterError("max_events", f"got {max_events!r}", "integers 1..2^26 (events per replica held "
                                 "between two drains of the log)")
        self.max_events = int(max_events) if self.collisions else 1
        if self.collisions and "collisions" not in self.observe:
            self.observe = self.observe + ("collisions",)   # the rate comes with the log
        self.radii = radii
        self.n = first.particles
        self.box_length = first.length
        self.r_max = float(radii.max())
        self.r_min = float(radii.min())
        self.skin = float(skin) * first.particle_radius
        self.overlap_limit = overlap_limit
        self.cutoff = 2 * self.r_max + self.skin
        if self.n > 1 and self.box_length < 2 * self.cutoff:
            raise ParameterError("box_length", f"{self.box_length} shorter than twice the list reach "
                                 f"2 (2 r_max + skin) = {2 * self.cutoff:.4g}", f">= {2 * self.cutoff:.4g}")
        lower, upper = first.walls()
        tables = build_wall_tables(lower, upper, self.box_length, reach=self.r_max + 0.05)
        if not tables["regular"]:
            raise ParameterError("walls", "irregular walls", "evenly spaced equal semicircles (many-disc engine)")
        self.geom = tables["geom"]
        if np.any(np.floor(2 * self.geom[:, 3] / self.geom[:, 0]) + 1 > K.WALL_SLOTS):
            raise ParameterError("radii", f"r_max = {self.r_max:.4g} reaches more than {K.WALL_SLOTS} semicircles "
                                 "of a wall", "smaller discs (r_max + r2 < 1.45 wall periods)")
        # lists and cells: sized from the densest packing of the smallest discs in reach
        reach = self.cutoff + self.r_min
        self.max_neighbours = int(math.ceil(_HEX * (reach / self.r_min) ** 2 * 1.15)) + 2
        self.n_cells_x = max(1, int(self.box_length // self.cutoff))
        self.cell_x = self.box_length / self.n_cells_x
        self.y_grid = max(s.height for s in scenes) * (2.0 if first.normal_load is not None else 1.0)
        self.n_cells_y = max(1, int(self.y_grid // self.cutoff))
        self.cell_y = self.y_grid / self.n_cells_y
        side = max(self.cell_x, self.cell_y) + 2 * self.r_min
        self.cell_capacity = int(math.ceil(_HEX * side * side / (math.pi * self.r_min ** 2) * 1.15)) + 2
        if first.normal_load is not None:
            self.cell_capacity *= 2  # the top row also holds discs above the grid
        tangential = any(s.kt > 0 or max(s.eta_t) > 0 for s in scenes)
        self.steps_per_launch = int(steps_per_launch)
        cuda = runtime.settings()["arch"] == "cuda"
        if parallel is None:
            threads = runtime.settings()["threads"] or runtime.available_cores()
            parallel = default_parallel(self.n, len(scenes), threads, cuda, os.getloadavg()[0])
        if parallel not in PARALLEL:
            raise ParameterError("parallel", f"unknown mode {parallel!r}", ", ".join(PARALLEL))
        self.parallel = parallel
        if discs_kernel is None:
            discs_kernel = "step" if cuda else "march"
        if discs_kernel not in DISCS_KERNELS or (cuda and discs_kernel == "march"):
            raise ParameterError("discs_kernel", f"got {discs_kernel!r}" + (" on CUDA" if cuda else ""),
                                 "step on CUDA; march or step on the CPU")
        self.discs_kernel = discs_kernel
        #: discs in parallel by ``march``: its tasks, one per thread (no more than Taichi's pool has
        #: threads: each task waits for all the others at its barriers; no more than the cores this
        #: process may use: a task that waits for a core stalls the others); 0: not march
        pool = ti.lang.impl.current_cfg().cpu_max_num_threads
        self.tasks = min(pool, runtime.available_cores()) if parallel == "discs" and discs_kernel == "march" else 0
        self.features = K.LayerFeatures(
            drive=first.drive, load=first.normal_load is not None, tangential=tangential,
            rotation=bool(first.rotation), clamp=bool(first.clamp), contact_lever=first.lever == "contact",
            track="collisions" in self.observe, collisions=self.collisions,
            half_list=parallel == "replicas" or self.tasks > 0, lower_lists=self.tasks > 0,
            steps_per_launch=self.steps_per_launch,
            max_neighbours=self.max_neighbours, cell_capacity=self.cell_capacity)
        self._kernels = K.build(self.features)
        self._single = K.build(K.LayerFeatures(**{**self.features.__dict__, "steps_per_launch": 1}))
        self._pack(record_every, sample_every, bins)
        #: what rebuilds this run (checkpoint.load_checkpoint: LayerSimulation(scenes, protocol, **settings));
        #: cadences as resolved here, so that a resumed run with a longer t_end keeps them
        self.settings = dict(engine="layer", dt=self.dt, record=list(self.record_names),
                             record_every=self.rec_every * self.dt if self.rec_every else None,
                             observe=list(self.observe),
                             sample_every=self.sample_every * self.dt if self.sample_every else None,
                             bins=int(bins), skin=float(skin), steps_per_launch=self.steps_per_launch,
                             overlap_limit=float(overlap_limit), parallel=self.parallel, sort_every=self.sort_every,
                             collisions=self.collisions, max_events=self.max_events,
                             discs_kernel=self.discs_kernel)
        self._prime()
        ctl = self.a_ctl.to_numpy()
        ctl[:, K.C_BEGINS] = 0  # contacts of the start are not collisions
        ctl[:, K.C_EVENTS] = 0
        self.a_ctl.from_numpy(ctl)
        deep = self.wall[:, K.W_DEEP]
        limit = overlap_limit * self.r_min
        bad = np.nonzero(deep > limit)[0]
        if bad.size:
            r = int(bad[0])
            raise ParameterError("height", f"replica {r} (h = {scenes[r].height}) starts with an overlap of "
                                 f"{deep[r]:.3g} > {limit:.3g} = overlap_limit r_min: the discs do not fit",
                                 "a larger h, or other initial positions")

    # ------------------------------------------------------------------ packing
    def _pack(self, record_every, sample_every, bins):
        scenes = self.scenes
        R, n = len(scenes), self.n
        n_sched = max(max(len(s.velocity), len(s.eta_t)) for s in scenes)
        stages = self.protocol.stages(n_sched)
        steps = stage_steps(stages, self.dt, Lo.MAX_STEPS)
        self.stage_steps = steps
        self.stage_times = steps * self.dt
        self.n_steps = int(steps[-1, 2])
        S = len(stages)
        fp = np.float64 if runtime.precision() == "f64" else np.float32
        self.fp = fp
        self.sched = np.zeros((R, S, 2))
        ps = np.zeros((R, n, K.NPS), fp)
        wall = np.zeros((R, K.NW), fp)
        params = np.zeros((R, K.NWALL - K.NW), fp)
        for r, s in enumerate(scenes):
            for name, col in (("velocity", 0), ("eta_t", 1)):
                vals = getattr(s, name)
                if len(vals) not in (1, S):
                    raise ParameterError(name, f"{len(vals)} schedule values for {S} stages", f"1 or {S}")
                self.sched[r, :, col] = np.broadcast_to(vals, (S,))
            pos, vel, ang, spin, X0, V0 = s.initial_state()
            ps[r, :, K.PX], ps[r, :, K.PY] = pos[:, 0], pos[:, 1]
            ps[r, :, K.VX], ps[r, :, K.VY] = vel[:, 0], vel[:, 1]
            ps[r, :, K.TH], ps[r, :, K.OM] = ang, spin
            wall[r, K.W_X] = X0
            wall[r, K.W_V] = V0 if s.drive != "velocity" else s.velocity[0]
            wall[r, K.W_H] = s.height
            wall[r, K.W_FMAX], wall[r, K.W_FMIN] = -1e300, 1e300
            params[r, :10] = (s.stiffness, s.damping, s.kt, s.upper_offset, s.force, s.wall_mass, s.spring,
                              s.normal_load or 0.0, s.velocity[0], s.eta_t[0])
        body = np.stack([self.radii, 4 * self.radii ** 2, 2 * self.radii ** 4], axis=1)
        ps[:, :, K.RAD], ps[:, :, K.MASS], ps[:, :, K.INER] = body[:, 0], body[:, 1], body[:, 2]
        geom = self.geom
        params[:, K.P_PERIOD0 - K.NW:K.P_REACH1 - K.NW + 1] = [geom[0, 0], geom[0, 1], geom[0, 3],
                                                              geom[1, 0], geom[1, 1], geom[1, 3]]
        wall = np.concatenate([wall, params], axis=1)
        Kn, MW = self.max_neighbours, K.WALL_SLOTS
        C = self.n_cells_x * self.n_cells_y
        tang = self.features.tangential
        f = ti.f64 if fp is np.float64 else ti.f32
        self.a_ps = ti.ndarray(f, (R, n, K.NPS))
        self.a_ps.from_numpy(ps)
        # lists: Kn entries, the count, pair contacts; march's lower lists: Kn entries and their count
        self.a_nb = ti.ndarray(ti.i32, (2, R, n, 2 * Kn + 3 if self.features.lower_lists else Kn + 2))
        self.a_nx = ti.ndarray(f, (2, R, n, Kn, 2) if tang else (1, 1, 1, 1, 2))
        self.a_wx = ti.ndarray(f, (R, n, 2, MW, 3) if tang else (1, 1, 2, MW, 3))
        if tang:
            wx = np.zeros((R, n, 2, MW, 3), fp)
            wx[..., 0] = K.NO_KEY
            self.a_wx.from_numpy(wx)
        # two cell buffers: discs in parallel bin a step into the buffer of its parity (kernels.step)
        self.a_cells = ti.ndarray(ti.i32, (R, 2 * C, self.cell_capacity + 1))
        self.a_wall = ti.ndarray(f, (R, K.NWALL))
        self.a_wall.from_numpy(wall.astype(fp))
        self.a_ctl = ti.ndarray(ti.i32, (R, K.NC))
        self.a_ev = ti.ndarray(f, (R, self.max_events, 4))   # pair events of the launch (collisions)
        # march: arrivals of its tasks at barriers in this launch, walls moved (kernels.march)
        self.a_sync = ti.ndarray(ti.i32, (K.SYNC_SPINS + K.NSPIN * max(self.tasks, 1),))
        # march: the pairs one task evaluated for another's discs (kernels.export_pairs)
        self.a_pe = ti.ndarray(f, (R, n, Kn, K.NPE) if self.features.lower_lists else (1, 1, 1, K.NPE))
        # march: each task's segment lists (exporters, importers, upper-wall forces; kernels.ML_EXPORTERS)
        rows = n + self.tasks if self.tasks else 1
        self.a_ml = ti.ndarray(ti.i32, (R if self.tasks else 1, rows, K.NML))
        self.a_mf = ti.ndarray(f, (R if self.tasks else 1, rows, 2))
        #: the log so far, per replica: arrays [E, 3] (t, pair index, +1 begin / -1 end), as the small engine's
        self._event_chunks = [[] for _ in range(R)]
        self.events_lost = np.zeros(R, np.int64)
        for a in (self.a_nb, self.a_cells, self.a_ctl):
            a.fill(0)
        if not tang:
            self.a_nx.fill(0)
        self.body = body
        #: order[r, s]: the disc held in memory slot s of replica r (spatial sorting permutes slots)
        self.order = np.tile(np.arange(n), (R, 1))
        self._sorted_at = -1   # the first sort is at step 0 (a packing comes in random order)
        self.step = 0
        self.writers = []  # taifric.writers: what acts at chunk ends (run)
        self.stage = 0
        self.acc = np.full((R, S, 4 + 2 * n), np.nan)
        self.x_window = np.zeros((R, n))
        self.begins_window = np.zeros(R, np.int64)
        self.collision_rate = np.full((R, S), np.nan)
        # records and samples
        self.rec_every = 0
        if self.record_names:
            every = record_every if record_every is not None else max(self.dt, self.n_steps * self.dt / 2000)
            check_positive("record_every", every)
            self.rec_every = max(1, int(round(every / self.dt)))
        self._records = {q: [] for q in self.record_names}
        self._record_times = []
        self.sampler = None
        self.sample_every = 0
        if set(self.observe) & {"profiles", "coordination"}:
            window = float(np.min(steps[:, 2] - steps[:, 1]))
            every = sample_every if sample_every is not None else max(self.dt, window * self.dt / 100)
            check_positive("sample_every", every)
            self.sample_every = max(1, int(round(every / self.dt)))
            self.sampler = Sampler(R, S, self.box_length, self.y_grid, bins)
        self.wall = wall
        self._last_observed = -1

    def _args(self):
        return (self.a_ps, self.a_nb, self.a_nx, self.a_wx, self.a_cells, self.a_wall, self.a_ctl, self.a_ev,
                self.box_length, self.cell_x, self.n_cells_x, self.cell_y, self.n_cells_y, self.skin)

    def _prime(self):
        self._kernels["prime"](*self._args())
        self.wall = self.a_wall.to_numpy()

    # ------------------------------------------------------------------ running
    def _set_stage(self, k: int):
        self.stage = k
        wall = self.a_wall.to_numpy()
        wall[:, K.P_V] = self.sched[:, k, 0]
        wall[:, K.P_ETAT] = self.sched[:, k, 1]
        if self.scenes[0].drive == "velocity":
            wall[:, K.W_V] = self.sched[:, k, 0]
        self.a_wall.from_numpy(wall)
        if k > 0 or self.step > 0:
            self._prime()   # Verlet refresh: accelerations of the state with the stage's values

    def _window(self, k: int, on: bool):
        wall = self.a_wall.to_numpy()
        ctl = self.a_ctl.to_numpy()
        ps = self._discs()
        if on:
            wall[:, K.W_IF] = wall[:, K.W_IN] = 0.0
            wall[:, K.W_FMAX], wall[:, K.W_FMIN] = -1e300, 1e300
            self.x_window = ps[:, :, K.PX].astype(np.float64)
            self.begins_window = ctl[:, K.C_BEGINS].astype(np.int64)
            ctl[:, K.C_WINDOW] = 1
        else:
            t = (self.stage_steps[k, 2] - self.stage_steps[k, 1]) * self.dt
            ok = ctl[:, K.C_STATUS] == K.STATUS_OK
            self.acc[:, k, 0] = np.where(ok, wall[:, K.W_IF] / t, np.nan)
            self.acc[:, k, 1] = np.where(ok, wall[:, K.W_IN] / t, np.nan)
            self.acc[:, k, 2] = np.where(ok, wall[:, K.W_FMAX], np.nan)
            self.acc[:, k, 3] = np.where(ok, wall[:, K.W_FMIN], np.nan)
            self.acc[:, k, 4:4 + self.n] = self.x_window
            self.acc[:, k, 4 + self.n:] = np.where(ok[:, None], (ps[:, :, K.PX] - self.x_window) / t, np.nan)
            if self.features.track:   # counted only when asked (observe "collisions", or the log): NaN otherwise
                self.collision_rate[:, k] = np.where(ok, (ctl[:, K.C_BEGINS] - self.begins_window) / (t * self.n),
                                                     np.nan)
            ctl[:, K.C_WINDOW] = 0
        self.a_wall.from_numpy(wall)
        self.a_ctl.from_numpy(ctl)

    def _observe(self):
        s = self.step
        if s == self._last_observed:
            return
        self._last_observed = s
        need_rec = self.rec_every and s % self.rec_every == 0
        k = self.stage
        in_window = self.stage_steps[k, 1] <= s < self.stage_steps[k, 2]
        need_sample = self.sampler is not None and in_window and s % self.sample_every == 0 \
            and s > self.stage_steps[k, 1]
        if not (need_rec or need_sample):
            return
        ps = self._discs()
        contacts = self._contacts()
        wall = self.a_wall.to_numpy()
        running = self.a_ctl.to_numpy()[:, K.C_STATUS] == K.STATUS_OK
        if need_sample:
            self.sampler.add(k, ps[:, :, K.PY], ps[:, :, K.VX], contacts, running)
        if need_rec:
            self._record_times.append(s * self.dt)
            m = self.body[:, 1]
            for q in self.record_names:
                if q == "F":
                    v = wall[:, [K.W_F]]
                elif q == "N":
                    v = wall[:, [K.W_N]]
                elif q == "X":
                    v = wall[:, [K.W_X]]
                elif q == "wall_velocity":
                    v = wall[:, [K.W_V]]
                elif q == "pull":
                    v = wall[:, [K.W_P]]
                elif q == "height":
                    v = wall[:, [K.W_H]]
                elif q == "energy":
                    kinetic = 0.5 * (m * (ps[:, :, K.VX] ** 2 + ps[:, :, K.VY] ** 2)
                                     + self.body[:, 2] * ps[:, :, K.OM] ** 2).sum(axis=1)
                    v = (kinetic + ps[:, :, K.EL].sum(axis=1))[:, None]
                elif q == "position":
                    v = ps[:, :, [K.PX, K.PY]].reshape(len(ps), -1)
                elif q == "velocity":
                    v = ps[:, :, [K.VX, K.VY]].reshape(len(ps), -1)
                elif q == "angle":
                    v = ps[:, :, K.TH]
                elif q == "spin":
                    v = ps[:, :, K.OM]
                else:  # contacts
                    v = contacts.astype(float)
                self._records[q].append(np.array(v, np.float64))

    def _next_event(self) -> int:
        """The next step at which Python must look: stage or window boundary, record or sample."""
        s = self.step
        cands = [self.n_steps]
        for a, b, c in self.stage_steps:
            cands += [x for x in (a, b, c) if x > s]
        if self.rec_every:
            cands.append((s // self.rec_every + 1) * self.rec_every)
        if self.sample_every:
            cands.append((s // self.sample_every + 1) * self.sample_every)
        if self.sort_every:
            cands.append((s // self.sort_every + 1) * self.sort_every)
        return min(cands)

    # ------------------------------------------------------------------ spatial sorting
    def _slots_to_discs(self, a):
        """a[R, N, ...] in memory-slot order -> the discs' own order."""
        out = np.empty_like(a)
        rows = np.arange(len(a))[:, None]
        out[rows, self.order] = a
        return out

    def _discs(self):
        """ps [R, N, NPS] in the discs' own order."""
        return self._slots_to_discs(self.a_ps.to_numpy())

    def _contacts(self):
        return self._slots_to_discs(self.a_nb.to_numpy()[0, :, :, self.max_neighbours + 1])

    def _drain_events(self):
        """Move the kernels' pair events into the log: memory slots -> the discs' own pair index
        (row order (0, 1), (0, 2), ..., as the small engine's), each drain sorted by (t, pair,
        sign) so that the log does not depend on the slot order or the parallel mode."""
        if not self.collisions:
            return
        ctl = self.a_ctl.to_numpy()
        counts = ctl[:, K.C_EVENTS].astype(np.int64)
        if not counts.any():
            return
        ev = self.a_ev.to_numpy()
        n = self.n
        for r in np.nonzero(counts)[0]:
            kept = int(min(counts[r], self.max_events))
            e = ev[r, :kept].astype(np.float64)
            a = self.order[r, e[:, K.EV_I].astype(np.int64)]
            b = self.order[r, e[:, K.EV_J].astype(np.int64)]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            rows = np.stack([e[:, K.EV_T], lo * n - lo * (lo + 1) // 2 + (hi - lo - 1), e[:, K.EV_SIGN]], axis=1)
            self._event_chunks[r].append(rows[np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))])
            self.events_lost[r] += counts[r] - kept
        ctl[:, K.C_EVENTS] = 0
        self.a_ctl.from_numpy(ctl)

    def collision_events(self) -> list:
        """Pair events so far, one [E, 3] array per replica: (t, pair index, +1 begin / -1 end)."""
        return [np.concatenate(log) if log else np.zeros((0, 3)) for log in self._event_chunks]

    def sort_discs(self):
        """Reorder every replica's discs in memory by cell (x-major: column cx, then row cy; ties
        kept in the present order), with their neighbour lists (indices renamed, each list sorted
        by the new indices, its ξ and u_t carried along; a half list's pair goes to its new lower
        slot) and wall-contact history. The state is unchanged; only the order of later force
        sums differs (round-off). Each replica by its own state alone: replicas stay independent."""
        self._drain_events()   # the log maps slots to discs through the order before the sort
        ps = self.a_ps.to_numpy()
        nb = self.a_nb.to_numpy()
        nx = self.a_nx.to_numpy() if self.features.tangential else None
        wx = self.a_wx.to_numpy() if self.features.tangential else None
        R, n = ps.shape[:2]
        Kn = self.max_neighbours
        x = ps[:, :, K.PX] - BOX_ORIGIN
        cx = np.clip(np.floor((x - self.box_length * np.floor(x / self.box_length)) / self.cell_x), 0,
                     self.n_cells_x - 1)
        cy = np.clip(np.floor(ps[:, :, K.PY] / self.cell_y), 0, self.n_cells_y - 1)
        slot = np.argsort(cx * self.n_cells_y + cy, axis=1, kind="stable")   # new slot s <- old slot[s]
        rows = np.arange(R)[:, None]
        renamed = np.empty_like(slot)
        renamed[rows, slot] = np.arange(n)[None, :]                           # old slot -> new slot
        ps = ps[rows, slot]
        if self.features.half_list:
            contacts = nb[0, :, :, Kn + 1][rows, slot]                        # pair contacts per disc
            self._rename_half_lists(nb, nx, renamed)
            nb[0, :, :, Kn + 1] = contacts
            if self.features.lower_lists:
                self._lower_lists(nb)
        else:
            lists = nb[0][rows, slot]                                         # [R, N, K + 2]
            count = lists[:, :, Kn]
            entries = lists[:, :, :Kn]
            used = np.arange(Kn)[None, None, :] < count[:, :, None]
            j = np.where(used, entries // 2, 0)
            new_j = renamed[rows[:, :, None], j]
            key = np.where(used, new_j, np.iinfo(np.int32).max)
            by = np.argsort(key, axis=2, kind="stable")
            entries = np.where(used, 2 * new_j + entries % 2, 0)
            lists[:, :, :Kn] = np.take_along_axis(entries, by, axis=2)
            nb[0] = lists
            if nx is not None:
                hist = nx[0][rows, slot]                                      # [R, N, K, 2]
                nx[0] = np.take_along_axis(hist, by[..., None], axis=2)
        self.a_nb.from_numpy(nb)
        self.a_ps.from_numpy(ps)
        if nx is not None:
            self.a_nx.from_numpy(nx)
            self.a_wx.from_numpy(wx[rows, slot])
        self.order = self.order[rows, slot]

    def _rename_half_lists(self, nb, nx, renamed):
        """Half lists after a sort (in place): every pair (i, j > i) renamed to its new slots and
        filed under the lower one, each list sorted by the higher; ξ, u_t (a pair's scalars, the
        same seen from either side) and the contact flag go along. A list that would overflow
        stops its replica (status crowded; not expected: a half list holds at most the full one)."""
        Kn = self.max_neighbours
        R, n = nb.shape[1], nb.shape[2]
        count = nb[0, :, :, Kn]
        used = np.arange(Kn)[None, None, :] < count[:, :, None]
        r_old, i_old, a_old = np.nonzero(used)
        entry = nb[0, r_old, i_old, a_old]
        a_new, b_new = renamed[r_old, i_old], renamed[r_old, entry // 2]
        lo, hi = np.minimum(a_new, b_new), np.maximum(a_new, b_new)
        by = np.lexsort((hi, lo, r_old))
        r_of, lo, hi, flag = r_old[by], lo[by], hi[by], (entry % 2)[by]
        group = r_of * n + lo
        new_count = np.bincount(group, minlength=R * n).reshape(R, n)
        first = np.concatenate([[0], np.cumsum(new_count.ravel())[:-1]])
        rank = np.arange(len(group)) - first[group]
        fits = rank < Kn
        if not fits.all():
            ctl = self.a_ctl.to_numpy()
            ctl[np.unique(r_of[~fits]), K.C_BAD] = K.STATUS_CROWDED
            self.a_ctl.from_numpy(ctl)
        lists = np.zeros_like(nb[0])
        lists[r_of[fits], lo[fits], rank[fits]] = 2 * hi[fits] + flag[fits]
        lists[:, :, Kn] = np.minimum(new_count, Kn)
        if nx is not None:
            hist = np.zeros_like(nx[0])
            hist[r_of[fits], lo[fits], rank[fits]] = nx[0][r_old, i_old, a_old][by][fits]
            nx[0] = hist
        nb[0] = lists

    def _lower_lists(self, nb):
        """March's lower lists from the half lists (in place): nb[0, r, j, Kn + 2 + m] the m-th k < j
        (ascending) whose half list holds j, their count in nb[0, r, j, 2 Kn + 2]; as kernels.list_disc
        builds them."""
        Kn = self.max_neighbours
        R, n = nb.shape[1], nb.shape[2]
        used = np.arange(Kn)[None, None, :] < nb[0, :, :, Kn][:, :, None]
        r_of, k, a = np.nonzero(used)
        j = nb[0, r_of, k, a] // 2
        by = np.lexsort((k, j, r_of))
        r_of, j, k = r_of[by], j[by], k[by]
        group = r_of * n + j
        count = np.bincount(group, minlength=R * n).reshape(R, n)
        rank = np.arange(len(group)) - np.concatenate([[0], np.cumsum(count.ravel())[:-1]])[group]
        fits = rank < Kn
        if not fits.all():
            ctl = self.a_ctl.to_numpy()
            ctl[np.unique(r_of[~fits]), K.C_BAD] = K.STATUS_CROWDED
            self.a_ctl.from_numpy(ctl)
        nb[0, :, :, Kn + 2:] = 0
        nb[0, r_of[fits], j[fits], Kn + 2 + rank[fits]] = k[fits]
        nb[0, :, :, 2 * Kn + 2] = np.minimum(count, Kn)

    def advance(self, to_step: int):
        """Advance every replica to ``to_step``: stage changes, windows, records and samples on the way."""
        to_step = min(int(to_step), self.n_steps)
        finite = 1e300 if self.fp is np.float64 else 1e37
        limit = self.overlap_limit * self.r_min
        while self.step < to_step:
            k = self.stage
            while k < len(self.stage_steps) - 1 and self.step >= self.stage_steps[k, 2]:
                k += 1
            if self.step == self.stage_steps[k, 0] and (k != self.stage or self.step == 0):
                self._set_stage(k)
            if self.step == self.stage_steps[k, 1]:
                self._window(k, True)
            self._observe()
            if self.sort_every and self.step % self.sort_every == 0 and self.step != self._sorted_at:
                self._sorted_at = self.step
                self.sort_discs()
            target = int(min(self._next_event(), to_step))
            args = self._args() + (self.dt, limit, finite)
            most = max(1, int(self.max_events / (EVENTS_PER_DISC_STEP * self.n))) if self.collisions else 1 << 30
            while self.step < target and (self.parallel == "replicas" or self.tasks):
                count = min(target - self.step, most)
                if self.tasks:
                    self._kernels["march"](*args, count, self.tasks, self.a_sync, self.a_pe, self.a_ml, self.a_mf)
                else:
                    self._kernels["advance"](*args, count)
                self.step += count
                self._drain_events()
            since_drain = 0
            while self.step < target:
                if target - self.step >= self.steps_per_launch:
                    self._kernels["step"](*args)
                    self.step += self.steps_per_launch
                    since_drain += self.steps_per_launch
                else:
                    self._single["step"](*args)
                    self.step += 1
                    since_drain += 1
                if self.collisions and since_drain + self.steps_per_launch > most:
                    self._drain_events()
                    since_drain = 0
            self._drain_events()
            if self.step == self.stage_steps[k, 2]:
                self._window(k, False)
        if self.step == self.n_steps:
            self._observe()

    def run(self, progress: bool = False):
        """Run to the end of the protocol and return the :class:`~taifric.results.Result`:
        chunks of about a second each, ``self.writers`` (taifric.writers) at their ends, as
        ``taifric.Simulation.run`` does (progress: a ProgressBar for this run)."""
        from ..writers import ProgressBar, run_chunks

        def adapt(chunk, done, seconds):
            return int(max(100, min(chunk * 1.0 / seconds, 10 ** 7))) if seconds > 0 else chunk

        bar = ProgressBar() if progress else None
        if bar is not None:
            self.writers.append(bar)
        try:
            run_chunks(self, max(1, min(self.n_steps, 2000)), adapt)
        finally:
            if bar is not None:
                self.writers.remove(bar)
        return self.result()

    @property
    def time(self) -> float:
        return self.step * self.dt

    # ------------------------------------------------------------------ checkpoints
    #: arrays of a snapshot (taifric.checkpoint writes them by these names)
    STATE_ARRAYS = ("layer_ps", "layer_nb", "layer_nx", "layer_wx", "layer_cells", "layer_wall", "layer_ctl",
                     "layer_acc", "layer_x_window", "layer_begins_window", "layer_collision_rate", "layer_order",
                     "layer_counters", "layer_sampler", "layer_events_lost")

    @property
    def n_rec_cols(self) -> int:
        """Columns of one record row: every recorded quantity side by side."""
        return sum(self._record_width(q) for q in self.record_names) or 1

    def _record_width(self, q):
        return {"position": 2 * self.n, "velocity": 2 * self.n, "angle": self.n, "spin": self.n,
                "contacts": self.n}.get(q, 1)

    def snapshot(self):
        """Everything needed to continue bitwise (the device arrays, accumulators, the stage and
        observation counters, the sort order, records and samples so far)."""
        R = len(self.scenes)
        sampler = (np.concatenate([self.sampler.count, self.sampler.vx_sum, self.sampler.samples[:, :, None],
                                   self.sampler.contacts[:, :, None]], axis=2)
                   if self.sampler is not None else np.zeros((R, 0, 0)))
        snap = dict(layer_ps=self.a_ps.to_numpy(), layer_nb=self.a_nb.to_numpy(), layer_nx=self.a_nx.to_numpy(),
                    layer_wx=self.a_wx.to_numpy(), layer_cells=self.a_cells.to_numpy(),
                    layer_wall=self.a_wall.to_numpy(), layer_ctl=self.a_ctl.to_numpy(), layer_acc=self.acc.copy(),
                    layer_x_window=self.x_window.copy(), layer_begins_window=self.begins_window.copy(),
                    layer_collision_rate=self.collision_rate.copy(), layer_order=self.order.copy(),
                    layer_counters=np.array([self.stage, self._last_observed, self._sorted_at], np.int64),
                    layer_sampler=sampler, layer_events_lost=self.events_lost.copy())
        if self._record_times:
            rows = [np.concatenate([self._records[q][k] for q in self.record_names], axis=1)
                    for k in range(len(self._record_times))]
            records = np.stack(rows, axis=1)
            record_steps = np.rint(np.array(self._record_times) / self.dt).astype(np.int64)
        else:
            records, record_steps = np.zeros((R, 0, self.n_rec_cols)), np.zeros(0, np.int64)
        from ..simulation import Snapshot
        return Snapshot(step=self.step, arrays=snap, record_steps=record_steps, records=records,
                        events=self.collision_events())

    def restore(self, snapshot):
        """Continue from :meth:`snapshot` (a ``taifric.simulation.Snapshot`` of a run of the
        same scenes, protocol and settings)."""
        snap = snapshot.arrays
        device = (("layer_ps", self.a_ps), ("layer_nb", self.a_nb), ("layer_nx", self.a_nx), ("layer_wx", self.a_wx),
                  ("layer_cells", self.a_cells), ("layer_wall", self.a_wall), ("layer_ctl", self.a_ctl))
        host = (("layer_acc", "acc"), ("layer_x_window", "x_window"), ("layer_begins_window", "begins_window"),
                ("layer_collision_rate", "collision_rate"), ("layer_order", "order"))
        for key, arr in device:
            val = np.asarray(snap[key])
            if val.shape != tuple(arr.shape):
                raise ParameterError("checkpoint", f"array {key} has shape {val.shape}, expected {tuple(arr.shape)}",
                                     "a checkpoint of the same scenes")
        for key, arr in device:
            arr.from_numpy(np.asarray(snap[key]))
        for key, name in host:
            setattr(self, name, np.array(snap[key], dtype=getattr(self, name).dtype))
        self.stage, self._last_observed, self._sorted_at = (int(c) for c in snap["layer_counters"])
        if self.sampler is not None:
            sampler = np.asarray(snap["layer_sampler"])
            b = self.sampler.count.shape[2]
            self.sampler.count[...] = sampler[:, :, :b]
            self.sampler.vx_sum[...] = sampler[:, :, b:2 * b]
            self.sampler.samples[...] = sampler[:, :, 2 * b]
            self.sampler.contacts[...] = sampler[:, :, 2 * b + 1]
        self.step = int(snapshot.step)
        self.events_lost = np.array(snap.get("layer_events_lost", np.zeros(len(self.scenes))), np.int64)
        self._event_chunks = [[np.asarray(e, np.float64)] if len(e) else [] for e in snapshot.events]
        self._records = {q: [] for q in self.record_names}
        self._record_times = []
        if len(snapshot.record_steps):
            rec = np.asarray(snapshot.records)
            for k, st in enumerate(np.asarray(snapshot.record_steps)):
                col = 0
                for q in self.record_names:
                    w = self._record_width(q)
                    self._records[q].append(rec[:, k, col:col + w].copy())
                    col += w
                self._record_times.append(st * self.dt)
        self.wall = self.a_wall.to_numpy()

    # ------------------------------------------------------------------ state views
    def barrier_spins(self) -> np.ndarray:
        """Discs in parallel on the CPU (march): int array [tasks, len(kernels.SPIN_PHASES)], how many
        turns each task's spin loop made in the last launch while it waited for the wall (G and the
        wall's move by slot 0's task) and at the barriers after phases A, L, E and S (kernels.march):
        where a second thread loses time. Zeros with one task (and, with one replica, at task 0's wall
        wait: it moves the wall itself); an empty array without march."""
        if not self.tasks:
            return np.zeros((0, K.NSPIN), np.int64)
        counts = self.a_sync.to_numpy()[K.SYNC_SPINS:].astype(np.int64)
        return counts.reshape(self.tasks, K.NSPIN)

    def state(self) -> dict:
        """Current state as NumPy arrays: positions [R, N, 2] (x̃, y), velocities, angles, spins,
        accelerations [R, N, 2], pair contacts per disc [R, N], wall [R, NW], status [R]."""
        ps = self._discs().astype(np.float64)
        ctl = self.a_ctl.to_numpy()
        # elastic: each disc's share of the contact energy (walls; a pair's half with full lists, all of
        # it in the lower memory slot with half lists): only the sum over discs means something
        return dict(positions=ps[:, :, [K.PX, K.PY]], velocities=ps[:, :, [K.VX, K.VY]], angles=ps[:, :, K.TH],
                    spins=ps[:, :, K.OM], accelerations=ps[:, :, [K.AX, K.AY]],
                    contacts=self._contacts(), wall=self.a_wall.to_numpy(),
                    status=ctl[:, K.C_STATUS], rebuilds=ctl[:, K.C_REBUILDS], elastic=ps[:, :, K.EL])

    def pair_forces(self) -> np.ndarray:
        """Pair forces on every disc [R, N, 2] from the neighbour lists (no walls)."""
        out = np.zeros((len(self.scenes), self.n, 4), self.fp)
        self._kernels["pair_forces"](self.a_ps, self.a_nb, self.a_nx, self.a_wall, self.a_ctl, self.a_ev, out,
                                     self.box_length)
        return self._slots_to_discs(out[:, :, :2])

    def result(self):
        from ..results import Result
        R, n = len(self.scenes), self.n
        ps = self._discs().astype(np.float64)
        wall = self.a_wall.to_numpy().astype(np.float64)
        ctl = self.a_ctl.to_numpy()
        done = np.array([self.step >= e for _, _, e in self.stage_steps])
        ok = ctl[:, K.C_STATUS] == K.STATUS_OK
        acc = np.where(done[None, :, None], self.acc, np.nan)
        F, N = acc[:, :, 0], acc[:, :, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = F / N
        series = {}
        times = np.array(self._record_times)
        for q, rows in self._records.items():
            series[q] = np.stack(rows, axis=1) if rows else np.zeros((R, 0, 1))
        final = np.zeros((R, Lo.state_size(n)))
        for c, src in enumerate((K.PX, K.PY, K.VX, K.VY, K.TH, K.OM)):
            final[:, c:Lo.PARTICLE_STRIDE * n:Lo.PARTICLE_STRIDE] = ps[:, :, src]
        wb = Lo.PARTICLE_STRIDE * n
        final[:, wb + Lo.WX], final[:, wb + Lo.WV], final[:, wb + Lo.WP] = wall[:, K.W_X], wall[:, K.W_V], wall[:, K.W_P]
        observables = dict(collision_rate=self.collision_rate, rebuilds=ctl[:, K.C_REBUILDS].astype(float),
                           final_height=wall[:, K.W_H])
        if self.sampler is not None:
            observables.update(self.sampler.results())
        status = [K.STATUS_NAMES[int(s)] for s in ctl[:, K.C_STATUS]]
        return Result(
            parameters=[s.parameters() for s in self.scenes],
            run=dict(dt=float(self.dt), integrator="verlet", engine="layer", n_steps=int(self.n_steps), steps_done=int(self.step),
                     record=list(self.record_names), record_every=self.rec_every * self.dt, collisions=self.collisions,
                     overlap_limit=self.overlap_limit, skin=self.skin, steps_per_launch=self.steps_per_launch, parallel=self.parallel,
                     sort_every=self.sort_every,
                     observe=list(self.observe), precision="f64" if self.fp is np.float64 else "f32"),
            stage_times=np.array(self.stage_times, float), stage_velocity=self.sched[:, :, 0].copy(),
            stage_eta_t=self.sched[:, :, 1].copy(), stage_F_mean=F, stage_N_mean=N, stage_mu=mu,
            stage_F_max=acc[:, :, 2], stage_F_min=acc[:, :, 3], stage_V=acc[:, :, 4 + n:],
            times=times, series=series, events=self.collision_events(),
            events_lost=self.events_lost.copy(), max_overlap=wall[:, K.W_DEEP].copy(), status=status,
            stop_time=np.where(ok, np.nan, wall[:, K.W_STOP]), final_state=final, observables=observables,
            version=_version())


def _version():
    from .. import __version__
    return __version__


def layer_memory_estimate(scene: Scene, replicas: int, skin: float = DEFAULT_SKIN, collisions: bool = False) -> int:
    """Bytes a many-disc run of ``replicas`` copies of ``scene`` needs (state, lists, cells, the
    pair-event buffer with ``collisions``; records and the drained log not counted), checked
    before anything is allocated."""
    n = scene.particles
    r_min = float(scene.radii_array().min())
    reach = 2 * scene.largest_radius + skin * scene.particle_radius + r_min
    k = int(math.ceil(_HEX * (reach / r_min) ** 2 * 1.15)) + 4
    tangential = scene.kt > 0 or max(scene.eta_t) > 0
    per_disc = K.NPS * 8 * 3 + 2 * k * 4 + (2 * k * 2 * 8 + 2 * K.WALL_SLOTS * 3 * 8 if tangential else 0) + 128
    per_disc += 2 * (k + 1) * 4 + k * K.NPE * 8   # discs in parallel by march: lower lists, exported pairs
    return int(replicas) * (n * per_disc + 4096 + (DEFAULT_MAX_EVENTS * 4 * 8 if collisions else 0))
