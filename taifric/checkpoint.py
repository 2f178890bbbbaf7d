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

FORMAT = "taifric-checkpoint-1"


def save_checkpoint(sim, path: str, extra: dict | None = None):
    """Write ``sim``'s state to ``path`` (.npz), atomically (temporary file, then rename)."""
    snap = sim.snapshot()
    meta = dict(format=FORMAT, scenes=[s.parameters() for s in sim.scenes],
                protocol=dataclasses.asdict(sim.protocol), settings=sim.settings,
                step=int(snap["step"]), time=sim.time, n_records=[len(r[0]) if len(r) else 0 for r in snap["records"]],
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


def load_checkpoint(path: str, t_end: float | None = None):
    """Rebuild the Simulation of a checkpoint; ``t_end`` extends a one-stage run.

    Returns (simulation, meta)."""
    from .scene import Scene
    from .simulation import Protocol, Simulation

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT:
                raise ParameterError("--resume", f"{path} is not a taifric checkpoint", FORMAT)
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except ParameterError:
        raise
    except (OSError, ValueError, KeyError, json.JSONDecodeError, EOFError) as exc:
        raise ParameterError("--resume", f"cannot read {path}: {type(exc).__name__}",
                             "a checkpoint written by taifric") from None
    protocol = Protocol(**meta["protocol"])
    if t_end is not None:
        if protocol.stage_duration is not None:
            raise ParameterError("--t-end", "cannot extend a staged run on resume", "one-stage runs only")
        if t_end < meta["time"]:
            raise ParameterError("--t-end", f"{t_end} is before the checkpoint time {meta['time']}",
                                 f">= {meta['time']}")
        protocol = dataclasses.replace(protocol, t_end=t_end)
    scenes = [Scene.from_parameters(p) for p in meta["scenes"]]
    sim = Simulation(scenes, protocol, **meta["settings"])
    if sim.n_steps < meta["step"]:
        raise ParameterError("--t-end", "ends before the checkpoint", f">= {meta['time']}")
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

    def maybe_write(self, sim):
        if sim.step % self.every_steps == 0 or sim.step >= sim.n_steps:
            self.write()

    def write(self):
        save_checkpoint(self.sim, self.path, dict(checkpoint=self.path, checkpoint_every=self.every,
                                                  argv=self.argv))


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
