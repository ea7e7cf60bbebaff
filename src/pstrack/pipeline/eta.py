"""How long a pipeline run should take, and how long it has left, from a reference run's
step times: :class:`StepClock` prints the expected total before the run and, after each
step, the time left, the reference's remaining steps scaled by how this machine compares
with the reference on the steps run so far, and the step's CPU time (on a busy machine a
better guide to an idle machine's time than the wall clock).
"""

from __future__ import annotations

import os
import time
from typing import Callable


def cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and its finished children so far."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def minutes(seconds: float) -> str:
    """``'4.5 min'`` (one decimal) for ``seconds`` >= 60, else ``'40 s'``."""
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"


class StepClock:
    """Time-left estimates of a run whose steps took ``reference`` seconds (step name ->
    seconds) on a reference machine; ``where``: that machine, in words. Pass the instance as
    ``on_step`` to :func:`~pstrack.pipeline.run_pipeline`; it writes with ``log``."""

    def __init__(self, reference: dict[str, float], where: str, log: Callable[[str], object] = print):
        self.reference = dict(reference)
        self.where = where
        self.log = log
        self.done: dict[str, float] = {}           # step -> seconds here (run, not skipped)
        self.finished: set[str] = set()
        self.cpu: dict[str, float] = {}            # step -> CPU seconds here (run, not skipped)
        self.t0 = time.perf_counter()
        self._cpu0 = cpu_seconds()

    @property
    def expected(self) -> float:
        """Seconds the whole run took on the reference machine."""
        return sum(self.reference.values())

    def announce(self) -> None:
        """The expected runtime, before the run."""
        self.log(f"expected runtime: about {minutes(self.expected)} ({self.where}); "
                 "a time-left estimate follows each step")

    def left(self) -> float:
        """Seconds left: the reference time of the steps not finished, times this machine's
        pace (its time over the reference's on the steps run here; 1 before any)."""
        ran = [n for n in self.done if n in self.reference]
        ref = sum(self.reference[n] for n in ran)
        pace = sum(self.done[n] for n in ran) / ref if ref > 0 else 1.0
        return pace * sum(v for n, v in self.reference.items() if n not in self.finished)

    def __call__(self, name: str, seconds: float, skipped: bool) -> None:
        self.finished.add(name)
        now = cpu_seconds()
        if not skipped:
            self.done[name] = seconds
            self.cpu[name] = now - self._cpu0
        self._cpu0 = now
        parts = [f"CPU {minutes(self.cpu[name])}"] if name in self.cpu else ["done before"]
        parts.append(f"{minutes(time.perf_counter() - self.t0)} since the start")
        if name in self.reference:
            k = len(self.finished & set(self.reference))
            parts.append(f"step {k}/{len(self.reference)}, about {minutes(self.left())} left")
        self.log(f"[{name}] " + "; ".join(parts))
