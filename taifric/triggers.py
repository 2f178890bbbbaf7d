"""Triggers: at which steps an operation of a run acts (as ``hoomd.trigger`` in HOOMD-blue).

A writer attached to a run (``sim.writers``, taifric.writers) acts at the end of every chunk
whose last step its trigger accepts. Chunks end at the union of the triggers' next steps, so
a writer on ``Periodic(1000)`` acts at exactly the steps 1000, 2000, …; where chunks end
changes no bit of a run.
"""
from __future__ import annotations

from typing import Optional

from .errors import ParameterError


class Trigger:
    """Accepts some steps (``trigger(step)``) and names the next one (``next_step``)."""

    def __call__(self, step: int) -> bool:
        raise NotImplementedError

    def next_step(self, step: int) -> Optional[int]:
        """The first step after ``step`` that this trigger accepts, where a chunk must end
        (None: it adds no chunk boundary)."""
        raise NotImplementedError


class Periodic(Trigger):
    """Steps ``phase + k·period`` (k = 0, 1, …): ``Periodic(1000)`` is 0, 1000, 2000, …

    A writer acts after a chunk, never before the first one, so step 0 (or the step a run
    resumes from) is not written by a run's start."""

    def __init__(self, period: int, phase: int = 0):
        if isinstance(period, bool) or int(period) != period or period < 1:
            raise ParameterError("period", f"got {period!r}", "integers >= 1 (steps)")
        if isinstance(phase, bool) or int(phase) != phase or phase < 0:
            raise ParameterError("phase", f"got {phase!r}", "integers >= 0 (steps)")
        self.period = int(period)
        self.phase = int(phase)

    def __call__(self, step: int) -> bool:
        return step >= self.phase and (step - self.phase) % self.period == 0

    def next_step(self, step: int) -> int:
        if step < self.phase:
            return self.phase
        return self.phase + ((step - self.phase) // self.period + 1) * self.period

    def __repr__(self):
        return f"Periodic(period={self.period}, phase={self.phase})"


class EveryChunk(Trigger):
    """The end of every chunk (about one per second of wall time): progress reports. Adds no
    chunk boundary."""

    def __call__(self, step: int) -> bool:
        return True

    def next_step(self, step: int) -> None:
        return None

    def __repr__(self):
        return "EveryChunk()"
