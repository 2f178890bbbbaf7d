"""Simulation: an ensemble of scenes, a protocol, an integrator; runs the kernels in chunks.

    sim = Simulation(scenes, Protocol(t_end=2500, average_from=500), dt=2e-3)
    sim.writers.append(Checkpointer("ck.npz", trigger=Periodic(100_000)))  # optional
    result = sim.run()

The split follows HOOMD-blue: the Simulation holds the state (``state``: the arrays the
kernels advance, ``snapshot``/``restore``, ``records``, ``collision_events``) and runs the one
operation that changes it (the compiled ``advance``); writers (taifric.writers:
checkpoints, the progress bar, a paper run's progress, a cluster task's reports) read it at
the steps of their triggers (taifric.triggers) and may ask the run to stop.

    pack scenes -> per-replica arrays (params, schedules, state, contact flags)
    check the initial overlap (probe kernel) and dt against the stability limit
    run(): chunks of thousands of steps, each one kernel call; writers at chunk ends
           (the loop in pseudocode: ``Simulation.run``; one step: ARCHITECTURE.md)
    collect stage averages -> Result
"""
from __future__ import annotations

import dataclasses
import math
import sys
import warnings
from typing import Optional, Sequence

import numpy as np

from . import lanes as lane_engine
from . import layout as Lo
from . import noise
from . import runtime
from .errors import ParameterError, check_positive
from .geometry import build_wall_tables
from .integrators import (INTEGRATORS, STABILITY_FACTOR, TANGENTIAL_STABILITY, check_integrator,
                          default_dt, tangential_rate, stage_steps)
from .kernels import Features
from .scene import Scene, scene_list
from .state import EngineState

#: Default guard: a replica stops when an overlap exceeds this fraction of r1. Deep
#: confinement reaches 0.77 r1 physically (h = 1.2, a disc under a passing upper semicircle).
DEFAULT_OVERLAP_LIMIT = 0.9
DEFAULT_CHUNK_STEPS = 20000
DEFAULT_MAX_EVENTS = 4096


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What a run does in time.

    Either one stage (``t_end``, averaged over [``average_from``, t_end]; default the
    second half), or stages of ``stage_duration`` each (as many as the scenes' velocity
    or η_t schedules have, or t_end / stage_duration), each averaged after discarding
    ``stage_discard`` time units (default half a stage). Times in the paper's units.
    """

    t_end: Optional[float] = None
    stage_duration: Optional[float] = None
    stage_discard: Optional[float] = None
    average_from: Optional[float] = None

    def stages(self, n_schedule: int):
        """[(t_start, t_window, t_end)] for every stage."""
        if self.stage_duration is None:
            if n_schedule > 1:
                raise ParameterError("stage_duration", f"unset, but required with a schedule of {n_schedule} values",
                                     "> 0")
            if self.t_end is None:
                raise ParameterError("t_end", "unset, but required for a single-stage run", "> 0")
            check_positive("t_end", self.t_end)
            if self.stage_discard is not None:
                raise ParameterError("stage_discard", f"got {self.stage_discard}, but it needs stage_duration",
                                     "unset for a one-stage run (use average_from)")
            a = 0.5 * self.t_end if self.average_from is None else float(self.average_from)
            if not 0 <= a < self.t_end:
                raise ParameterError("average_from", f"{a} not inside the run", f"[0, {self.t_end})")
            return [(0.0, a, float(self.t_end))]
        check_positive("stage_duration", self.stage_duration)
        if self.average_from is not None:
            raise ParameterError("average_from", f"got {self.average_from}, not used with stages",
                                 "unset with stage_duration (use stage_discard)")
        n = n_schedule
        if self.t_end is not None:
            check_positive("t_end", self.t_end)
            k = self.t_end / self.stage_duration
            if abs(k - round(k)) > 1e-9:
                raise ParameterError("t_end", f"{self.t_end} is not a whole number of stages "
                                     f"of {self.stage_duration}", "multiples of stage_duration")
            k = int(round(k))
            if n_schedule > 1 and k != n_schedule:
                raise ParameterError("t_end", f"{self.t_end} gives {k} stages, the schedule has {n_schedule}",
                                     f"{n_schedule * self.stage_duration}")
            n = k
        d = float(self.stage_duration)
        disc = 0.5 * d if self.stage_discard is None else float(self.stage_discard)
        if not 0 <= disc < d:
            raise ParameterError("stage_discard", f"got {disc}", f"[0, {d})")
        return [(k * d, k * d + disc, (k + 1) * d) for k in range(n)]


#: Largest N of the small-N engine (its pair loop is O(N²); the many-disc engine takes more).
SMALL_ENGINE_MAX_PARTICLES = 64


def _features(scenes: Sequence[Scene], integrator: str, collisions: bool) -> Features:
    first = scenes[0]
    if any(s.many_disc for s in scenes):
        raise ParameterError("particles", f"N = {first.particles}, per-disc radii or a normal load need the "
                             "many-disc engine", f"taifric.layer.LayerSimulation (this engine: N <= "
                             f"{SMALL_ENGINE_MAX_PARTICLES}, equal radii, fixed h)")
    for name in ("particles", "drive", "rotation", "clamp", "lever", "box_length", "wall_period",
                 "upper_wall_period", "particle_radius", "wall_radius"):
        vals = {getattr(s, name) for s in scenes}
        if len(vals) > 1:
            raise ParameterError(name, f"differs between replicas ({sorted(map(str, vals))})",
                                 "one value per ensemble (compiled in); run separate ensembles")
    tangential = any(s.kt > 0 or max(s.eta_t) > 0 for s in scenes)
    return Features(integrator=integrator, drive=first.drive, pairs=first.particles > 1,
                    tangential=tangential, tangential_spring=any(s.kt > 0 for s in scenes),
                    rotation=bool(first.rotation), clamp=bool(first.clamp),
                    contact_lever=first.lever == "contact", collisions=bool(collisions),
                    noise=any(s.noise > 0 or s.spin_noise > 0 for s in scenes),
                    replica_block=1 if runtime.settings()["arch"] == "cuda" else 1024,
                    particles=first.particles)


#: Python objects per replica (the Scene, its parameter dict in the Result, JSON): measured
#: 1.4 kB with tracemalloc, taken with margin.
PYTHON_BYTES_PER_REPLICA = 4096


def memory_estimate(scene: Scene, replicas: int, n_steps: int, n_stages: int, record_columns: int = 0,
                    record_every_steps: int = 0, max_events: int = 0) -> int:
    """Bytes a run of ``replicas`` copies of ``scene`` needs: state slots, contact history,
    accumulators, records (a chunk's buffer and its copy, then joined in the Result: three
    times at the peak) and the event
    buffer, plus the Python objects of every replica. Checked before anything is allocated."""
    n = scene.particles
    semicircles = int(math.ceil(scene.length / min(scene.wall_period, scene.upper_wall_period
                                                   or scene.wall_period))) + 1
    contacts = Lo.contact_slots(n, semicircles)
    per_replica = (Lo.NSLOT * (Lo.state_size(n) * 8 + contacts * 8) + contacts * 4
                   + n_stages * (Lo.acc_size(n) * 8 + 2 * 8) + (Lo.NPARAM + Lo.NFST) * 8 + Lo.NIST * 4
                   + 2 * Lo.state_size(n) * 8 + max_events * 3 * 8 + PYTHON_BYTES_PER_REPLICA)
    if record_every_steps > 0 and record_columns > 0:
        per_replica += 3 * (n_steps // record_every_steps + 1) * record_columns * 8
    return int(replicas) * int(per_replica)


def available_memory() -> int:
    """Bytes the system can still give (MemAvailable of /proc/meminfo; else a large number)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 1 << 62


def check_memory(need: int, what: str = "replicas"):
    """Refuse, in one line, a run that needs more than 90 % of the available memory."""
    have = available_memory()
    if need > 0.9 * have:
        raise ParameterError(what, f"the run needs about {need / 2**30:.3g} GiB, "
                             f"{have / 2**30:.3g} GiB of memory are available",
                             "fewer replicas, fewer records (record_every larger) or a shorter run")


def stability_limit(scene: Scene, integrator: str) -> float:
    """Largest accepted dt: factor × sqrt(m / (2 K)) (measured: integrators.STABILITY_FACTOR),
    and 3/4 of the tangential-damping limit c / λ_t (integrators.TANGENTIAL_STABILITY).

    The pair contact (reduced mass m/2) is the stiffest; the factor was measured on runs
    where several contacts act at once, so it holds for N = 1 as well.
    """
    limit = STABILITY_FACTOR[integrator] * math.sqrt(scene.mass / 2 / scene.stiffness)
    rate = tangential_rate(scene)
    if rate > 0:  # tangential damping (with rotation: effective mass m/3)
        limit = min(limit, 0.75 * TANGENTIAL_STABILITY[integrator] / rate)
    return limit


class Simulation:
    """An ensemble of replicas advanced together by compiled kernels.

    scenes: a Scene or a list of them (one per replica; model choices must agree).
    protocol: a :class:`Protocol`. dt: time step (default: the integrator's measured
    default). integrator: "rk4-event" (default), "rk4", "verlet". record: names from
    ``layout.RECORDABLE`` to record every ``record_every`` time units. collisions:
    record particle-pair contact events. overlap_limit: guard, fraction of r1.
    lanes: "auto" (default), "on" or "off": advance W replicas per thread in SIMD lanes
    (taifric.lanes; the same bits) where the benchmark shows it faster / wherever lanes serve
    the run / never.
    """

    def __init__(self, scenes, protocol: Protocol, dt: Optional[float] = None,
                 integrator: str = "rk4-event", record: Sequence[str] = (),
                 record_every: Optional[float] = None, collisions: bool = False,
                 overlap_limit: float = DEFAULT_OVERLAP_LIMIT, event_tolerance: Optional[float] = None,
                 max_events: int = DEFAULT_MAX_EVENTS, chunk_steps: int = DEFAULT_CHUNK_STEPS,
                 lanes: str = "auto"):
        self.lanes = lane_engine.check_mode(lanes)
        runtime.ensure_init()
        scenes = scene_list(scenes)
        self.scenes = scenes
        self.integrator = check_integrator(integrator)
        default = default_dt(integrator, scenes)
        self.dt = default if dt is None else dt
        check_positive("dt", self.dt)
        limit = min(stability_limit(s, integrator) for s in scenes)
        if self.dt > limit:
            raise ParameterError("dt", f"{self.dt} above the stability limit of {integrator} "
                                 f"for the stiffest contact", f"(0, {limit:.4g}]")
        if self.dt > 1.001 * default:
            warnings.warn(f"dt = {self.dt} is above the accuracy default {default} "
                          f"of {integrator}: averages may be off (README, Choosing dt)", stacklevel=2)
        check_positive("overlap_limit", overlap_limit)
        if event_tolerance is None:  # on δ, in length units: near round-off of the precision
            event_tolerance = 1e-12 if runtime.precision() == "f64" else 1e-6
        check_positive("event_tolerance", event_tolerance)
        if int(chunk_steps) != chunk_steps or chunk_steps < 1:
            raise ParameterError("chunk_steps", f"got {chunk_steps!r}", "integers >= 1")
        self.protocol = protocol
        self.settings = dict(dt=self.dt, integrator=integrator, record=list(record),
                             record_every=record_every, collisions=bool(collisions),
                             overlap_limit=overlap_limit, event_tolerance=event_tolerance,
                             max_events=int(max_events), chunk_steps=int(chunk_steps), lanes=self.lanes)
        lower, upper = scenes[0].walls()
        self.tables = build_wall_tables(lower, upper, scenes[0].length,
                                        reach=scenes[0].particle_radius + 0.05)
        self.features = dataclasses.replace(_features(scenes, integrator, collisions),
                                            regular_walls=self.tables["regular"])
        kernels = lane_engine.build(self.features, self.lanes)  # the lanes where they serve, else build()
        self._advance, self._probe = kernels["advance"], kernels["probe"]
        self.record_names = tuple(record)
        for q in self.record_names:
            if q not in Lo.RECORDABLE:
                raise ParameterError("record", f"unknown quantity {q!r}", ", ".join(Lo.RECORDABLE))
        self.collisions = bool(collisions)
        self.max_events = int(max_events) if collisions else 1
        self.overlap_limit = overlap_limit
        self.event_tolerance = event_tolerance
        self.chunk_steps = int(chunk_steps)
        self.target_chunk_seconds = 1.0
        self.writers = []  # taifric.writers: what acts at chunk ends (Simulation.run)
        self._pack(record_every)
        self._check_start()

    # ------------------------------------------------------------------ packing
    def _pack(self, record_every):
        scenes = self.scenes
        R = len(scenes)
        first = scenes[0]
        n = first.particles
        self.n_particles = n
        self.box_length = first.length
        n_sched = {max(len(s.velocity), len(s.eta_t)) for s in scenes}
        for s in scenes:
            for name in ("velocity", "eta_t"):
                k = len(getattr(s, name))
                if k not in (1, max(n_sched)):
                    raise ParameterError(name, f"{k} schedule values, others have {max(n_sched)}",
                                         f"1 or {max(n_sched)}")
        n_sched = max(n_sched)
        stages = self.protocol.stages(n_sched)
        S = len(stages)
        if n_sched not in (1, S):
            raise ParameterError("stage_duration", f"{S} stages for a schedule of {n_sched}", f"{n_sched}")
        # stage boundaries fall on steps: rounded to the nearest step, and reported as such
        steps = stage_steps(stages, self.dt, Lo.MAX_STEPS)
        self.stage_times = steps * self.dt
        self.stage_steps = steps
        self.n_steps = int(steps[-1, 2])

        rec_cols = sum(Lo.columns(q, n) for q in self.record_names)
        rec_steps = 0
        if self.record_names:
            every = record_every if record_every is not None else max(self.dt, self.n_steps * self.dt / 2000)
            check_positive("record_every", every)
            rec_steps = max(1, int(round(every / self.dt)))
        check_memory(memory_estimate(first, R, self.n_steps, S, rec_cols, rec_steps, self.max_events))

        fp = np.float64 if runtime.precision() == "f64" else np.float32
        self.fp = fp
        tables = self.tables
        D = Lo.state_size(n)
        C = Lo.contact_slots(n, tables["max_semicircles"])
        self.y = np.zeros((R, Lo.NSLOT, D), fp)
        self.xi = np.zeros((R, Lo.NSLOT, C), fp)
        self.active = np.zeros((R, C), np.int32)
        self.params = np.zeros((R, Lo.NPARAM), fp)
        self.sched = np.zeros((R, S, 2), fp)
        for r, s in enumerate(scenes):
            self.params[r, Lo.P_HEIGHT] = s.height
            self.params[r, Lo.P_FORCE] = s.force
            self.params[r, Lo.P_WALL_MASS] = s.wall_mass
            self.params[r, Lo.P_SPRING] = s.spring
            self.params[r, Lo.P_K] = s.stiffness
            self.params[r, Lo.P_ETA] = s.damping
            self.params[r, Lo.P_KT] = s.kt
            self.params[r, Lo.P_OFFSET] = s.upper_offset
            self.params[r, Lo.P_NOISE] = s.noise
            self.params[r, Lo.P_NOISE_SPIN] = s.spin_noise
            self.sched[r, :, Lo.SCH_V] = np.broadcast_to(s.velocity, (S,))
            self.sched[r, :, Lo.SCH_ETA_T] = np.broadcast_to(s.eta_t, (S,))
            pos, vel, ang, spin, X0, V0 = s.initial_state()
            for i in range(n):
                b = Lo.PARTICLE_STRIDE * i
                self.y[r, 0, b:b + 6] = (pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1], ang[i], spin[i])
            wb = Lo.PARTICLE_STRIDE * n
            self.y[r, 0, wb + Lo.WX] = X0
            self.y[r, 0, wb + Lo.WV] = V0 if first.drive != "velocity" else s.velocity[0]
        self.noise_key = np.array([noise.stream_key(s.seed, s.stream) for s in scenes], np.int64)
        self.body = np.array([[first.particle_radius, first.mass, first.inertia]] * n, fp)
        self.tab_wall = tables["wall"].astype(fp)
        self.tab_cells = tables["cells"]
        self.tab_count = tables["cell_count"]
        self.tab_geom = tables["geom"].astype(fp)
        self.acc = np.zeros((R, S, Lo.acc_size(n)), fp)
        self.ist = np.zeros((R, Lo.NIST), np.int32)
        self.fst = np.zeros((R, Lo.NFST), fp)
        self.step = 0
        # recording
        self.rec_cols = np.full(len(Lo.RECORDABLE), -1, np.int32)
        col = 0
        self.rec_layout = {}
        for q in self.record_names:
            k = Lo.columns(q, n)
            self.rec_cols[Lo.RECORDABLE.index(q)] = col
            self.rec_layout[q] = (col, k)
            col += k
        self.n_rec_cols = max(col, 1)
        self.rec_every = rec_steps
        self._record_chunks = []  # (steps [T_k], rows [R, T_k, columns]) per chunk: records()
        self.events = np.zeros((R, self.max_events, 3), fp)
        self._event_chunks = [[] for _ in range(R)]  # per replica, per chunk: collision_events()
        self.events_lost = np.zeros(R, np.int64)
        self.state = EngineState(
            y=self.y, xi=self.xi, active=self.active, params=self.params, sched=self.sched,
            stage_steps=self.stage_steps, body=self.body, tab_wall=self.tab_wall, tab_cells=self.tab_cells,
            tab_count=self.tab_count, tab_geom=self.tab_geom, acc=self.acc, ist=self.ist, fst=self.fst,
            rec_cols=self.rec_cols, events=self.events, noise_key=self.noise_key, n_particles=n, box_length=self.box_length,
            cell_width=tables["cell_width"], dt=self.dt, rec_every=self.rec_every,
            overlap_limit=self.overlap_limit * first.particle_radius,
            finite_bound=1e300 if fp is np.float64 else 1e37, tolerance=self.event_tolerance)

    def probe(self):
        """Forces at the current state: array [R, 4] of (F, N, deepest overlap, elastic energy)."""
        out = np.zeros((len(self.scenes), 4), self.fp)
        self._probe(self.state, out)
        return out

    def _check_start(self):
        deep = self.probe()[:, 2]
        limit = self.overlap_limit * self.scenes[0].particle_radius
        bad = np.nonzero(deep > limit)[0]
        if bad.size:
            r = int(bad[0])
            raise ParameterError("height", f"replica {r} (h = {self.scenes[r].height}) starts with an overlap "
                                 f"of {deep[r]:.3g} > {limit:.3g} = overlap_limit r1: the particles do not fit",
                                 "a larger h, or other initial positions")

    # ------------------------------------------------------------------ running
    def advance(self, to_step: int):
        """Advance every replica to step ``to_step`` (one kernel call; records copied out)."""
        to_step = min(int(to_step), self.n_steps)
        if to_step <= self.step:
            return
        if self.rec_every:
            first = -(-self.step // self.rec_every)
            last = -(-to_step // self.rec_every)
            rows = last - first
            rec = np.zeros((len(self.scenes), max(rows, 1), self.n_rec_cols), self.fp)
        else:
            first, rows = 0, 0
            rec = np.zeros((1, 1, 1), self.fp)
        self.ist[:, Lo.I_EVENTS] = 0
        self._advance(self.state, self.step, to_step, rec, first)
        if rows > 0:
            self._record_chunks.append((np.arange(first, first + rows) * self.rec_every, rec[:, :rows].copy()))
        if self.collisions:
            for r in range(len(self.scenes)):
                k = int(self.ist[r, Lo.I_EVENTS])
                kept = min(k, self.max_events)
                if kept:
                    self._event_chunks[r].append(self.events[r, :kept].copy())
                self.events_lost[r] += k - kept
        self.step = to_step

    def use_features(self, features: Features):
        """Run with the compiled kernel of ``features``: a cluster task (a slice of an
        ensemble) uses its whole ensemble's, so every replica gives the same bits."""
        self.features = features
        kernels = lane_engine.build(features, self.lanes)
        self._advance, self._probe = kernels["advance"], kernels["probe"]

    def run(self, progress: bool = False, client=None):
        """Run to the end of the protocol and return the :class:`~taifric.results.Result`.

        Here, in pseudocode (one step of the kernel: ARCHITECTURE.md, "One time step"):

            for each writer in self.writers: writer.start(self)
            while step < n_steps and no writer asked to stop:
                end = min(step + chunk, n_steps, the next step of every writer's trigger)
                advance(end)          # one kernel call, all replicas; this chunk's records
                                      # and collision events copied out
                chunk = the length that takes about target_chunk_seconds of wall time
                for each writer whose trigger accepts step: writer.write(self)  # True: stop
            for each writer: writer.finish(self)     # also when stopped or on an error
            return Result(self)

        Writers act after a chunk, never at the step a run starts from; where chunks end
        changes no bit. A stopped run returns its Result as it stands (``step < n_steps``).

        progress: add a :class:`~taifric.writers.ProgressBar` for this run. client: a
        ``dask.distributed.Client``: the replicas run as tasks on its workers
        (``taifric.cluster.run_simulation``; the same Result, bitwise; ``self`` is not
        advanced; the writers get a ``ClusterProgress``). Default: the client that
        ``taifric.cluster.activate`` set (the CLI's ``--workers``/``--scheduler``), else none:
        this process runs it.
        """
        if client is None:
            cluster = sys.modules.get("taifric.cluster")
            client = cluster.active_client() if cluster is not None else None
        if client is not None:
            from . import cluster
            if cluster.active_client() is client:
                return cluster.run_active(self, progress=progress)
            return cluster.run_simulation(self, client, progress=progress)
        if not progress:
            return self.run_in_process()
        from .writers import ProgressBar
        bar = ProgressBar()
        self.writers.append(bar)
        try:
            return self.run_in_process()
        finally:
            self.writers.remove(bar)

    def run_in_process(self):
        """:meth:`run` in this process even when a cluster client is active (a cluster task)."""
        from .writers import run_chunks

        def adapt(chunk, done, seconds):
            if done and seconds > 0:
                return int(min(max(done * self.target_chunk_seconds / seconds, 1000), 50 * self.chunk_steps))
            return chunk

        run_chunks(self, min(self.chunk_steps, 2000), adapt)
        return self.result()

    @property
    def time(self) -> float:
        return self.step * self.dt

    def result(self):
        from .results import Result
        return Result.from_simulation(self)

    # ------------------------------------------------------------------ public state
    def records(self):
        """(steps [T] int64, rows [R, T, columns]) of every record taken so far; the columns
        of each quantity: ``rec_layout[name] = (first column, count)``. Empty: T = 0."""
        if not self._record_chunks:
            return np.zeros(0, np.int64), np.zeros((len(self.scenes), 0, self.n_rec_cols))
        return (np.concatenate([steps for steps, _ in self._record_chunks]),
                np.concatenate([rows for _, rows in self._record_chunks], axis=1))

    def collision_events(self) -> list:
        """Collision events so far, one [E, 3] array per replica: (t, pair index, +1 begin / -1 end)."""
        return [np.concatenate(log) if log else np.zeros((0, 3)) for log in self._event_chunks]

    #: the arrays of the run's state that a snapshot holds (the rest is rebuilt from the scenes)
    STATE_ARRAYS = ("y", "xi", "active", "acc", "ist", "fst", "events_lost")

    def snapshot(self) -> "Snapshot":
        """Everything needed to continue bitwise: state, accumulators, step, records and events so far."""
        steps, rows = self.records()
        return Snapshot(step=self.step, arrays={k: getattr(self, k).copy() for k in self.STATE_ARRAYS},
                        record_steps=steps, records=rows, events=self.collision_events())

    def restore(self, snap: "Snapshot"):
        """Continue from ``snap`` (of a Simulation of the same scenes, protocol and settings)."""
        for k in self.STATE_ARRAYS:
            cur = getattr(self, k)
            val = np.asarray(snap.arrays[k])
            if val.shape != cur.shape:
                raise ParameterError("checkpoint", f"array {k} has shape {val.shape}, expected {cur.shape}",
                                     "a checkpoint of the same scenes")
            cur[...] = val
        self.step = int(snap.step)
        steps = np.asarray(snap.record_steps)
        self._record_chunks = [(steps, np.asarray(snap.records))] if len(steps) else []
        self._event_chunks = [[np.asarray(e)] if len(e) else [] for e in snap.events]


@dataclasses.dataclass
class Snapshot:
    """A run's state at one step (:meth:`Simulation.snapshot`): what a checkpoint holds."""

    step: int
    arrays: dict               # Simulation.STATE_ARRAYS: name -> array
    record_steps: np.ndarray   # [T] int64 steps of the records so far
    records: np.ndarray        # [R, T, columns] (Simulation.rec_layout)
    events: list               # [E, 3] collision events so far, per replica
