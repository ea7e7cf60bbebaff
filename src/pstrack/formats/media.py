"""Frames beside an export: the images a COCO/YOLO export points to, or one video per
sequence for the tools that annotate video (CVAT, Label Studio)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_save


def frame_image(seq, k: int, folder: Path) -> Path:
    """``folder/<k:06d><ext>`` for frame ``k`` of ``seq``: a symbolic link to the frame's
    image file when the sequence is a folder of images, else a JPEG decoded from its
    video. An existing file is kept (resumable)."""
    from pstrack.data.sequence import ImageFolderSource

    src = seq.source.files.get(k) if isinstance(seq.source, ImageFolderSource) else None
    target = folder / f"{int(k):06d}{src.suffix.lower() if src is not None else '.jpg'}"
    if target.exists() or target.is_symlink():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    if src is not None:
        os.symlink(src.resolve(), target)
    else:
        bgr = cv2.cvtColor(seq.frame(k), cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise PstrackError("cannot encode JPEG", target, frame=k)
        atomic_save(target, lambda tmp: Path(tmp).write_bytes(buf.tobytes()))
    return target


def sequence_video(seq, path: Path) -> Path:
    """An H.264 mp4 of every frame of ``seq`` at its frame rate (kept if it exists)."""
    from pstrack.viz.video import FrameWriter

    if path.is_file():
        return path
    with FrameWriter(path, "mp4", fps=seq.fps) as w:
        for k, img in seq:
            w.write(k, img)
    return path
