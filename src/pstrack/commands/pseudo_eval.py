"""``pstrack pseudo-eval``: quality of pseudo boxes against gt boxes.

Python: :func:`pseudo_eval` ``(gt_root, pseudo_dir, out=None) -> dict``.

Per sequence and overall: mean IoU of the pseudo boxes to the gt boxes (matched by
frame and id; a gt box without pseudo box counts 0), the fractions with IoU >= 0.5 and
>= 0.7, and the Spearman correlation of ``score`` with the true IoU (what UGL's
down-weighting relies on). gt is read here and nowhere else in the pseudo-label flow.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences
from pstrack.errors import PstrackError, warn
from pstrack.eval.pseudo_quality import pseudo_quality, summarise
from pstrack.folder_kind import check_report_file, report_lock
from pstrack.fsutil import atomic_write_text
from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo
from pstrack.commands import add_renamed

_FIELDS = ("n_gt", "n_matched", "n_failed", "mean_iou", "frac_iou50", "frac_iou70", "spearman")


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_renamed(p, "--data", "--gt", dest="gt", required=True, help="dataset root with gt/gt.txt per sequence")
    p.add_argument("--pseudo", required=True, help="pseudo-box folder (<sequence>.txt)")
    add_renamed(p, "--json", "--out", dest="out", help="write the figures as JSON to this file")


def run(args: argparse.Namespace) -> int:
    result = pseudo_eval(args.gt, args.pseudo, args.out)
    print(format_report(result))
    return 0


def pseudo_eval(gt_root: str | Path, pseudo_dir: str | Path, out: str | Path | None = None) -> dict:
    """Score every sequence of ``gt_root`` that has a pseudo-box file in ``pseudo_dir``.

    Returns ``{"sequences": {name: figures}, "overall": figures}`` with the figures of
    :func:`pstrack.eval.pseudo_quality.pseudo_quality` (without the per-row arrays); written as
    JSON to ``out`` when given.
    """
    if out is not None:
        check_report_file(out, {"gt": gt_root, "pseudo-box": pseudo_dir})
    per, skipped = {}, []
    for seq in find_sequences(gt_root):
        path = pseudo_path(pseudo_dir, seq.name)
        if not path.is_file() or seq.gt_path is None:
            skipped.append(seq.name)
            continue
        pseudo = read_pseudo(path)
        seq.check_labelled_boxes(pseudo.frame, pseudo.xywh, pseudo.line, path, "pseudo-box")
        per[seq.name] = pseudo_quality(pseudo, read_gt(seq))
        _check_ids_match(per[seq.name], len(pseudo), path, seq)
    if not per:
        raise PstrackError("no sequence has both a gt file and a pseudo-box file", pseudo_dir)
    if skipped:
        warn(f"{len(skipped)} sequence(s) of {gt_root} left out (no pseudo-box file in {pseudo_dir} "
             f"or no gt): {', '.join(skipped)}")
    result = {"sequences": {k: {f: v[f] for f in _FIELDS} for k, v in per.items()},
              "overall": {f: summarise(per)[f] for f in _FIELDS}}
    if out is not None:
        with report_lock(out):
            atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    return result


def _check_ids_match(quality: dict, n_pseudo: int, path: Path, seq) -> None:
    """Pseudo boxes are matched to gt boxes by (frame, id): ids that are not the gt's (clicks
    imported from a tool that numbers tracks its own way) would score as failures. None
    matching is an error, under half a warning."""
    if not n_pseudo:
        return
    matched = quality["n_matched"]
    msg = (f"{matched} of {n_pseudo} pseudo boxes share a frame and track id with a gt box of "
           f"'{seq.name}': pseudo-eval matches by id, so the points' ids must be the gt's")
    if matched == 0:
        raise PstrackError(msg, path)
    if matched < n_pseudo / 2:
        warn(f"{path}: {msg}")


def format_report(result: dict) -> str:
    """The figures of :func:`pseudo_eval` as a text table."""
    head = f"{'sequence':<28} {'boxes':>6} {'failed':>6} {'meanIoU':>8} {'>=0.5':>6} {'>=0.7':>6} {'Spearman':>9}"
    rows = [head]
    items = list(result["sequences"].items()) + [("OVERALL", result["overall"])]
    for name, r in items:
        rows.append(f"{name:<28} {r['n_gt']:>6} {r['n_failed']:>6} {r['mean_iou']:>8.3f} "
                    f"{r['frac_iou50']:>6.3f} {r['frac_iou70']:>6.3f} {r['spearman']:>9.3f}")
    return "\n".join(rows)
