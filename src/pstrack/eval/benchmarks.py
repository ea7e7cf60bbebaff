"""Each benchmark's own preprocessing of gt and tracker rows before scoring.

The metrics (HOTA, CLEAR, Identity, OSPA) are the same everywhere; what differs between
benchmarks is which gt boxes count and which tracker boxes are taken out before they are
scored. :func:`preprocess` applies one benchmark's rules and returns the two tables to score
(both top-left xywh pixels, 1-based frames):

- ``generic`` (also MOT15, PETS, TUD): gt rows with conf == 0 are dropped, nothing else (the
  MOT15 protocol; pstrack's earlier behaviour).
- ``mot17``, ``mot16``, ``mot20``: TrackEval's ``MotChallenge2DBox`` preprocessing, as
  ``run_mot_challenge.py`` applies it. Per frame, tracker boxes are matched to *all* gt boxes
  (Hungarian on IoU, pairs below 0.5 never match); a tracker box matched to a distractor
  (person_on_vehicle 2, static_person 7, distractor 8, reflection 12; MOT20 adds
  non_mot_vehicle 6) is removed; then only pedestrian gt (class 1) with conf != 0 is kept.
  The gt needs its class column (column 8); a tracker row whose class (column 8) is above 1
  is refused, as TrackEval refuses it.
- ``dancetrack``, ``sportsmot``: their official scripts run TrackEval's
  ``run_mot_challenge.py`` with the default ``BENCHMARK=MOT17``, so the MOT17 rules apply
  (their gt has class 1 everywhere, so in effect only conf == 0 rows go).
- ``jrdb``: the JRDB toolkit's ``JRDB2DBox`` (its TrackEval fork): gt boxes whose occlusion is
  ``Fully_occluded`` (level 3 of Fully_visible 0 / Mostly_visible 1 / Severely_occluded 2 /
  Fully_occluded 3) are dropped; tracker boxes are never removed (the toolkit switches its
  removal of matched distractors and of boxes in ignore regions off), and its gt converter
  does not read ``no_eval`` (no_eval boxes are scored as ordinary gt).
- ``jrdb-ignore``: JRDB with ``no_eval`` and fully occluded boxes as ignore regions: neither
  counted as misses nor, through the MOT17 matching rule above, as false positives.

JRDB gt tables carry their attributes in the ``extra`` columns written by
:mod:`pstrack.data.jrdb` (class, occlusion level, no_eval, truncated, interpolated).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from pstrack.boxes import iou_matrix
from pstrack.data.jrdb import COL_NO_EVAL, COL_OCCLUSION, FULLY_OCCLUDED
from pstrack.data.motio import MotTable
from pstrack.errors import PstrackError

BENCHMARKS: tuple[str, ...] = ("generic", "mot16", "mot17", "mot20", "dancetrack", "sportsmot",
                               "jrdb", "jrdb-ignore")

# TrackEval's MotChallenge2DBox class ids
PEDESTRIAN = 1
VALID_CLASSES = frozenset(range(1, 14))
MOT17_DISTRACTORS = (2, 7, 8, 12)          # person_on_vehicle, static_person, distractor, reflection
MOT20_DISTRACTORS = MOT17_DISTRACTORS + (6,)   # + non_mot_vehicle
_MOT_STYLE = {"mot16": MOT17_DISTRACTORS, "mot17": MOT17_DISTRACTORS, "mot20": MOT20_DISTRACTORS,
              "dancetrack": MOT17_DISTRACTORS, "sportsmot": MOT17_DISTRACTORS}
_EPS = np.finfo(float).eps


def check_benchmark(name: str) -> str:
    """``name`` lower-cased if it is one of :data:`BENCHMARKS`, else :class:`PstrackError`."""
    key = str(name).lower()
    if key not in BENCHMARKS:
        raise PstrackError(f"unknown benchmark '{name}' (known: {', '.join(BENCHMARKS)})")
    return key


def _gt_classes(gt: MotTable) -> np.ndarray:
    if len(gt) and (gt.extra.shape[1] < 1 or np.isnan(gt.extra[:, 0]).any()):
        row = 0 if gt.extra.shape[1] < 1 else int(np.flatnonzero(np.isnan(gt.extra[:, 0]))[0])
        raise PstrackError("gt row has no class (column 8), which MOTChallenge preprocessing needs; "
                           "score it with --benchmark generic", gt.path, int(gt.line[row]))
    return gt.extra[:, 0].astype(np.int64) if len(gt) else np.zeros(0, np.int64)


def _pred_classes_checked(pred: MotTable) -> None:
    if len(pred) == 0 or pred.extra.shape[1] < 1:
        return
    cls = np.nan_to_num(pred.extra[:, 0], nan=1.0)
    bad = np.flatnonzero(cls > PEDESTRIAN)
    if len(bad):
        raise PstrackError(f"tracker row has class {int(cls[bad[0]])}: MOTChallenge evaluates "
                           "pedestrians only (column 8 must be -1 or 1)", pred.path, int(pred.line[bad[0]]))


def remove_matched(gt: MotTable, pred: MotTable, ignore: np.ndarray) -> np.ndarray:
    """Mask of the ``pred`` rows to keep: per frame, tracker boxes are matched one-to-one to
    all gt boxes (Hungarian on IoU, maximising the summed IoU over pairs with IoU >= 0.5, as
    TrackEval's ``MotChallenge2DBox``); those matched to a gt row with ``ignore`` true go.
    Boxes are top-left xywh pixels."""
    keep = np.ones(len(pred), dtype=bool)
    if not len(gt) or not len(pred) or not ignore.any():
        return keep
    for f in np.intersect1d(gt.frame[ignore], pred.frame):
        g = np.flatnonzero(gt.frame == f)
        p = np.flatnonzero(pred.frame == f)
        sim = iou_matrix(gt.xyxy[g], pred.xyxy[p]).astype(np.float64)
        sim[sim < 0.5 - _EPS] = 0.0
        rows, cols = linear_sum_assignment(-sim)
        matched = sim[rows, cols] > _EPS
        rows, cols = rows[matched], cols[matched]
        keep[p[cols[ignore[g[rows]]]]] = False
    return keep


def mot_challenge(gt: MotTable, pred: MotTable, distractors=MOT17_DISTRACTORS) -> tuple[MotTable, MotTable]:
    """TrackEval's MOTChallenge preprocessing (see the module docstring): ``gt`` is every gt
    row (conf == 0 ones and distractors included), ``pred`` the tracker rows; returns the gt
    rows and tracker rows that are scored."""
    classes = _gt_classes(gt)
    bad = np.flatnonzero(~np.isin(classes, list(VALID_CLASSES)))
    if len(bad):
        raise PstrackError(f"gt row has class {int(classes[bad[0]])}, not a MOTChallenge class (1-13)",
                           gt.path, int(gt.line[bad[0]]))
    _pred_classes_checked(pred)
    keep_pred = remove_matched(gt, pred, np.isin(classes, list(distractors)))
    keep_gt = (gt.score != 0) & (classes == PEDESTRIAN)
    return gt.select(keep_gt), pred.select(keep_pred)


def _jrdb_attr(gt: MotTable, col: int, what: str) -> np.ndarray:
    if len(gt) and gt.extra.shape[1] <= col:
        raise PstrackError(f"gt has no JRDB {what} column (read JRDB labels with pstrack.data.jrdb)",
                           gt.path)
    return gt.extra[:, col] if len(gt) else np.zeros(0)


def preprocess(benchmark: str, gt: MotTable, pred: MotTable) -> tuple[MotTable, MotTable]:
    """The gt and tracker rows ``benchmark`` scores (see the module docstring).

    Args:
        benchmark: one of :data:`BENCHMARKS`.
        gt: every gt row of one sequence (``read_gt(seq, evaluated_only=False)``).
        pred: the tracker rows of that sequence.
    """
    benchmark = check_benchmark(benchmark)
    if benchmark == "generic":
        return gt.select(gt.score != 0), pred
    if benchmark in _MOT_STYLE:
        return mot_challenge(gt, pred, _MOT_STYLE[benchmark])
    occluded = _jrdb_attr(gt, COL_OCCLUSION, "occlusion") >= FULLY_OCCLUDED
    if benchmark == "jrdb":
        return gt.select(~occluded), pred
    ignore = occluded | (_jrdb_attr(gt, COL_NO_EVAL, "no_eval") != 0)
    return gt.select(~ignore), pred.select(remove_matched(gt, pred, ignore))
