"""How long a pipeline run should take, and how long it has left, from a reference run's
step times: :class:`StepClock` prints the expected total before the run and, after each
step, the time left, the reference's remaining steps scaled by how this machine compares
with the reference on the steps run so far.
"""

from __future__ import annotations

import time
from typing import Callable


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
        self.t0 = time.perf_counter()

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
        if not skipped:
            self.done[name] = seconds
        total = len(self.reference)
        k = len(self.finished & set(self.reference))
        self.log(f"[{name}] step {k}/{total} after {minutes(time.perf_counter() - self.t0)}; "
                 f"about {minutes(self.left())} left")
