"""YOLO (Ultralytics) detection labels: one text file per frame.

``<out>/labels/<seq>/<frame:06d>.txt`` holds ``class cx cy w h`` per box, normalised to
[0, 1] by the frame size (boxes clipped into the frame first; one clipped to nothing is
left out), beside ``<out>/images/<seq>/<frame:06d>.jpg`` (Ultralytics finds a label by
swapping ``images`` for ``labels`` in the image's path) and ``<out>/data.yaml`` naming
the classes. Track ids and scores have no place in the format. Only frames that hold
boxes get a label file (a frame without clicks is unlabelled, not empty) — for tracks,
every frame does (an empty file: nothing there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pstrack.formats.boxes import BoxSet
from pstrack.fsutil import atomic_write_text


def yolo_lines(b: BoxSet, rows: np.ndarray, width: int, height: int, class_index: dict[str, int]) -> str:
    """Label-file text for ``rows`` of ``b`` (boxes xywh pixels -> normalised cx cy w h)."""
    out = []
    for r in rows:
        x, y, w, h = (float(v) for v in b.xywh[r])
        x0, y0 = max(0.0, x), max(0.0, y)
        x1, y1 = min(float(width), x + w), min(float(height), y + h)
        if x1 <= x0 or y1 <= y0:
            continue
        out.append(f"{class_index[b.label(int(b.id[r]))]} {(x0 + x1) / 2 / width:.6f} "
                   f"{(y0 + y1) / 2 / height:.6f} {(x1 - x0) / width:.6f} {(y1 - y0) / height:.6f}\n")
    return "".join(out)


def write_yolo(out: str | Path, seqs: list, boxes: dict[str, BoxSet], all_frames: bool, write_image) -> Path:
    """Write the labels and ``data.yaml`` under ``out``; ``write_image(seq, k, folder)``
    puts frame ``k``'s image into ``folder`` (or does nothing). Returns ``data.yaml``."""
    out = Path(out)
    names = sorted({c for b in boxes.values() for c in b.classes()})
    class_index = {n: i for i, n in enumerate(names)}
    for seq in seqs:
        b = boxes[seq.name]
        frames = seq.frame_numbers if all_frames else sorted(set(b.frame.tolist()))
        for k in frames:
            atomic_write_text(out / "labels" / seq.name / f"{int(k):06d}.txt",
                              yolo_lines(b, b.in_frame(k), seq.width, seq.height, class_index))
            write_image(seq, k, out / "images" / seq.name)
    data = {"path": str(out.resolve()), "train": "images", "val": "images",
            "names": {i: n for n, i in class_index.items()}}
    return atomic_write_text(out / "data.yaml", yaml.safe_dump(data, sort_keys=False))
