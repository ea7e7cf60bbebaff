"""One error type for bad input: it names the file and line (or frame) at fault.

The command line prints ``str(error)`` on one line and exits with status 2, without a
traceback; Python callers get the exception.
"""

from __future__ import annotations

from pathlib import Path


class PstrackError(Exception):
    """Bad input or a failed step, with the place it comes from.

    Args:
        message: what is wrong, in words a user can act on.
        path: the file (or folder) at fault, if any.
        line: 1-based line number in ``path``, if the fault is on a line.
        frame: 1-based frame number, if the fault is about a frame.
    """

    def __init__(self, message: str, path: str | Path | None = None,
                 line: int | None = None, frame: int | None = None):
        self.message = message
        self.path = None if path is None else Path(path)
        self.line = line
        self.frame = frame
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.path is not None:
            where = str(self.path)
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        elif self.line is not None:
            where = f"line {self.line}: "
        frame = f"frame {self.frame}: " if self.frame is not None else ""
        return f"{where}{frame}{self.message}"


class PstrackWarning(UserWarning):
    """Something odd in the input that does not stop the run (e.g. a seqLength that
    disagrees with the frames found)."""


def warn(message: str) -> None:
    """Emit a :class:`PstrackWarning`; the command line prints it as one line."""
    import warnings

    warnings.warn(message, PstrackWarning, stacklevel=2)
