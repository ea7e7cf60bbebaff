"""Where a detector trained by ``bench/pets.py`` misses people: its recall on the fit frames
against the scored frames, split by where the person is in the frame, how tall, and how much
another person overlaps them.

It reads a finished ``bench/pets.py`` work folder. For each seed and mode it loads the scored
model (the checkpoint chosen on validation, ``run_<mode>/val_best.pt``), detects the fit
frames and the scored frames at the run's precision, and counts each gt box as found when a
detection scoring at least the run's chosen first-pass threshold matches it (IoU >= 0.5,
one-to-one; :func:`pstrack.eval.validation.found_gt_boxes`, the rule of ``bench/pets.py``'s
recall figures). It chooses nothing: it is a diagnosis of a finished run. The scored frames'
gt is read here, as the final score reads it.

Groups (frame pixels): the box centre's row in thirds of the frame height (top / middle /
bottom) and its column in thirds of the width; the box height (``< 60``, ``60-90``, ``>= 90``
px); the largest IoU with another gt box of the frame (``0``, ``(0, 0.3)``, ``>= 0.3``).
Each line prints recall (and the number of gt boxes) on fit and scored frames and the gap.

Usage::

    .venv/bin/python bench/recall_regions.py --work runs/pets --seeds 0,1,2 [--modes box,points]
        [--fit-frames 1-317] [--eval-frames 398-795] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HEIGHT_BINS = (60.0, 90.0)        # box height edges, frame pixels
OVERLAP_BINS = (0.3,)             # IoU with the most overlapping other gt box


def _range(text: str) -> tuple[int, int]:
    a, b = (int(v) for v in text.split("-"))
    return a, b


def gt_groups(xyxy: np.ndarray, width: int, height: int) -> dict[str, np.ndarray]:
    """Group labels of one frame's gt boxes (``(N, 4)`` xyxy frame pixels) in a frame of
    ``width`` x ``height`` pixels: ``{'row', 'column', 'height', 'overlap'}`` -> ``(N,)``
    str labels (module doc)."""
    from pstrack.boxes import iou_matrix

    cx, cy = (xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2
    h = xyxy[:, 3] - xyxy[:, 1]
    third = np.array(["top", "middle", "bottom"])
    cols = np.array(["left", "centre", "right"])
    row = third[np.clip((3 * cy / height).astype(int), 0, 2)]
    column = cols[np.clip((3 * cx / width).astype(int), 0, 2)]
    hbin = np.array([f"h < {HEIGHT_BINS[0]:.0f}", f"h {HEIGHT_BINS[0]:.0f}-{HEIGHT_BINS[1]:.0f}",
                     f"h >= {HEIGHT_BINS[1]:.0f}"])[np.digitize(h, HEIGHT_BINS)]
    if len(xyxy) > 1:
        m = iou_matrix(xyxy, xyxy)
        np.fill_diagonal(m, 0.0)
        most = m.max(axis=1)
    else:
        most = np.zeros(len(xyxy))
    overlap = np.where(most <= 0, "overlap 0", np.where(most < OVERLAP_BINS[0], "overlap < 0.3", "overlap >= 0.3"))
    return {"row": row, "column": column, "height": hbin, "overlap": overlap}


def found_by_group(dets: dict[int, dict], gt, threshold: float, width: int, height: int) -> dict[str, list[int]]:
    """``{group label: [found, total]}`` over the frames of ``dets`` (frame -> detections in
    frame pixels) against ``gt`` (a MotTable), plus ``'all'``."""
    from pstrack.eval.validation import found_gt_boxes

    counts: dict[str, list[int]] = {"all": [0, 0]}
    for k, d in dets.items():
        g = gt.xyxy[gt.frame == k]
        if not len(g):
            continue
        hit = found_gt_boxes(g, d, threshold)
        counts["all"][0] += int(hit.sum())
        counts["all"][1] += len(g)
        for labels in gt_groups(g, width, height).values():
            for lab in np.unique(labels):
                inside = labels == lab
                c = counts.setdefault(str(lab), [0, 0])
                c[0] += int(hit[inside].sum())
                c[1] += int(inside.sum())
    return counts


ORDER = ("all", "top", "middle", "bottom", "left", "centre", "right",
         f"h < {HEIGHT_BINS[0]:.0f}", f"h {HEIGHT_BINS[0]:.0f}-{HEIGHT_BINS[1]:.0f}", f"h >= {HEIGHT_BINS[1]:.0f}",
         "overlap 0", "overlap < 0.3", "overlap >= 0.3")


def _recall(c) -> float:
    return 100.0 * c[0] / c[1] if c and c[1] else float("nan")


def table(fit: dict, scored: dict) -> list[str]:
    """Markdown rows ``| group | fit recall (n) | scored recall (n) | gap |``."""
    rows = []
    for g in ORDER:
        a, b = fit.get(g), scored.get(g)
        ra, rb = _recall(a), _recall(b)
        rows.append(f"| {g} | {ra:.1f} ({a[1] if a else 0}) | {rb:.1f} ({b[1] if b else 0}) | {ra - rb:.1f} |")
    return rows


def main(argv=None) -> int:
    import torch

    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import open_sequence
    from pstrack.eval.validation import detect_frames_of
    from pstrack.runs import load_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", required=True, help="a bench/pets.py work folder")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--modes", default="box,points")
    ap.add_argument("--data", default=None, help="the sequence (default: the one the work folder names)")
    ap.add_argument("--fit-frames", type=_range, default=(1, 317))
    ap.add_argument("--eval-frames", type=_range, default=None, help="default: the work folder's")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    out: dict = {}
    for seed in (int(s) for s in args.seeds.split(",")):
        folder = work / f"seed{seed}"
        record = folder / "pets.json"
        if not record.is_file():
            print(f"seed {seed}: no {record} (not finished); skipped")
            continue
        res = json.loads(record.read_text())
        seq = open_sequence(args.data or res["config"]["data"])
        gt = read_gt(seq)
        scored_frames = args.eval_frames or _range(res["config"]["eval_frames"])
        for mode in args.modes.split(","):
            s = res["scores"][mode]
            thr = float(s["recall"]["threshold"])
            model, cfg = load_model(folder / f"run_{mode}", device="cpu",
                                    weights=folder / f"run_{mode}" / "val_best.pt")
            bf16 = s.get("precision") == "bf16"
            counts = {}
            for name, frames in (("fit", args.fit_frames), ("scored", scored_frames)):
                dets = detect_frames_of(model, seq, cfg["input_size"], frames, "cpu", bf16=bf16)
                counts[name] = found_by_group(dets, gt, thr, seq.width, seq.height)
            out[f"{seed}:{mode}"] = {"threshold": thr, **counts}
            print(f"\nseed {seed}, {mode}: score >= {thr}, fit {args.fit_frames[0]}-{args.fit_frames[1]}, "
                  f"scored {scored_frames[0]}-{scored_frames[1]}, {'bf16' if bf16 else 'fp32'}")
            print("| group | fit recall (gt boxes) | scored recall (gt boxes) | gap |")
            print("|---|---|---|---|")
            print("\n".join(table(counts["fit"], counts["scored"])))
    for mode in args.modes.split(","):
        runs = [v for k, v in out.items() if k.endswith(f":{mode}")]
        if len(runs) < 2:
            continue
        print(f"\n{mode}, {len(runs)} seeds pooled:")
        print("| group | fit recall (gt boxes) | scored recall (gt boxes) | gap |")
        print("|---|---|---|---|")
        pooled = {name: {g: [sum(r[name].get(g, [0, 0])[i] for r in runs) for i in (0, 1)] for g in ORDER}
                  for name in ("fit", "scored")}
        print("\n".join(table(pooled["fit"], pooled["scored"])))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
