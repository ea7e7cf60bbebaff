"""Labels of the ``points`` mode: the clicks and their TFP pseudo boxes, never ground truth.

Reads the points folder (``<points>/<seq>.txt``) and the pseudo-box folder
(``<pseudo>/<seq>.txt``, rows ``frame,id,x,y,w,h,score,s_seg,iou_prior``). A point without a
pseudo-box row, or whose pseudo box has ``score <= 0``, keeps its heat-map target and gets
box score 0 (no box regression).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pstrack.data.ranges import in_range
from pstrack.errors import PstrackError
from pstrack.labels.matching import match_by_frame_id
from pstrack.labels.points import load_sequence_points
from pstrack.labels.pseudo_boxes import read_pseudo
from pstrack.labels.targets import FrameLabels, group_by_frame

MOVED_PX = 1.0      # frame pixels: a pseudo box centred this far from its click was moved by TFP



def point_labels(seq, points_dir: str | Path, pseudo_dir: str | Path,
                 frame_range: tuple[int, int] | None = None) -> dict[int, FrameLabels]:
    """Labels of the ``points`` mode: frame -> :class:`FrameLabels` (frame pixels).

    Reads ``<points_dir>/<seq>.txt`` and ``<pseudo_dir>/<seq>.txt`` only (never the gt).
    Each point takes the pseudo box of the same (frame, id) with its score; a point without
    one gets box score 0. ``frame_range`` keeps frames ``first..last`` (inclusive).

    The object's location (heat-map peak, PEWA's heat-map) is the click, except where TFP
    moved the box off it: a pseudo box whose centre lies more than ``MOVED_PX`` (1 px, above
    the file's 0.01 px rounding) from the click was centred on TFP's smoothed estimate of a
    noisy click, and its centre replaces the click. Exact clicks stay exactly as clicked.
    """
    pts = load_sequence_points(points_dir, seq)
    pseudo_path = Path(pseudo_dir) / f"{seq.name}.txt"
    if not pseudo_path.is_file():
        raise PstrackError(f"no pseudo-box file for sequence '{seq.name}' "
                           "(make one with the pseudo-labelling step)", pseudo_path)
    pb = read_pseudo(pseudo_path)
    seq.check_labelled_boxes(pb.frame, pb.xywh, pb.line, pseudo_path, "pseudo-box")
    pb_xyxy = pb.xyxy
    keep = in_range(pts.frame, frame_range)
    pts = pts.select(keep)
    n = len(pts)
    boxes = np.zeros((n, 4), np.float32)
    boxes[:, :2] = pts.xy
    boxes[:, 2:] = pts.xy
    scores = np.zeros(n, np.float32)
    jp, jb = match_by_frame_id(pts.frame, pts.id, pb.frame, pb.id)
    good = pb.score[jb] > 0                      # failed pseudo boxes keep score 0
    boxes[jp[good]] = pb_xyxy[jb[good]]
    scores[jp[good]] = pb.score[jb[good]]
    xy = pts.xy.astype(np.float32).copy()
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    moved = (scores > 0) & (np.linalg.norm(centres - xy, axis=1) > MOVED_PX)
    xy[moved] = centres[moved]
    return group_by_frame(pts.frame, FrameLabels(xy, pts.id.astype(np.int64), boxes, scores))
