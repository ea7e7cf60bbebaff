"""The annotation-cost frontier: pstrack's label sets against CVAT's box keyframes (issue 35).

Usage::

    .venv/bin/python bench/label_cost.py --work runs/label_cost \\
        --data ../shared/data/PETS09-S2L1 --data ../shared/data/TUD-Campus --synth-seed 2001

For each sequence (its gt stands in for the labeller: every label set is made from the gt
boxes, the pseudo boxes are scored against them; no gt reaches TFP except as those labels):

- *interpolation*, box keyframes every K frames (``--box-every``) with CVAT's linear
  interpolation of the box corners between them; the first and the last frame of every track
  segment (a run of consecutive frames) are keyframes, as a CVAT track's are;
- *clicks*, every K-th frame (``--click-every``, first and last frame keyed likewise), with 0
  and 8 px of hand error per axis (``--noise``), the frames between filled by linear
  interpolation (``pstrack propagate``'s default), then TFP (``pstrack pseudo`` with
  ``--segmenter grabcut``, ``--segmenter`` here);
- *boxes + clicks*, box keyframes every K_b (``--mix-box-every``; 0: the first and last frame
  only) and clicks every K_c (``--mix-click-every``) between them (8 px of hand error), the box
  keyframes written as drawn boxes (``<points>/drawn/``) and their centres as points, filled
  by ``propagate``, then TFP.

Cost: a box 8.5 s, a click 0.8 s (the middles of 7-10 s and 0.7-0.9 s, the paper's figures,
:data:`pstrack.labels.points.SECONDS_PER_BOX`), given as seconds per object per 100 frames
and as a share of a box on every frame. Prints every label set's mean IoU to gt (over every gt
box) and share of gt boxes at IoU >= 0.5, then per budget the best interpolation and the best
pstrack label set of no more seconds, the same under the extreme cost ratios (box 7 s with a
click 0.9 s; box 10 s with a click 0.7 s), and the issue's targets; writes
``<work>/frontier.png`` (matplotlib) and ``<work>/results.json``. TFP outputs are cached per
label set under ``<work>/<sequence>/<label set>/`` (a rerun resumes).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.labels.drawn_boxes import DrawnBoxes, drawn_boxes_path, write_drawn_boxes
from pstrack.labels.points import SECONDS_PER_BOX, SECONDS_PER_POINT, PointTable, points_path, write_points
from pstrack.labels.propagate import propagate_points
from pstrack.labels.pseudo_boxes import PseudoTable, read_pseudo

BOX_S, CLICK_S = float(np.mean(SECONDS_PER_BOX)), float(np.mean(SECONDS_PER_POINT))
BUDGETS = (0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.15)


def track_segments(gt) -> list[np.ndarray]:
    """Row indices of every run of consecutive frames of one gt track, in frame order."""
    out = []
    order = np.lexsort((gt.frame, gt.id))
    ids, frames = gt.id[order], gt.frame[order]
    cut = np.flatnonzero((np.diff(ids) != 0) | (np.diff(frames) != 1)) + 1
    for piece in np.split(order, cut):
        if len(piece):
            out.append(piece)
    return out


def keyed(frames: np.ndarray, every: int) -> np.ndarray:
    """Keyframes of one segment: the first, the last and every ``every``-th after the first
    (``every`` 0: the first and the last only; -1: the first only)."""
    key = np.zeros(len(frames), bool)
    key[[0] if every < 0 else [0, -1]] = True
    if every > 0:
        key |= (frames - frames[0]) % every == 0
    return key


def interpolated(gt, every: int) -> tuple[PseudoTable, int]:
    """CVAT's linear interpolation of box keyframes every ``every`` frames: the table (one
    box per gt box) and the number of keyframes drawn."""
    xyxy = np.zeros((len(gt), 4))
    n = 0
    for seg in track_segments(gt):
        f = gt.frame[seg]
        key = keyed(f, every)
        n += int(key.sum())
        for c in range(4):
            xyxy[seg, c] = np.interp(f, f[key], gt.xyxy[seg][key, c])
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    ones = np.ones(len(gt))
    return PseudoTable.make(gt.frame, gt.id, xywh, ones, ones, ones), n


def label_set(gt, click_every: int | None, noise: float, box_every: int | None, rng, size
              ) -> tuple[PointTable, DrawnBoxes | None, int, int]:
    """Keyframe clicks every ``click_every`` frames (``None``: no clicks) with ``noise`` px of
    hand error, box keyframes every ``box_every`` (``None``: none), the frames between filled
    by ``propagate``. Returns ``(points, drawn boxes or None, boxes drawn, clicks made)``; a
    box keyframe's point is its centre (no click there)."""
    frames, ids, xy, boxes = [], [], [], []
    n_click = 0
    centre = gt.xywh[:, :2] + gt.xywh[:, 2:] / 2
    for seg in track_segments(gt):
        f = gt.frame[seg]
        is_box = keyed(f, box_every) if box_every is not None else np.zeros(len(f), bool)
        is_click = (keyed(f, click_every) if click_every is not None else np.zeros(len(f), bool)) & ~is_box
        c = centre[seg].copy()
        c[is_click] += rng.normal(0.0, noise, (int(is_click.sum()), 2)) if noise > 0 else 0.0
        pick = is_box | is_click
        frames.append(f[pick]); ids.append(gt.id[seg][pick]); xy.append(c[pick])
        boxes += [seg[r] for r in np.flatnonzero(is_box)]
        n_click += int(is_click.sum())
    xy = np.concatenate(xy)
    xy[:, 0] = np.clip(xy[:, 0], 0, size[0] - 1)
    xy[:, 1] = np.clip(xy[:, 1], 0, size[1] - 1)
    keys = PointTable.make(np.concatenate(frames), np.concatenate(ids), xy).sorted()
    spacing = max(k for k in (click_every, box_every, 1) if k is not None)
    gap = spacing if spacing > 0 else int(gt.frame.max())
    points = propagate_points(keys, "linear", max_gap=gap, image_size=size)
    drawn = DrawnBoxes.make(gt.frame[boxes], gt.id[boxes], inside(gt.xywh[boxes], size)) if boxes else None
    return points, drawn, len(boxes), n_click


def inside(xywh: np.ndarray, size) -> np.ndarray:
    """Boxes (top-left xywh pixels) as drawn: one whose centre lies outside the image is
    clipped to it (a labeller draws the visible part); the others as they are."""
    out = np.array(xywh, np.float64, copy=True)
    c = out[:, :2] + out[:, 2:] / 2
    off = (c[:, 0] < 0) | (c[:, 1] < 0) | (c[:, 0] > size[0]) | (c[:, 1] > size[1])
    if off.any():
        xyxy = np.concatenate([out[off, :2], out[off, :2] + out[off, 2:]], axis=1)
        xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0, size[0])
        xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0, size[1])
        out[off] = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    return out


def run_tfp(seq, name: str, points: PointTable, drawn: DrawnBoxes | None, work: Path, threads: int,
            segmenter: str = "grabcut") -> PseudoTable:
    """``pstrack pseudo`` (the defaults but ``segmenter``) on one label set, cached under
    ``work/name``."""
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    folder = work / name
    out = folder / "pseudo" / f"{seq.name}.txt"
    if not out.is_file():
        write_points(points_path(folder / "points", seq.name), points)
        if drawn is not None:
            write_drawn_boxes(drawn_boxes_path(folder / "points", seq.name), drawn)
        cfg = PseudoConfig(data=str(seq.path), points=str(folder / "points"), out=str(folder / "pseudo"),
                           segmenter=segmenter, segmenter_threads=threads)
        pseudo_label(cfg, progress=False)
    return read_pseudo(out)


def record(family: str, setting: str, q: dict, n_box: int, n_click: int, n_gt: int, box_every=None) -> dict:
    seconds = n_box * BOX_S + n_click * CLICK_S
    return {"family": family, "box_every": box_every, "setting": setting, "mean_iou": round(float(q["mean_iou"]), 4),
            "iou50": round(float(q["frac_iou50"]), 4), "boxes": n_box, "clicks": n_click,
            "s_per_100": round(100 * seconds / n_gt, 2), "share": round(seconds / (n_gt * BOX_S), 4)}


def share_at(r: dict, n_gt: int, box_s: float, click_s: float) -> float:
    """A label set's seconds as a share of a box on every frame at other per-label seconds."""
    return (r["boxes"] * box_s + r["clicks"] * click_s) / (n_gt * box_s)


def frontier(rows: list[dict], n_gt: int, box_s: float = BOX_S, click_s: float = CLICK_S,
             hand_error_only: bool = False) -> list[dict]:
    """Per budget: the best interpolation and the best pstrack label set of no more seconds
    (interpolation below its floor: its cheapest set, marked ``floor``); ``hand_error_only``:
    among the pstrack sets whose clicks have hand error (not the exact ones)."""
    out = []
    interp = [r for r in rows if r["family"] == "interpolation"]
    ours = [r for r in rows if r["family"] != "interpolation"
            and not (hand_error_only and r["setting"].endswith(" 0 px"))]
    cheapest = min(interp, key=lambda r: share_at(r, n_gt, box_s, click_s))
    for b in BUDGETS:
        fit_i = [r for r in interp if share_at(r, n_gt, box_s, click_s) <= b]
        best_i = max(fit_i, key=lambda r: r["mean_iou"]) if fit_i else cheapest
        fit_p = [r for r in ours if share_at(r, n_gt, box_s, click_s) <= b]
        best_p = max(fit_p, key=lambda r: r["mean_iou"]) if fit_p else None
        out.append({"budget": b, "interp": best_i, "interp_floor": not fit_i, "pstrack": best_p})
    return out


def targets(front: list[dict], rows: list[dict]) -> list[str]:
    """The issue's targets on one sequence, one line each."""
    lines = []
    for f in front:
        i, p = f["interp"], f["pstrack"]
        if p is None:
            lines.append(f"budget {f['budget']}: no pstrack label set that cheap")
            continue
        if f["budget"] <= 0.05 and f["budget"] >= 0.01:
            ok = p["mean_iou"] >= i["mean_iou"]
            lines.append(f"budget {f['budget']}: pstrack {p['mean_iou']:.3f} >= interpolation {i['mean_iou']:.3f}"
                         f"{' (its floor)' if f['interp_floor'] else ''}: {'met' if ok else 'NOT met'}")
        if f["budget"] == 0.1:
            ok = p["mean_iou"] >= i["mean_iou"] - 0.03
            lines.append(f"budget 0.1: pstrack {p['mean_iou']:.3f} within 0.03 of interpolation {i['mean_iou']:.3f}: "
                         f"{'met' if ok else 'NOT met'}")
    near = [r for r in rows if r["family"] != "interpolation" and r["share"] <= 0.035]
    best = max((r["mean_iou"] for r in near), default=float("nan"))
    lines.append(f"about 0.03 (<= 0.035): best pstrack mean IoU {best:.3f} >= 0.85: {'met' if best >= 0.85 else 'NOT met'}")
    interp = {r["box_every"]: r for r in rows if r["family"] == "interpolation"}
    for r in rows:
        if r["family"] == "boxes + clicks":
            alone = interp.get(r["box_every"])
            if alone is not None:
                ok = r["mean_iou"] >= alone["mean_iou"]
                lines.append(f"{r['setting']}: {r['mean_iou']:.3f} vs the same boxes interpolated "
                             f"{alone['mean_iou']:.3f}: {'met' if ok else 'NOT met'}")
    return lines


def format_rows(rows: list[dict]) -> str:
    out = ["| label set | setting | mean IoU | IoU >= 0.5 | s / object / 100 frames | share of dense boxes |",
           "|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["share"]):
        out.append(f"| {r['family']} | {r['setting']} | {r['mean_iou']:.3f} | {r['iou50']:.3f} | "
                   f"{r['s_per_100']:.1f} | {r['share']:.4f} |")
    return "\n".join(out)


def format_frontier(front: list[dict]) -> str:
    out = ["| budget | interpolation | mean IoU | IoU >= 0.5 | best pstrack | mean IoU | IoU >= 0.5 |",
           "|---|---|---|---|---|---|---|"]
    for f in front:
        i, p = f["interp"], f["pstrack"]
        name_i = f"{i['setting']}{' (floor ' + format(i['share'], '.3f') + ')' if f['interp_floor'] else ''}"
        ps = (f"{p['family']} {p['setting']} ({p['share']:.3f}) | {p['mean_iou']:.3f} | {p['iou50']:.3f}"
              if p else "- | - | -")
        out.append(f"| {f['budget']} | {name_i} | {i['mean_iou']:.3f} | {i['iou50']:.3f} | {ps} |")
    return "\n".join(out)


def plot(results: dict, path: Path) -> str:
    """Mean IoU and share at IoU >= 0.5 against seconds per object per 100 frames, one row
    of panels per sequence; returns a line saying what was written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed: no plot"
    names = list(results)
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 3.6 * len(names)), squeeze=False)
    styles = {"interpolation": ("k", "s-"), "clicks 0 px": ("tab:blue", "o--"), "clicks 8 px": ("tab:orange", "o--"),
              "boxes + clicks": ("tab:green", "^")}
    for ax_row, name in zip(axes, names):
        rows = results[name]["rows"]
        for col, key in enumerate(("mean_iou", "iou50")):
            ax = ax_row[col]
            for fam, (colour, style) in styles.items():
                sel = sorted((r for r in rows if _family(r) == fam), key=lambda r: r["s_per_100"])
                if sel:
                    ax.plot([r["s_per_100"] for r in sel], [r[key] for r in sel], style, color=colour, label=fam)
            ax.set_xscale("log")
            ax.set_xlabel("labelling seconds per object per 100 frames")
            ax.set_ylabel("mean IoU to gt" if key == "mean_iou" else "share of gt boxes at IoU >= 0.5")
            ax.set_title(name)
            ax.grid(alpha=0.3)
        ax_row[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return f"plot -> {path}"


def _family(r: dict) -> str:
    if r["family"] == "clicks":
        return f"clicks {r['setting'].split(', ')[1]}"
    return r["family"]


def sequence_rows(seq, args, work: Path) -> tuple[list[dict], int]:
    gt = read_gt(seq)
    gt = gt.select(gt.score != 0)
    n_gt = len(gt)
    rows = []
    for k in args.box_every:
        table, n = interpolated(gt, k)
        rows.append(record("interpolation", f"K={k}" if k else "first + last", pseudo_quality(table, gt), n, 0,
                           n_gt, k))
    size = (seq.width, seq.height)
    for k in args.click_every:
        for noise in args.noise:
            rng = np.random.default_rng([args.seed, k, int(noise * 10)])
            pts, _, nb, nc = label_set(gt, k, noise, None, rng, size)
            table = run_tfp(seq, f"clicks_k{k}_n{noise:g}", pts, None, work, args.threads, args.segmenter)
            rows.append(record("clicks", f"K={k}, {noise:g} px", pseudo_quality(table, gt), nb, nc, n_gt))
            print(f"  {seq.name} clicks K={k} {noise:g} px: {rows[-1]['mean_iou']:.3f}", flush=True)
    for kb in args.mix_box_every:
        for kc in args.mix_click_every:
            rng = np.random.default_rng([args.seed, 1000 + kb, kc])
            pts, drawn, nb, nc = label_set(gt, kc, args.mix_noise, kb, rng, size)
            table = run_tfp(seq, f"mix_b{kb}_c{kc}_n{args.mix_noise:g}", pts, drawn, work, args.threads, args.segmenter)
            boxes = {0: "boxes first + last", -1: "a box on the first frame"}.get(kb, f"boxes K_b={kb}")
            rows.append(record("boxes + clicks", f"{boxes}, clicks K_c={kc}, {args.mix_noise:g} px",
                               pseudo_quality(table, gt), nb, nc, n_gt, kb))
            print(f"  {seq.name} {rows[-1]['setting']}: {rows[-1]['mean_iou']:.3f}", flush=True)
    return rows, n_gt


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", action="append", default=[], help="a sequence folder with gt (repeatable)")
    ap.add_argument("--synth-seed", type=int, action="append", default=[],
                    help="also a synthetic sequence of this seed (pstrack synth, 1 sequence of 300 frames)")
    ap.add_argument("--work", required=True, help="output and cache folder")
    ap.add_argument("--box-every", type=_ints, default=[10, 20, 25, 30, 50, 100, 0],
                    help="interpolation: box keyframe spacings K (0: first and last frame only)")
    ap.add_argument("--click-every", type=_ints, default=[1, 10, 30], help="clicks: spacings K")
    ap.add_argument("--noise", type=lambda s: [float(v) for v in s.split(",")], default=[0.0, 8.0],
                    help="clicks: hand errors, px per axis")
    ap.add_argument("--mix-box-every", type=_ints, default=[-1, 0, 50],
                    help="boxes + clicks: box spacings K_b (0: first and last frame; -1: first frame only)")
    ap.add_argument("--mix-click-every", type=_ints, default=[10, 30], help="boxes + clicks: click spacings K_c")
    ap.add_argument("--mix-noise", type=float, default=8.0, help="boxes + clicks: the clicks' hand error, px")
    ap.add_argument("--seed", type=int, default=0, help="seed of the hand error")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--segmenter", default="grabcut",
                    help="TFP's segmenter (default grabcut, the offline one; auto: pstrack pseudo's default, "
                         "which runs grabcut and blazepose and keeps one, twice the time)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    import cv2

    cv2.setNumThreads(args.threads)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    seqs = [open_sequence(d) for d in args.data]
    for s in args.synth_seed:
        from pstrack.data.synthetic import generate_dataset

        root = work / f"synth{s}"
        if not root.is_dir():
            generate_dataset(root, num_seqs=1, num_frames=300, seed=s, prefix=f"synth{s}-")
        seqs += find_sequences(root)
    if not seqs:
        sys.exit("give --data and/or --synth-seed")
    results = {}
    for seq in seqs:
        rows, n_gt = sequence_rows(seq, args, work / seq.name)
        results[seq.name] = {"rows": rows, "n_gt": n_gt, "frontier": frontier(rows, n_gt)}
    for name, res in results.items():
        print(f"\n## {name} ({res['n_gt']} gt boxes)\n")
        print(format_rows(res["rows"]))
        print(f"\nFrontier (box {BOX_S:g} s, click {CLICK_S:g} s):\n")
        print(format_frontier(res["frontier"]))
        res["frontier_hand_error"] = frontier(res["rows"], res["n_gt"], hand_error_only=True)
        print("\nThe same, pstrack's clicks with hand error only:\n")
        print(format_frontier(res["frontier_hand_error"]))
        for box_s, click_s in ((SECONDS_PER_BOX[0], SECONDS_PER_POINT[1]), (SECONDS_PER_BOX[1], SECONDS_PER_POINT[0])):
            front = frontier(res["rows"], res["n_gt"], box_s, click_s)
            print(f"\nBox {box_s:g} s, click {click_s:g} s: at each budget interpolation / pstrack: " + "; ".join(
                f"{f['budget']}: {f['interp']['mean_iou']:.3f} / "
                + (f"{f['pstrack']['mean_iou']:.3f}" if f["pstrack"] else "-") for f in front))
        print("\nTargets:")
        for line in targets(res["frontier"], res["rows"]):
            print("- " + line)
    (work / "results.json").write_text(json.dumps(results, indent=1))
    print("\n" + plot(results, work / "frontier.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
