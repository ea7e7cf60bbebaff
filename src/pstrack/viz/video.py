"""Writing RGB frames as numbered PNG files or as one mp4 video that browsers play.

The mp4 is H.264 (libx264 through PyAV's bundled FFmpeg), ``yuv420p``, with the index
at the front of the file (``+faststart``): Chromium, Firefox, Safari, Label Studio and
CVAT all play it. OpenCV's own writer is not used for video: its pip build has no
H.264 encoder and its ``mp4v`` (MPEG-4 Part 2) clips do not play in Chromium.
"""

from __future__ import annotations

import contextlib
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_save

VIDEO_CODEC = "libx264"
PIXEL_FORMAT = "yuv420p"
# Quality of the clips: x264's constant rate factor (lower is better; 23 is its default).
CRF = 23


def even_size(width: int, height: int) -> tuple[int, int]:
    """The size a clip of ``width x height`` frames is written at (pixels): ``yuv420p``
    needs even sides, so an odd side gains one pixel (a copy of the last row/column)."""
    return width + width % 2, height + height % 2


class FrameWriter:
    """Collects RGB uint8 frames into ``<out>/<frame:06d>.png`` (``fmt="png"``) or into
    the H.264 video file ``out`` (``fmt="mp4"``, ``fps`` frames per second). Use as a
    context manager; PNG files are written atomically, the video is renamed into place on
    close (an exception leaves no video behind). All frames of a video must have the size
    of the first.
    """

    def __init__(self, out: str | Path, fmt: str = "png", fps: float = 10.0):
        if fmt not in ("png", "mp4"):
            raise PstrackError(f"unknown output format '{fmt}' (png or mp4)")
        if not fps or fps <= 0:
            raise PstrackError(f"frame rate must be positive, got {fps}", out)
        self.out = Path(out)
        self.fmt = fmt
        self.fps = float(fps)
        self._container = None
        self._stream = None
        self._size: tuple[int, int] | None = None
        self._tmp: Path | None = None
        self.count = 0

    def write(self, k: int, image: np.ndarray) -> None:
        """Add frame ``k`` (1-based) as RGB uint8 ``(H, W, 3)``."""
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise PstrackError(f"frame {k} is not an RGB uint8 image (got {image.dtype} {image.shape})", self.out)
        if self.fmt == "png":
            bgr = np.ascontiguousarray(image[:, :, ::-1])
            path = self.out / f"{int(k):06d}.png"
            atomic_save(path, lambda tmp: _imwrite(tmp, bgr))
        else:
            self._write_video_frame(k, image)
        self.count += 1

    def _open(self, width: int, height: int) -> None:
        import av

        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.out.with_name(f".{self.out.name}.tmp.mp4")
        self._size = (width, height)
        self._container = av.open(str(self._tmp), mode="w", format="mp4",
                                  options={"movflags": "+faststart"})
        rate = Fraction(self.fps).limit_denominator(1001)
        stream = self._container.add_stream(VIDEO_CODEC, rate=rate)
        stream.width, stream.height = even_size(width, height)
        stream.pix_fmt = PIXEL_FORMAT
        stream.codec_context.time_base = Fraction(1, 1) / rate
        stream.options = {"crf": str(CRF), "preset": "veryfast"}
        self._stream = stream

    def _write_video_frame(self, k: int, image: np.ndarray) -> None:
        import av

        h, w = image.shape[:2]
        if self._container is None:
            self._open(w, h)
        if (w, h) != self._size:
            raise PstrackError(f"frame {k} is {w}x{h} but the clip's first frame was "
                               f"{self._size[0]}x{self._size[1]}", self.out)
        ew, eh = even_size(w, h)
        if (ew, eh) != (w, h):
            image = np.pad(image, ((0, eh - h), (0, ew - w), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.count
        frame.time_base = self._stream.codec_context.time_base
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        """Finish the video (flush the encoder, rename into place); nothing to do for PNG."""
        if self._container is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            self._container = None
            self._tmp.replace(self.out)

    def abort(self) -> None:
        """Drop a half-written video."""
        if self._container is not None:
            with contextlib.suppress(Exception):     # the file is removed whatever the encoder says
                self._container.close()
            self._container = None
            self._tmp.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _imwrite(path, bgr) -> None:
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise PstrackError("cannot encode PNG", path)
    Path(path).write_bytes(buf.tobytes())
