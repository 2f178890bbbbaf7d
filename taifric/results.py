"""Results: stage averages, time series and collision events as named NumPy arrays.

Units: forces in the paper's force units (K δ), times in the paper's time units,
velocities in wall periods per time unit. Shapes: R replicas, S stages, N particles,
T records.
"""
from __future__ import annotations

import json
import os
import tempfile

import numpy as np

from . import layout as Lo
from .errors import ParameterError

FORMAT = "taifric-result-1"


def _version():
    from . import __version__
    return __version__


class Result:
    """What a run produced.

    Stage arrays [R, S]: ``stage_F_mean`` ⟨F⟩, ``stage_N_mean`` ⟨N⟩, ``stage_mu`` ⟨F⟩/⟨N⟩,
    ``stage_F_max`` / ``stage_F_min`` (extremes of F in the window), ``stage_V`` [R, S, N]
    mean particle velocities from the unwrapped x̃; ``stage_velocity`` [R, S] the wall
    velocity v of each stage, ``stage_times`` [S, 3] (t_start, t_window, t_end).
    Properties ``F_mean``, ``N_mean``, ``mu``, ``V`` are those of the last stage.
    ``series[name]`` [R, T, k] with ``times`` [T]; ``events[r]`` [E, 3] rows
    (t, pair index, +1 begin / -1 end); ``status[r]`` "ok" or why the replica stopped,
    ``stop_time[r]``; ``max_overlap[r]`` the deepest overlap δ seen (in length units).
    ``stage_temperature`` [R, S]: kinetic temperature k T of the window, the velocity
    variance about each particle's drift per translational degree of freedom,
    (1/2N) Σ_i m (⟨v_x,i²⟩ − V_i² + ⟨v_y,i²⟩) (energy units; taifric.noise).
    """

    def __init__(self, **fields):
        self.__dict__.update(fields)
        if "stage_temperature" not in fields and "stage_F_mean" in fields:
            # an engine (or a file) that does not measure it: NaN, never a missing field
            self.stage_temperature = np.full(np.shape(fields["stage_F_mean"]), np.nan)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_simulation(cls, sim):
        R = len(sim.scenes)
        n = sim.n_particles
        acc = sim.acc.astype(np.float64)
        done = np.zeros((R, len(sim.stage_steps)), bool)
        for k, (_, _, end) in enumerate(sim.stage_steps):
            done[:, k] = sim.step >= end
        ok = sim.ist[:, Lo.I_STATUS] == Lo.STATUS_OK
        valid = done & ok[:, None]
        # a replica that stopped keeps the stages it finished
        stop_step = np.where(ok, np.inf, sim.ist[:, Lo.I_STOP_STEP])
        for k, (_, _, end) in enumerate(sim.stage_steps):
            valid[:, k] |= done[:, k] & (stop_step >= end)
        nan = np.where(valid, 1.0, np.nan)
        F = acc[:, :, Lo.A_F] * nan
        N = acc[:, :, Lo.A_N] * nan
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = F / N
        window = np.array([(end - start) * sim.dt for _, start, end in sim.stage_steps], float)
        V = acc[:, :, Lo.acc_velocity(n):Lo.acc_velocity(n) + n]
        mass = sim.body[:, 1].astype(np.float64)
        temperature = ((acc[:, :, Lo.A_KX] + acc[:, :, Lo.A_KY]) / window
                       - (mass * V ** 2).sum(axis=2)) / (2 * n) * nan
        series = {}
        times = np.zeros(0)
        record_steps, rows = sim.records()
        if len(record_steps):
            rec = rows.astype(np.float64, copy=False)
            times = record_steps * sim.dt
            for q, (c, k) in sim.rec_layout.items():
                series[q] = rec[:, :, c:c + k]
        events = [e.astype(np.float64) for e in sim.collision_events()]
        status = [Lo.STATUS_NAMES[int(s)] for s in sim.ist[:, Lo.I_STATUS]]
        return cls(
            parameters=[s.parameters() for s in sim.scenes],
            run=dict(dt=sim.dt, integrator=sim.integrator, n_steps=sim.n_steps, steps_done=sim.step,
                     record=list(sim.record_names), record_every=sim.rec_every * sim.dt,
                     collisions=sim.collisions, overlap_limit=sim.overlap_limit,
                     precision="f64" if sim.fp is np.float64 else "f32"),
            stage_times=np.array(sim.stage_times, float),
            stage_velocity=sim.sched[:, :, Lo.SCH_V].astype(np.float64),
            stage_eta_t=sim.sched[:, :, Lo.SCH_ETA_T].astype(np.float64),
            stage_F_mean=F, stage_N_mean=N, stage_mu=mu,
            stage_F_max=acc[:, :, Lo.A_FMAX] * nan, stage_F_min=acc[:, :, Lo.A_FMIN] * nan,
            stage_V=V * nan[:, :, None], stage_temperature=temperature,
            times=times, series=series, events=events,
            events_lost=sim.events_lost.copy(),
            max_overlap=sim.fst[:, Lo.F_DEEPEST].astype(np.float64).copy(),
            status=status, stop_time=np.where(ok, np.nan, sim.ist[:, Lo.I_STOP_STEP] * sim.dt).astype(float),
            final_state=sim.y[:, Lo.S_STATE].astype(np.float64).copy(),
            version=_version(),
        )

    @classmethod
    def concatenate(cls, results) -> "Result":
        """One Result of the replicas of ``results`` in order, exactly as one process gives
        it for the whole ensemble (the cluster's tasks; they must share protocol and settings)."""
        results = list(results)
        if not results:
            raise ParameterError("results", "nothing to concatenate", ">= 1 Result")
        first = results[0]
        for r in results[1:]:
            for name in ("run", "version", "stage_times", "times"):
                a, b = getattr(first, name), getattr(r, name)
                same = np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
                if not same:
                    raise ParameterError("results", f"{name} differs between the parts", "parts of one run")
            if set(r.series) != set(first.series):
                raise ParameterError("results", "recorded quantities differ between the parts", "parts of one run")
        cat = lambda name: np.concatenate([getattr(r, name) for r in results], axis=0)
        fields = {k: cat(k) for k in cls._ARRAYS if k not in ("stage_times", "times")}
        return cls(parameters=[p for r in results for p in r.parameters], run=dict(first.run),
                   stage_times=first.stage_times.copy(), times=first.times.copy(),
                   series={q: np.concatenate([r.series[q] for r in results], axis=0) for q in first.series},
                   events=[e for r in results for e in r.events],
                   status=[s for r in results for s in r.status], version=first.version, **fields)

    # ------------------------------------------------------------------ views
    @property
    def replicas(self) -> int:
        return self.stage_F_mean.shape[0]

    @property
    def F_mean(self):
        return self.stage_F_mean[:, -1]

    @property
    def N_mean(self):
        return self.stage_N_mean[:, -1]

    @property
    def mu(self):
        return self.stage_mu[:, -1]

    @property
    def V(self):
        return self.stage_V[:, -1]

    def stopped(self):
        """[(replica, time, cause)] of replicas the guard stopped."""
        return [(r, float(self.stop_time[r]), s) for r, s in enumerate(self.status) if s != "ok"]

    def to_dict(self) -> dict:
        """The CLI's ``--json`` object."""
        reps = []
        for r in range(self.replicas):
            stages = []
            for k, (t0, tw, t1) in enumerate(self.stage_times):
                stages.append(dict(v=float(self.stage_velocity[r, k]), eta_t=float(self.stage_eta_t[r, k]),
                                   t_start=float(t0), t_average_from=float(tw), t_end=float(t1),
                                   F_mean=_num(self.stage_F_mean[r, k]), N_mean=_num(self.stage_N_mean[r, k]),
                                   mu=_num(self.stage_mu[r, k]), F_max=_num(self.stage_F_max[r, k]),
                                   F_min=_num(self.stage_F_min[r, k]),
                                   temperature=_num(self.stage_temperature[r, k]),
                                   V=[_num(v) for v in self.stage_V[r, k]]))
            d = dict(self.parameters[r])
            d.update(stages=stages, F_mean=_num(self.F_mean[r]), N_mean=_num(self.N_mean[r]),
                     mu=_num(self.mu[r]), V=[_num(v) for v in self.V[r]], status=self.status[r])
            if self.status[r] != "ok":
                d["stop_time"] = float(self.stop_time[r])
            if self.run.get("collisions"):
                d["collision_events"] = int(len(self.events[r]))
            for q in ("coordination", "collision_rate", "final_height"):   # many-disc runs
                if q in (getattr(self, "observables", None) or {}):
                    d[q] = [_num(v) for v in np.ravel(self.observables[q][r])]
            reps.append(d)
        return dict(version=self.version, run=self.run, replicas=reps,
                    stopped=[dict(replica=r, time=t, cause=why) for r, t, why in self.stopped()])

    # ------------------------------------------------------------------ files
    _ARRAYS = ("stage_times", "stage_velocity", "stage_eta_t", "stage_F_mean", "stage_N_mean",
               "stage_mu", "stage_F_max", "stage_F_min", "stage_V", "times", "events_lost",
               "stop_time", "final_state", "max_overlap", "stage_temperature")
    _OPTIONAL = ("stage_temperature",)  # absent from files written before it existed

    def save(self, path: str):
        """Write a ``.npz`` with the data and, beside it, every parameter, the run settings
        and the package version (JSON in ``meta``). Atomic: written, then renamed."""
        meta = dict(format=FORMAT, version=self.version, parameters=self.parameters, run=self.run,
                    status=self.status, series=list(self.series))
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        for q, a in self.series.items():
            arrays["series_" + q] = a
        for r, e in enumerate(self.events):
            arrays[f"events_{r}"] = e
        observables = getattr(self, "observables", None) or {}  # many-disc runs (taifric.layer)
        meta["observables"] = list(observables)
        for q, a in observables.items():
            arrays["observable_" + q] = np.asarray(a)
        arrays["meta"] = np.array(json.dumps(meta))
        write_npz_atomic(path, arrays)

    @classmethod
    def load(cls, path: str) -> "Result":
        """Read a file written by :meth:`save` (one-line error for anything else)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                if meta.get("format") != FORMAT:
                    raise ParameterError("result file", f"{path} is not a taifric result "
                                         f"(format {meta.get('format')!r})", FORMAT)
                fields = {k: z[k] for k in cls._ARRAYS if k in z.files or k not in cls._OPTIONAL}
                for k in cls._OPTIONAL:
                    fields.setdefault(k, np.full(fields["stage_F_mean"].shape, np.nan))
                series = {q: z["series_" + q] for q in meta["series"]}
                events = [z[f"events_{r}"] for r in range(len(meta["parameters"]))]
                observables = {q: z["observable_" + q] for q in meta.get("observables", [])}
        except ParameterError:
            raise
        except (OSError, ValueError, KeyError, json.JSONDecodeError, EOFError) as exc:
            raise ParameterError("result file", f"cannot read {path}: {type(exc).__name__}",
                                 "a .npz written by taifric") from None
        extra = dict(observables=observables) if observables else {}
        return cls(parameters=meta["parameters"], run=meta["run"], status=meta["status"],
                   series=series, events=events, version=meta["version"], **extra, **fields)


def _num(x):
    x = float(x)
    return None if not np.isfinite(x) else x


def check_output_path(path: str, option: str = "output"):
    """Refuse, before a run starts, a path that cannot be written: a folder, a missing folder,
    a folder without write permission (tried with a real temporary file)."""
    if os.path.isdir(path):
        raise ParameterError(option, f"{path!r} is a folder", "a file path, e.g. " + os.path.join(path, "result.npz"))
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ParameterError(option, f"folder {folder!r} of {path!r} does not exist", "a file in an existing folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, suffix=".tmp.npz")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ParameterError(option, f"cannot write in {folder!r}: {exc.strerror or exc}",
                             "a file in a writable folder") from None


def save_or_fallback(result, path: str, option: str = "output") -> bool:
    """Save ``result`` to ``path``; if that fails, save it under a printed name in the working
    folder (else the temporary folder) so that a finished run is never lost. Returns True if
    ``path`` was written."""
    import sys
    import time

    try:
        result.save(path)
        return True
    except OSError as exc:
        reason = exc.strerror or str(exc)
    name = f"taifric-result-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.npz"
    for folder in (os.getcwd(), tempfile.gettempdir()):
        fallback = os.path.join(folder, name)
        try:
            result.save(fallback)
        except OSError:
            continue
        print(f"taifric: error: {option}: cannot write {path!r} ({reason}); the result was saved to "
              f"{fallback}", file=sys.stderr)
        return False
    raise ParameterError(option, f"cannot write {path!r} ({reason}), nor a copy in {os.getcwd()!r} "
                         f"or {tempfile.gettempdir()!r}", "a writable path")


def write_npz_atomic(path: str, arrays: dict):
    """np.savez to a temporary file in the same folder, then rename over ``path``."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
