"""Checkpoints: write the whole run state atomically, resume it bitwise.

A checkpoint holds the scenes' parameters, the protocol, the run settings, and
``Simulation.snapshot()`` (state in every slot, contact flags and tangential history,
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

FORMAT = "taifric-checkpoint-2"  # 2: acc keeps x̃ at the window start beside V


def save_checkpoint(sim, path: str, extra: dict | None = None):
    """Write ``sim``'s state to ``path`` (.npz), atomically (temporary file, then rename)."""
    snap = sim.snapshot()
    meta = dict(format=FORMAT, scenes=[s.parameters() for s in sim.scenes],
                protocol=dataclasses.asdict(sim.protocol), settings=sim.settings,
                step=int(snap["step"]), time=sim.time, stage_steps=sim.stage_steps.tolist(), n_records=[len(r[0]) if len(r) else 0 for r in snap["records"]],
                n_events=[[len(e) for e in log] for log in snap["event_log"]])
    from . import __version__
    meta["version"] = __version__
    meta.update(extra or {})
    arrays = {k: snap[k] for k in sim._STATE_ARRAYS}
    arrays["records"] = (np.concatenate(snap["records"], axis=1) if snap["records"]
                         else np.zeros((len(sim.scenes), 0, sim.n_rec_cols)))
    arrays["record_steps"] = (np.concatenate(snap["record_steps"]) if snap["record_steps"]
                              else np.zeros(0, np.int64))
    for r, log in enumerate(snap["event_log"]):
        arrays[f"events_{r}"] = np.concatenate(log) if log else np.zeros((0, 3))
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
    from .simulation import Protocol, Simulation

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
    rec = arrays["records"]
    steps = arrays["record_steps"]
    snap = {k: arrays[k] for k in sim._STATE_ARRAYS}
    snap["step"] = meta["step"]
    snap["records"] = [rec] if rec.shape[1] else []
    snap["record_steps"] = [steps] if len(steps) else []
    snap["event_log"] = [[arrays[f"events_{r}"]] if len(arrays[f"events_{r}"]) else []
                         for r in range(len(scenes))]
    sim.restore(snap)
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


class Checkpointer:
    """Writes a checkpoint every ``every`` time units (at chunk ends aligned to it)."""

    def __init__(self, sim, path: str, every: float, argv=None):
        if every is None or not every > 0:
            raise ParameterError("--checkpoint-every", f"got {every!r}", "(0, inf) time units")
        self.sim = sim
        self.path = path
        self.every_steps = max(1, int(round(every / sim.dt)))
        self.every = every
        self.argv = list(argv or [])
        self.failed = None

    def maybe_write(self, sim):
        if sim.step % self.every_steps == 0 or sim.step >= sim.n_steps:
            self.write()

    def write(self):
        """Write the checkpoint. A write that fails (a full disk) names the file and keeps the
        previous checkpoint (writes are atomic); the run goes on."""
        try:
            save_checkpoint(self.sim, self.path, dict(checkpoint=self.path, checkpoint_every=self.every,
                                                      argv=self.argv))
            self.failed = None
        except OSError as exc:
            self.failed = exc.strerror or str(exc)
            print(f"taifric: warning: cannot write the checkpoint {self.path!r} at t = {self.sim.time:.6g} "
                  f"({self.failed}); the previous checkpoint there is kept", file=sys.stderr)


@contextlib.contextmanager
def graceful_stop(sim, path: str | None):
    """SIGINT/SIGTERM: finish the chunk in flight, write a checkpoint, exit cleanly."""
    received = []

    def handler(signum, frame):
        received.append(signum)
        sim.stop_requested = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if received:
        target = path or "taifric-interrupted.npz"
        save_checkpoint(sim, target)
        name = signal.Signals(received[0]).name
        print(f"taifric simulate: {name} at t = {sim.time:.6g}: checkpoint written to {target}; "
              f"continue with: taifric simulate --resume {target}", file=sys.stderr)
        raise SystemExit(130 if received[0] == signal.SIGINT else 143)
