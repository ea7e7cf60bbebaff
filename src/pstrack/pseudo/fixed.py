"""The naive point-supervised baseline's labels (the paper's Table 6): one fixed-size box
centred on every point.

Per sequence the box size (width, height in pixels) is the median width and the median
height of that sequence's TFP pseudo boxes (a pseudo-box folder made by ``pstrack pseudo``;
failed rows, score 0, left out) — the point user's own labels, never gt. Every point then
gets the box of that size centred on it, not clipped (it may reach past the image border,
as the object may). The rows are standard pseudo-box rows
(:mod:`pstrack.labels.pseudo_boxes`) with ``S_joint`` = :data:`FIXED_SCORE` for every box, so
UGL weighs them all alike (``sigma = 1 / (1 + eps)``): a fixed box carries no quality signal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pstrack.errors import PstrackError
from pstrack.fsutil import atomic_write_text
from pstrack.labels.points import read_points
from pstrack.labels.pseudo_boxes import PseudoTable, pseudo_path, read_pseudo, write_pseudo

# S_joint (and S_seg, IoU with the prior) of every fixed-size box: one constant, no ranking
FIXED_SCORE = 1.0


def median_box_size(pseudo: PseudoTable, frames: tuple[int, int] | None = None) -> tuple[float, float]:
    """``(w, h)`` in pixels: the medians of the widths and heights of the non-failed rows
    of ``pseudo`` (only frames ``first..last`` when given); a :class:`PstrackError` naming
    the file when there is none."""
    keep = ~pseudo.failed
    if frames is not None:
        keep &= (pseudo.frame >= frames[0]) & (pseudo.frame <= frames[1])
    if not keep.any():
        raise PstrackError("no usable pseudo box (score > 0) to take a fixed box size from", pseudo.path)
    wh = pseudo.xywh[keep, 2:4]
    return float(np.median(wh[:, 0])), float(np.median(wh[:, 1]))


def fixed_size_table(points, size: tuple[float, float]) -> PseudoTable:
    """A box of ``size`` = ``(w, h)`` pixels centred on each point of ``points``
    (:class:`~pstrack.labels.points.PointTable`, pixels) -> pseudo-box rows (top-left xywh
    pixels, score :data:`FIXED_SCORE`)."""
    w, h = (float(v) for v in size)
    if not (w > 0 and h > 0):
        raise PstrackError(f"fixed box size must be positive, got {w} x {h}")
    n = len(points)
    xywh = np.column_stack([points.xy[:, 0] - w / 2, points.xy[:, 1] - h / 2,
                            np.full(n, w), np.full(n, h)]).astype(np.float32)
    ones = np.full(n, FIXED_SCORE, np.float32)
    return PseudoTable.make(points.frame, points.id, xywh.reshape(n, 4), ones, ones, ones)


def fixed_size_boxes(points_dir: str | Path, size_from: str | Path, out: str | Path,
                     frames: tuple[int, int] | None = None) -> dict[str, dict]:
    """Write ``<out>/<seq>.txt`` for every ``<points_dir>/<seq>.txt``: fixed-size boxes
    centred on the points (only frames ``first..last`` when given), the size per sequence
    the median of ``<size_from>/<seq>.txt`` (TFP pseudo boxes; :func:`median_box_size`) on
    the same frames; plus ``<out>/config.yaml`` (method, sizes). Returns sequence ->
    ``{'w', 'h', 'boxes'}`` (pixels, rows written). A sequence without its TFP file is a
    :class:`PstrackError` naming the missing file."""
    points_dir, size_from, out = Path(points_dir), Path(size_from), Path(out)
    files = sorted(points_dir.glob("*.txt"))
    if not files:
        raise PstrackError("no points files (<sequence>.txt) in the points folder", points_dir)
    made = {}
    for path in files:
        name = path.stem
        tfp = pseudo_path(size_from, name)
        if not tfp.is_file():
            raise PstrackError(f"no TFP pseudo boxes for sequence {name} to take the fixed size from", tfp)
        points = read_points(path)
        if frames is not None:
            points = points.select((points.frame >= frames[0]) & (points.frame <= frames[1]))
        w, h = median_box_size(read_pseudo(tfp), frames)
        table = fixed_size_table(points, (w, h))
        write_pseudo(pseudo_path(out, name), table)
        made[name] = {"w": round(w, 3), "h": round(h, 3), "boxes": len(table)}
    record = {"method": "fixed", "size_from": str(size_from), "points": str(points_dir),
              "frames": None if frames is None else list(frames), "score": FIXED_SCORE, "sizes": made}
    atomic_write_text(out / "config.yaml", yaml.safe_dump(record, sort_keys=False))
    return made
