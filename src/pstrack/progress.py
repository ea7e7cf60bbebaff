"""Progress bars that suit where the output goes.

On a terminal, :func:`progress_bar` is a tqdm bar. Where stderr is not a terminal (CI, nohup, a
log file), a carriage-return stream would fill the log with thousands of partial lines, so it
is a :class:`LineProgress` instead: nothing while it runs, and one plain line when it closes
(one per epoch, per sequence, per labelling job), or when its postfix names the next item.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator

from tqdm import tqdm


class LineProgress:
    """The part of tqdm's interface pstrack uses, writing one line per bar (or per item named
    by :meth:`set_postfix_str`) to stderr. Counts are in ``unit``; times in seconds."""

    def __init__(self, iterable: Iterable | None = None, total: int | None = None, desc: str = "",
                 unit: str = "it", stream=None):
        self.iterable = iterable
        self.total = total if total is not None else (len(iterable) if hasattr(iterable, "__len__") else None)
        self.desc, self.unit, self.n = desc, unit, 0
        self.stream = stream if stream is not None else sys.stderr
        self.postfix = ""
        self._t0 = time.monotonic()
        self._closed = False

    def __iter__(self) -> Iterator:
        for item in self.iterable:
            yield item
            self.n += 1
        self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, **values) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, text: str) -> None:
        """Name the item now being worked on; the previous one's line is written first."""
        if self.postfix and text != self.postfix and self.n:
            self._write()
        self.postfix = text

    def line(self) -> str:
        """``desc: n/total unit in S s (postfix)``."""
        of = f"/{self.total}" if self.total is not None else ""
        tail = f" ({self.postfix})" if self.postfix else ""
        return f"{self.desc}: {self.n}{of} {self.unit} in {time.monotonic() - self._t0:.1f} s{tail}"

    def _write(self) -> None:
        print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._write()


def progress_bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "",
                 unit: str = "it", disable: bool = False, leave: bool = True):
    """A tqdm bar on a terminal, a :class:`LineProgress` elsewhere, a silent tqdm when
    ``disable``. Takes and counts like ``tqdm(iterable, total=, desc=, unit=)``."""
    if disable or _on_terminal():
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable, leave=leave)
    return LineProgress(iterable, total=total, desc=desc, unit=unit)


def _on_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
