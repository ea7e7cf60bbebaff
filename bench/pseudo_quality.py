"""Pseudo-box quality of TFP variants on PETS09-S2L1 (all 795 frames) and TUD-Campus.

    .venv/bin/python bench/pseudo_quality.py [--noise SIGMA] [--frames N]

Points are synthesised from the gt box centres (the paper's protocol; ``--noise`` adds
N(0, sigma^2) pixels per axis). Every variant uses the default offline backend (GrabCut
with its motion cue): naive (no negatives, no prior), +negatives, the paper's causal TFP
and the project's default TFP (offline: Kalman smoother, two passes). Prints mean IoU,
fractions >= 0.5 / >= 0.7, Spearman(score, IoU), ms per object and total seconds, then
the issue's targets for the default. "default, clicks not smoothed" is the default without
its click-noise smoothing (``denoise="off"``; the same boxes as the default on exact
clicks). gt is used only to make points and to score.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import open_sequence
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.labels.points import synthesize_points
from pstrack.pseudo.background import sequence_background
from pstrack.pseudo.labelling import PseudoConfig, make_segmenter, tfp_config
from pstrack.pseudo.tfp import TFP

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SEQUENCES = ("PETS09-S2L1", "TUD-Campus")
VARIANTS = {
    "naive": dict(prior=False, negatives=False, recentre=False),
    "+negatives": dict(prior=False, recentre=False),
    "causal TFP (paper)": dict(mode="causal", recentre=False),
    "default TFP (offline)": dict(),
    "default, clicks not smoothed": dict(denoise="off"),
}
TARGET_IOU = {"PETS09-S2L1": 0.70, "TUD-Campus": 0.55}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", type=float, default=0.0, help="point noise sigma (pixels)")
    ap.add_argument("--frames", type=int, default=0, help="only the first N frames (0: all)")
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        print(f"no data at {DATA}", file=sys.stderr)
        return 1
    results = {}
    for name in SEQUENCES:
        seq = open_sequence(DATA / name)
        gt = read_gt(seq)
        if args.frames:
            gt = gt.select(gt.frame <= args.frames)
        pts = synthesize_points(gt, seq.width, seq.height, args.noise, np.random.default_rng(0))
        t0 = time.perf_counter()
        base = PseudoConfig()
        bg = sequence_background(seq, base.background_samples, base.motion_threshold)
        t_bg = time.perf_counter() - t0
        for label, over in VARIANTS.items():
            cfg = PseudoConfig(**over)
            seg = make_segmenter(cfg)
            seg.set_background(bg)
            t1 = time.perf_counter()
            tfp = TFP(seg, tfp_config(cfg))
            table = tfp.run(seq.frame, pts, seq.width, seq.height)
            dt = time.perf_counter() - t1 + t_bg
            q = pseudo_quality(table, gt)
            q["ms_per_object"] = 1000 * dt / max(len(pts), 1)
            q["seconds"] = dt
            results[(name, label)] = q
            print(f"{name:<12} {label:<22} meanIoU {q['mean_iou']:.3f}  >=0.5 {q['frac_iou50']:.3f}  "
                  f">=0.7 {q['frac_iou70']:.3f}  Spearman {q['spearman']:.3f}  "
                  f"{q['ms_per_object']:.1f} ms/obj  {dt:.1f} s"
                  + (f"  (click noise estimated {tfp.click_noise:.1f} px, smoothed: {tfp.denoised})"
                     if label == "default TFP (offline)" else ""), flush=True)
    print()
    print(f"| sequence | variant | mean IoU | >=0.5 | >=0.7 | Spearman | ms/object | total s |")
    print("|---|---|---|---|---|---|---|---|")
    for (name, label), q in results.items():
        print(f"| {name} | {label} | {q['mean_iou']:.3f} | {q['frac_iou50']:.3f} | {q['frac_iou70']:.3f} | "
              f"{q['spearman']:.3f} | {q['ms_per_object']:.1f} | {q['seconds']:.1f} |")
    print()
    ok_all = True
    for name in SEQUENCES:
        d, n = results[(name, "default TFP (offline)")], results[(name, "naive")]
        checks = [(f"mean IoU >= {TARGET_IOU[name]:.2f}", d["mean_iou"] >= TARGET_IOU[name]),
                  ("+0.03 over naive", d["mean_iou"] >= n["mean_iou"] + 0.03),
                  ("Spearman >= 0.3", d["spearman"] >= 0.3),
                  ("<= 60 ms per object", d["ms_per_object"] <= 60)]
        for what, ok in checks:
            ok_all &= ok
            print(f"target {name}: {what}: {'met' if ok else 'NOT MET'}")
    return 0 if ok_all else 3


if __name__ == "__main__":
    sys.exit(main())
