"""Writers: what reads a run while it goes, each acting when its trigger says (HOOMD-blue's
``hoomd.write``), instead of callbacks into the run loop.

    sim = tf.Simulation(scenes, tf.Protocol(t_end=5000))
    sim.writers.append(Checkpointer("ck.npz", trigger=Periodic(100_000)))   # taifric.checkpoint
    sim.writers.append(ProgressBar())
    result = sim.run()

A writer reads the run (``sim.step``, ``sim.n_steps``, ``sim.time``, the public state) and
never changes it; it may ask the run to stop (``write`` returns True), and the run then
returns its Result as it stands after that chunk (``sim.step < sim.n_steps``).

On a cluster (``Simulation.run(client=…)``) the state stays on the workers: the run's writers
are called with a ``taifric.cluster.ClusterProgress`` (``step``: replica-average steps done,
``n_steps``) at every progress report, whatever their trigger; writers that read the state
(``needs_state``, e.g. a Checkpointer) are refused there (checkpoints: ``checkpoint_dir``).
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from .triggers import EveryChunk, Trigger


class Writer:
    """An operation that reads the run at the chunk ends its ``trigger`` accepts.

    trigger None: the writer acts only in ``start``/``finish``. needs_state: reads more than
    ``step``/``n_steps``/``time`` (False: it can follow a cluster run too)."""

    trigger: Optional[Trigger] = EveryChunk()
    needs_state: bool = True

    def start(self, sim) -> None:
        """When a run begins (at its first step, or the step it resumes from)."""

    def write(self, sim) -> Optional[bool]:
        """At a chunk end that the trigger accepts; True asks the run to stop."""

    def finish(self, sim) -> None:
        """When the run returns: at the end of the protocol, stopped, or on an error."""


class CustomWriter(Writer):
    """``action(sim)`` at the steps of ``trigger`` (default: every chunk end); its return
    value asks the run to stop when true. needs_state: see :class:`Writer`."""

    def __init__(self, action: Callable, trigger: Optional[Trigger] = None, needs_state: bool = False):
        if not callable(action):
            from .errors import ParameterError
            raise ParameterError("action", f"got {type(action).__name__}", "a callable action(sim)")
        self.action = action
        self.trigger = EveryChunk() if trigger is None else trigger
        self.needs_state = bool(needs_state)

    def write(self, sim):
        return self.action(sim)


class ProgressBar(Writer):
    """A tqdm bar over the steps of the run (on stderr), moved at every chunk end."""

    needs_state = False

    def __init__(self, desc: str = "simulate", trigger: Optional[Trigger] = None):
        self.desc = desc
        self.trigger = EveryChunk() if trigger is None else trigger
        self.bar = None

    def start(self, sim):
        from tqdm import tqdm
        self.bar = tqdm(total=sim.n_steps, initial=sim.step, unit="step", unit_scale=True, desc=self.desc,
                        leave=False)

    def write(self, sim):
        self.bar.update(sim.step - self.bar.n)

    def finish(self, sim):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run_chunks(sim, chunk: int, adapt: Callable[[int, int, float], int]) -> None:
    """The chunk loop of both engines (pseudocode in ``Simulation.run``).

    sim: has ``step``, ``n_steps``, ``advance(to_step)`` and ``writers``. chunk: the first
    chunk length in steps; adapt(chunk, steps done, seconds) gives the next one."""
    writers = list(sim.writers)
    for w in writers:
        w.start(sim)
    try:
        stop = False
        while sim.step < sim.n_steps and not stop:
            end = min(sim.step + chunk, sim.n_steps)
            for w in writers:
                due = w.trigger.next_step(sim.step) if w.trigger is not None else None
                if due is not None:
                    end = min(end, due)
            before = sim.step
            t0 = time.perf_counter()
            sim.advance(end)
            chunk = adapt(chunk, sim.step - before, time.perf_counter() - t0)
            for w in writers:
                if w.trigger is not None and w.trigger(sim.step) and w.write(sim):
                    stop = True
    finally:
        for w in writers:
            w.finish(sim)
