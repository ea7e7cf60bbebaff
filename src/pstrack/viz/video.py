"""Writing RGB frames as numbered PNG files or as one mp4 video."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_save


class FrameWriter:
    """Collects RGB uint8 frames into ``<out>/<frame:06d>.png`` (``fmt="png"``) or into
    the video file ``out`` (``fmt="mp4"``, ``fps`` frames per second). Use as a context
    manager; PNG files are written atomically, the video is renamed into place on close.
    """

    def __init__(self, out: str | Path, fmt: str = "png", fps: float = 10.0):
        if fmt not in ("png", "mp4"):
            raise PstrackError(f"unknown output format '{fmt}' (png or mp4)")
        self.out = Path(out)
        self.fmt = fmt
        self.fps = float(fps)
        self._writer = None
        self._tmp: Path | None = None
        self.count = 0

    def write(self, k: int, image: np.ndarray) -> None:
        """Add frame ``k`` (1-based) as RGB uint8 ``(H, W, 3)``."""
        bgr = np.ascontiguousarray(image[:, :, ::-1])
        if self.fmt == "png":
            path = self.out / f"{int(k):06d}.png"
            atomic_save(path, lambda tmp: _imwrite(tmp, bgr))
        else:
            if self._writer is None:
                self.out.parent.mkdir(parents=True, exist_ok=True)
                self._tmp = self.out.with_name(f".{self.out.name}.tmp.mp4")
                h, w = bgr.shape[:2]
                self._writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
                if not self._writer.isOpened():
                    raise PstrackError("cannot open a video writer", self.out)
            self._writer.write(bgr)
        self.count += 1

    def close(self) -> None:
        """Finish the video (rename into place); nothing to do for PNG."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            self._tmp.replace(self.out)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        elif self._writer is not None:
            self._writer.release()
            self._tmp.unlink(missing_ok=True)
        return False


def _imwrite(path, bgr) -> None:
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise PstrackError("cannot encode PNG", path)
    Path(path).write_bytes(buf.tobytes())
