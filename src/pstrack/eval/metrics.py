"""Scoring tracker output: HOTA, CLEAR, Identity (through TrackEval 1.3.0's metric classes)
and track-level OSPA, per sequence and combined.

Which gt and tracker rows count is the benchmark's own rule (:mod:`pstrack.eval.benchmarks`:
``generic``, the default, drops gt rows with conf == 0 and nothing else, the MOT15 protocol;
``mot17``/``mot20``/``dancetrack``/``sportsmot`` apply TrackEval's MOTChallenge
preprocessing, ``jrdb`` the JRDB toolkit's); the similarity
between a gt and a predicted box is their box IoU; CLEAR and Identity count a match at
IoU >= 0.5; HOTA averages over its 19 thresholds 0.05 ... 0.95.

Levels of the API:

- :func:`evaluate` — a dataset root and a folder of ``<sequence>.txt`` predictions.
- :func:`evaluate_sequence` — two :class:`~pstrack.data.motio.MotTable` (gt and prediction),
  optionally restricted to a frame range; returns the figures as a flat dict.
- :func:`score_sequence` / :func:`combine_scores` / :func:`summarise` — the raw TrackEval
  results, for callers that combine their own choice of sequences or frame ranges.
- :func:`format_table` — the text table of an :func:`evaluate` result.

All figures are fractions in [0, 1] (not percentages) except the counts; MOTP and LocA are
similarities (mean IoU of the matches), OSPA is a distance in [0, c] (lower is better).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pstrack.boxes import iou_matrix
from pstrack.data.groundtruth import read_gt
from pstrack.data.motio import MotTable, read_mot
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError, warn
from pstrack.eval.benchmarks import check_benchmark, preprocess
from pstrack.eval.ospa import (
    DEFAULT_CUTOFF,
    DEFAULT_ORDER,
    ospa2_from_similarity,
    rows_per_frame,
)

IOU_THRESHOLD = 0.5   # CLEAR / Identity match threshold (MOTChallenge)

# name in pstrack's output -> (TrackEval metric, field). HOTA array fields are averaged
# over the alpha thresholds, as TrackEval reports them.
_FIELDS: dict[str, tuple[str, str]] = {
    "HOTA": ("HOTA", "HOTA"), "DetA": ("HOTA", "DetA"), "AssA": ("HOTA", "AssA"),
    "LocA": ("HOTA", "LocA"), "DetRe": ("HOTA", "DetRe"), "DetPr": ("HOTA", "DetPr"),
    "AssRe": ("HOTA", "AssRe"), "AssPr": ("HOTA", "AssPr"), "HOTA(0)": ("HOTA", "HOTA(0)"),
    "LocA(0)": ("HOTA", "LocA(0)"),
    "MOTA": ("CLEAR", "MOTA"), "MOTP": ("CLEAR", "MOTP"), "MODA": ("CLEAR", "MODA"),
    "Recall": ("CLEAR", "CLR_Re"), "Precision": ("CLEAR", "CLR_Pr"),
    "TP": ("CLEAR", "CLR_TP"), "FP": ("CLEAR", "CLR_FP"), "FN": ("CLEAR", "CLR_FN"),
    "IDSW": ("CLEAR", "IDSW"), "Frag": ("CLEAR", "Frag"),
    "MT": ("CLEAR", "MT"), "PT": ("CLEAR", "PT"), "ML": ("CLEAR", "ML"),
    "IDF1": ("Identity", "IDF1"), "IDP": ("Identity", "IDP"), "IDR": ("Identity", "IDR"),
    "IDTP": ("Identity", "IDTP"), "IDFP": ("Identity", "IDFP"), "IDFN": ("Identity", "IDFN"),
    "OSPA": ("OSPA", "OSPA"), "OSPA_LOC": ("OSPA", "OSPA_LOC"), "OSPA_CARD": ("OSPA", "OSPA_CARD"),
    "GT_dets": ("Count", "GT_Dets"), "Pred_dets": ("Count", "Dets"),
    "GT_ids": ("Count", "GT_IDs"), "Pred_ids": ("Count", "IDs"), "Frames": ("Count", "Frames"),
}
_INT_KEYS = {"TP", "FP", "FN", "IDSW", "Frag", "MT", "PT", "ML", "IDTP", "IDFP", "IDFN",
             "GT_dets", "Pred_dets", "GT_ids", "Pred_ids", "Frames"}
SUMMARY_KEYS: tuple[str, ...] = tuple(_FIELDS)

TABLE_COLUMNS: tuple[str, ...] = ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDP",
                                  "IDR", "Recall", "Precision", "IDSW", "FP", "FN", "MT", "ML",
                                  "OSPA")

_METRICS = None


def _metric_objects() -> dict:
    """TrackEval metric instances (created once; they hold no per-sequence state)."""
    global _METRICS
    if _METRICS is None:
        from trackeval import metrics

        cfg = {"THRESHOLD": IOU_THRESHOLD, "PRINT_CONFIG": False}
        _METRICS = {"HOTA": metrics.HOTA(), "CLEAR": metrics.CLEAR(dict(cfg)),
                    "Identity": metrics.Identity(dict(cfg)), "Count": metrics.Count()}
    return _METRICS


def _check_unique_ids(table: MotTable, what: str) -> None:
    """Raise :class:`PstrackError` at the first row repeating an id within its frame."""
    if len(table) < 2:
        return
    order = np.lexsort((table.line, table.id, table.frame))
    f, i = table.frame[order], table.id[order]
    dup = np.flatnonzero((f[1:] == f[:-1]) & (i[1:] == i[:-1]))
    if len(dup):
        row = order[dup[0] + 1]
        raise PstrackError(f"{what} has id {int(table.id[row])} twice in frame {int(table.frame[row])}",
                           table.path, int(table.line[row]))


def _frame_window(gt: MotTable, pred: MotTable, frames: tuple[int, int] | None,
                  num_frames: int | None) -> tuple[int, int]:
    if frames is not None:
        first, last = (int(v) for v in frames)
        if first < 1 or last < first:
            raise PstrackError(f"bad frame range {first}-{last}: need 1 <= first <= last")
        return first, last
    last = max(int(num_frames or 0), int(gt.frame.max(initial=0)), int(pred.frame.max(initial=0)))
    return 1, last


def trackeval_data(gt: MotTable, pred: MotTable, frames: tuple[int, int] | None = None,
                   num_frames: int | None = None) -> dict:
    """The per-sequence data dict TrackEval's metric classes take.

    Args:
        gt: evaluated gt rows (xywh pixels; drop conf == 0 rows before, e.g. with
            ``read_gt(seq, evaluated_only=True)``).
        pred: tracker rows (xywh pixels).
        frames: ``(first, last)`` 1-based inclusive: only rows on these frames count, and
            they are the time steps. ``None``: frames ``1 .. max(num_frames, last row)``.
        num_frames: length of the sequence (time steps with no rows still count for
            ``Frames``); ignored with ``frames``.

    Returns a dict with ``gt_ids``/``tracker_ids`` (one int array per frame, ids relabelled
    to ``0..n-1``), ``similarity_scores`` (per-frame ``(n_gt, n_pred)`` box IoU, float64),
    ``num_gt_dets``, ``num_tracker_dets``, ``num_gt_ids``, ``num_tracker_ids``,
    ``num_timesteps`` and ``frames`` (the frame number of each time step).
    """
    first, last = _frame_window(gt, pred, frames, num_frames)
    if frames is not None:
        gt = gt.select((gt.frame >= first) & (gt.frame <= last))
        pred = pred.select((pred.frame >= first) & (pred.frame <= last))
    _check_unique_ids(gt, "gt")
    _check_unique_ids(pred, "prediction")
    steps = np.arange(first, last + 1, dtype=np.int64)
    gt_uid, gt_idx = np.unique(gt.id, return_inverse=True)
    pr_uid, pr_idx = np.unique(pred.id, return_inverse=True)
    gt_box, pr_box = gt.xyxy, pred.xyxy
    gt_rows = rows_per_frame(gt.frame, steps)
    pr_rows = rows_per_frame(pred.frame, steps)
    return {
        "gt_ids": [gt_idx[r].astype(int) for r in gt_rows],
        "tracker_ids": [pr_idx[r].astype(int) for r in pr_rows],
        "similarity_scores": [iou_matrix(gt_box[a], pr_box[b]).astype(np.float64)
                              for a, b in zip(gt_rows, pr_rows)],
        "num_gt_dets": int(len(gt)),
        "num_tracker_dets": int(len(pred)),
        "num_gt_ids": int(len(gt_uid)),
        "num_tracker_ids": int(len(pr_uid)),
        "num_timesteps": int(len(steps)),
        "frames": steps,
    }


def score_data(data: dict, ospa_cutoff: float = DEFAULT_CUTOFF,
               ospa_order: float = DEFAULT_ORDER) -> dict[str, dict]:
    """Raw results of one sequence: ``{"HOTA", "CLEAR", "Identity", "Count", "OSPA"}``, each
    the metric's own result dict (TrackEval fields; OSPA: ``OSPA``, ``OSPA_LOC``,
    ``OSPA_CARD``). ``data`` is a :func:`trackeval_data` dict."""
    raw = {name: metric.eval_sequence(data) for name, metric in _metric_objects().items()}
    raw["OSPA"] = ospa2_from_similarity(data["gt_ids"], data["tracker_ids"], data["similarity_scores"],
                                        data["num_gt_ids"], data["num_tracker_ids"],
                                        ospa_cutoff, ospa_order)
    return raw


def score_sequence(gt: MotTable, pred: MotTable, frames: tuple[int, int] | None = None,
                   num_frames: int | None = None, ospa_cutoff: float = DEFAULT_CUTOFF,
                   ospa_order: float = DEFAULT_ORDER) -> dict[str, dict]:
    """Raw results (see :func:`score_data`) of ``pred`` against ``gt`` (both xywh pixels);
    ``frames``/``num_frames`` as in :func:`trackeval_data`."""
    return score_data(trackeval_data(gt, pred, frames, num_frames), ospa_cutoff, ospa_order)


def combine_scores(raws: list[dict[str, dict]]) -> dict[str, dict]:
    """Combine raw per-sequence results as TrackEval does (``combine_sequences``: counts
    summed, HOTA association terms weighted by their true positives); OSPA is the mean
    over the sequences (JRDB's way)."""
    if not raws:
        raise ValueError("no sequence results to combine")
    objs = _metric_objects()
    out = {name: objs[name].combine_sequences({str(k): r[name] for k, r in enumerate(raws)})
           for name in objs}
    out["Count"]["Frames"] = sum(int(r["Count"]["Frames"]) for r in raws)
    out["OSPA"] = {k: float(np.mean([r["OSPA"][k] for r in raws])) for k in raws[0]["OSPA"]}
    return out


def summarise(raw: dict[str, dict]) -> dict[str, float | int]:
    """Flat figures of a raw result: the keys of :data:`SUMMARY_KEYS`, plain Python numbers
    (HOTA-family values averaged over the alpha thresholds)."""
    out: dict[str, float | int] = {}
    for key, (metric, field) in _FIELDS.items():
        value = raw[metric][field]
        value = float(np.mean(value)) if np.ndim(value) else value
        out[key] = int(round(float(value))) if key in _INT_KEYS else float(value)
    return out


def evaluate_sequence(gt: MotTable, pred: MotTable, frames: tuple[int, int] | None = None,
                      num_frames: int | None = None, ospa_cutoff: float = DEFAULT_CUTOFF,
                      ospa_order: float = DEFAULT_ORDER) -> dict[str, float | int]:
    """Score one sequence: ``pred`` (tracker rows) against ``gt`` (evaluated gt rows), both
    top-left xywh pixels with 1-based frames.

    Args:
        frames: ``(first, last)`` inclusive, e.g. ``(398, 795)``: score only those frames
            (rows of both tables outside are ignored).
        num_frames: sequence length, when ``frames`` is not given (only ``Frames`` depends on it).
        ospa_cutoff, ospa_order: OSPA's ``c`` and ``p`` (see :mod:`pstrack.eval.ospa`).

    Returns the flat dict of :func:`summarise` (HOTA, DetA, AssA, LocA, MOTA, MOTP, IDF1,
    IDP, IDR, Recall, Precision, IDSW, FP, FN, MT, PT, ML, OSPA, ...). An id twice in one
    frame raises :class:`PstrackError` naming the file and line.
    """
    return summarise(score_sequence(gt, pred, frames, num_frames, ospa_cutoff, ospa_order))


def _prediction_files(pred_dir: Path) -> dict[str, Path]:
    if not pred_dir.is_dir():
        raise PstrackError("prediction folder does not exist", pred_dir)
    return {p.stem: p for p in sorted(pred_dir.glob("*.txt")) if p.is_file()}


def evaluate(gt_root: str | Path, pred_dir: str | Path, split: str | None = None,
             seqmap: str | Path | None = None, ospa_cutoff: float = DEFAULT_CUTOFF,
             ospa_order: float = DEFAULT_ORDER, benchmark: str = "generic") -> dict:
    """Score a folder of tracker output against the gt of a dataset.

    Args:
        gt_root: a sequence or dataset root (see ``pstrack.data.sequence.find_sequences``;
            ``split``/``seqmap`` select sequences as there). Frames need not be there:
            ``seqinfo.ini`` and ``gt/gt.txt`` per sequence are enough (TrackEval's
            ``data/gt/mot_challenge/`` layout, the labels-only downloads).
        pred_dir: folder of ``<sequence name>.txt`` MOT files (``frame,id,x,y,w,h,...``,
            top-left xywh pixels).
        benchmark: whose rules pick the scored rows (:data:`pstrack.eval.benchmarks.BENCHMARKS`).
            Every mode but ``generic`` counts ``seqLength`` time steps, as TrackEval does.

    A ``.txt`` file naming no sequence under ``gt_root`` is an error naming that file (one
    naming a sequence left out by ``seqmap`` is skipped with a warning); a sequence with no
    file is scored as empty output, with a warning; a prediction on a frame the sequence
    does not have is an error naming the file and line.

    Returns ``{"sequences": {name: figures}, "combined": figures, "missing": [names],
    "settings": {...}}`` with ``figures`` as in :func:`evaluate_sequence`.
    """
    from trackeval import __version__ as trackeval_version

    benchmark = check_benchmark(benchmark)
    gt_root, pred_dir = Path(gt_root), Path(pred_dir)
    seqs = find_sequences(gt_root, split=split, seqmap=seqmap, frames_required=False)
    files = _prediction_files(pred_dir)
    chosen = {s.name for s in seqs}
    known = chosen if seqmap is None else {s.name for s in find_sequences(gt_root, split=split,
                                                                          frames_required=False)}
    for name, path in files.items():
        if name not in known:
            raise PstrackError(f"prediction for unknown sequence '{name}' (sequences under "
                               f"{gt_root}: {', '.join(sorted(known))})", path)
        if name not in chosen:
            warn(f"{path}: sequence '{name}' is not in the seqmap; skipped")
    raws: dict[str, dict] = {}
    missing: list[str] = []
    for seq in seqs:
        gt = read_gt(seq, evaluated_only=False)
        path = files.get(seq.name)
        if path is None:
            warn(f"no prediction file {pred_dir / (seq.name + '.txt')}: sequence '{seq.name}' "
                 "is scored as empty output")
            missing.append(seq.name)
            pred = MotTable.empty()
        else:
            pred = read_mot(path, what="prediction")
            # a tracker's box off the frame (a motion model running on) is scored as the
            # benchmarks' toolkits score it, a false positive, and said so
            seq.check_labelled_boxes(pred.frame, pred.xywh, pred.line, path, "prediction", refuse=False)
        gt, pred = preprocess(benchmark, gt, pred)
        num_frames = seq.length if benchmark != "generic" else max(seq.frame_numbers, default=seq.length)
        raws[seq.name] = score_sequence(gt, pred, num_frames=num_frames,
                                        ospa_cutoff=ospa_cutoff, ospa_order=ospa_order)
    return {
        "sequences": {name: summarise(raw) for name, raw in raws.items()},
        "combined": summarise(combine_scores(list(raws.values()))),
        "missing": missing,
        "settings": {"gt_root": str(gt_root), "pred_dir": str(pred_dir), "split": split,
                     "benchmark": benchmark,
                     "seqmap": None if seqmap is None else str(seqmap),
                     "iou_threshold": IOU_THRESHOLD, "ospa_cutoff": float(ospa_cutoff),
                     "ospa_order": float(ospa_order), "trackeval": trackeval_version},
    }


def format_table(result: dict, columns: tuple[str, ...] = TABLE_COLUMNS) -> str:
    """Text table of an :func:`evaluate` result: one row per sequence, then ``COMBINED``.
    Fractions are printed with 4 decimals, counts as integers."""
    rows = list(result["sequences"].items()) + [("COMBINED", result["combined"])]
    cells = [["sequence", *columns]]
    for name, figs in rows:
        cells.append([name] + [str(figs[c]) if c in _INT_KEYS else f"{figs[c]:.4f}" for c in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
    lines = []
    for k, r in enumerate(cells):
        lines.append("  ".join([r[0].ljust(widths[0])] + [v.rjust(w) for v, w in zip(r[1:], widths[1:])]))
        if k == 0:
            lines.append("-" * len(lines[0]))
    return "\n".join(lines) + "\n"
