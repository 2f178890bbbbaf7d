"""Checkpoints: write the whole run state atomically, resume it bitwise.

A checkpoint holds the scenes' parameters, the protocol, the run settings, and
``Simulation.snapshot()`` (a ``Snapshot``: state in every slot, contact flags and tangential history,
accumulators, schedule position, records and collision events so far). Initial
perturbations are drawn once from (seed, stream) when the run is built; the kernels use
no random numbers, so there is no RNG counter to save. Chunk boundaries do not change
a trajectory, so a resumed run is bitwise identical to an uninterrupted one.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import sys

import numpy as np

from .errors import ParameterError
from .results import write_npz_atomic
from .triggers import Trigger
from .writers import CustomWriter, Writer

FORMAT = "taifric-checkpoint-2"  # 2: acc keeps x̃ at the window start beside V


def save_checkpoint(sim, path: str, extra: dict | None = None):
    """Write ``sim``'s state to ``path`` (.npz), atomically (temporary file, then rename)."""
    snap = sim.snapshot()
    meta = dict(format=FORMAT, scenes=[s.parameters() for s in sim.scenes],
                protocol=dataclasses.asdict(sim.protocol), settings=sim.settings,
                step=int(snap.step), time=sim.time, stage_steps=sim.stage_steps.tolist(),
                n_records=[len(snap.record_steps)] if len(snap.record_steps) else [],
                n_events=[[len(e)] if len(e) else [] for e in snap.events])
    from . import __version__
    meta["version"] = __version__
    meta.update(extra or {})
    arrays = dict(snap.arrays)
    arrays["records"] = snap.records
    arrays["record_steps"] = snap.record_steps
    for r, events in enumerate(snap.events):
        arrays[f"events_{r}"] = events
    arrays["meta"] = np.array(json.dumps(meta))
    write_npz_atomic(path, arrays)


def load_checkpoint(path: str, t_end: float | None = None, average_from: float | None = None):
    """Rebuild the Simulation of a checkpoint; ``t_end`` (and ``average_from``) extend a one-stage run.

    The averages stay right wherever the new window starts: at or after the checkpoint
    (its reset runs after the resume), or exactly where the checkpoint's window began (the
    integrals carry on). A window that would start before the checkpoint anywhere else
    cannot be right (what it needs was never integrated) and is refused in one line.
    Returns (simulation, meta)."""
    from .scene import Scene
    from .simulation import Protocol, Simulation, Snapshot

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT:
                raise ParameterError("--resume", f"{path} is not a taifric checkpoint of this version "
                                     f"(format {meta.get('format')!r})", FORMAT)
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except ParameterError:
        raise
    except (OSError, ValueError, KeyError, json.JSONDecodeError, EOFError) as exc:
        raise ParameterError("--resume", f"cannot read {path}: {type(exc).__name__}",
                             "a checkpoint written by taifric") from None
    protocol = Protocol(**meta["protocol"])
    if t_end is not None or average_from is not None:
        if protocol.stage_duration is not None:
            name = "--t-end" if t_end is not None else "--average-from"
            raise ParameterError(name, "cannot change a staged run on resume", "one-stage runs only")
        if t_end is not None and t_end < meta["time"]:
            raise ParameterError("--t-end", f"{t_end} is before the checkpoint time {meta['time']}",
                                 f">= {meta['time']}")
        changes = {}
        if t_end is not None:
            changes["t_end"] = t_end  # average_from unset: the window is the new run's second half
        if average_from is not None:
            changes["average_from"] = average_from
        protocol = dataclasses.replace(protocol, **changes)
    scenes = [Scene.from_parameters(p) for p in meta["scenes"]]
    settings = dict(meta["settings"])
    if settings.pop("engine", None) == "layer":   # the many-disc engine (taifric.layer)
        from .layer.simulation import LayerSimulation as Simulation
    sim = Simulation(scenes, protocol, **settings)
    if sim.n_steps < meta["step"]:
        raise ParameterError("--t-end", "ends before the checkpoint", f">= {meta['time']}")
    _check_windows(sim, np.asarray(meta["stage_steps"], np.int64), int(meta["step"]),
                   "--average-from" if average_from is not None else "--t-end")
    sim.restore(Snapshot(step=int(meta["step"]), arrays={k: arrays[k] for k in sim.STATE_ARRAYS},
                         record_steps=arrays["record_steps"], records=arrays["records"],
                         events=[arrays[f"events_{r}"] for r in range(len(scenes))]))
    return sim, meta


def _check_windows(sim, old_steps, step, name):
    """Refuse a resumed protocol whose averaging window starts before the checkpoint step
    anywhere but where the checkpointed run's window started."""
    dt = sim.dt
    for k, (new, old) in enumerate(zip(sim.stage_steps, old_steps)):
        if new[1] < step and new[1] != old[1]:
            raise ParameterError(
                name, f"the resumed window of stage {k} would start at t = {new[1] * dt:.6g}, before the "
                f"checkpoint at t = {step * dt:.6g}, but the checkpoint has averaged from t = {old[1] * dt:.6g}: "
                "the averages would be wrong",
                f"--average-from {old[1] * dt:.6g}, or a window starting at t >= {step * dt:.6g}")


class Checkpointer(Writer):
    """A writer: a checkpoint at ``path`` at every step of ``trigger`` and at the end of the
    protocol (trigger None: at the end only).

        sim.writers.append(Checkpointer("ck.npz", trigger=Periodic(steps)))

    extra: more JSON metadata in every file (the CLI's cadence and command line, a cluster
    task's key). A write that fails (a full disk) names the file on stderr and keeps the
    previous checkpoint (writes are atomic); the run goes on."""

    def __init__(self, path: str, trigger: Trigger | None = None, extra: dict | None = None):
        self.path = path
        self.trigger = trigger
        self.extra = dict(extra or {})
        self.failed = None
        self.written_step = None

    def write(self, sim):
        try:
            save_checkpoint(sim, self.path, self.extra)
            self.failed = None
            self.written_step = sim.step
        except OSError as exc:
            self.failed = exc.strerror or str(exc)
            print(f"taifric: warning: cannot write the checkpoint {self.path!r} at t = {sim.time:.6g} "
                  f"({self.failed}); the previous checkpoint there is kept", file=sys.stderr)

    def finish(self, sim):
        if sim.step >= sim.n_steps and self.written_step != sim.step:
            self.write(sim)  # finished: a resumed run (or a recomputed cluster task) starts at the end


def every_steps(sim, every: float, option: str = "--checkpoint-every") -> int:
    """``every`` time units as a whole number of ``sim``'s steps (at least one)."""
    if every is None or not every > 0:
        raise ParameterError(option, f"got {every!r}", "(0, inf) time units")
    return max(1, int(round(every / sim.dt)))


@contextlib.contextmanager
def graceful_stop(sim, path: str | None):
    """SIGINT/SIGTERM: finish the chunk in flight, write a checkpoint, exit cleanly (a writer
    on every chunk end asks the run to stop once a signal came)."""
    received = []

    def handler(signum, frame):
        received.append(signum)

    stop = CustomWriter(lambda s: bool(received))
    sim.writers.append(stop)
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sim.writers.remove(stop)
    if received:
        name = signal.Signals(received[0]).name
        target = path or "taifric-interrupted.npz"
        save_checkpoint(sim, target)
        print(f"taifric simulate: {name} at t = {sim.time:.6g}: checkpoint written to {target}; "
              f"continue with: taifric simulate --resume {target}", file=sys.stderr)
        raise SystemExit(130 if received[0] == signal.SIGINT else 143)
