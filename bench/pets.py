"""PETS09-S2L1 benchmark: point- vs box-supervised training of the same detector.

Protocol (the MOT "half" split): train on frames 1-397, score on frames 398-795.
- point-supervised: gt box centres of frames 1-397 -> TFP pseudo boxes (default offline
  GrabCut backend) -> PEWA + UGL training;
- box-supervised: the gt boxes of frames 1-397;
same detector, schedule, resolution and seed for both. Prints HOTA, DetA, AssA, MOTA, IDF1
of both on frames 398-795, the ratio HOTA_point / HOTA_box, tracking fps, the wall time of
each step, and writes ``<work>/pets.json``. Rerunning with the same ``--work`` resumes
(finished steps are skipped).

Usage::

    .venv/bin/python bench/pets.py [--work runs/pets] [--epochs 30] [--input-size 288x384]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "PETS09-S2L1"


def main(argv=None) -> int:
    from pstrack.pipeline import (
        PipelineConfig,
        results_table,
        run_pipeline,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the PETS09-S2L1 sequence folder")
    ap.add_argument("--work", default="runs/pets", help="output folder (resumable)")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--input-size", default="288x384", help="H x W")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--noise-sigma", type=float, default=0.0, help="px of noise on the training points")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--render", action="store_true", help="also write mp4s of the tracks")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1: on a shared 2-core machine two threads "
                         "stall badly whenever another process runs; 0 = torch's default)")
    args = ap.parse_args(argv)
    if not Path(args.data).is_dir():
        print(f"no PETS09-S2L1 at {args.data}", file=sys.stderr)
        return 2
    h, w = (int(v) for v in args.input_size.lower().split("x"))
    train = {"epochs": args.epochs, "input_size": [h, w], "batch_size": args.batch_size,
             "threads": args.threads}
    if args.lr is not None:
        train["lr"] = args.lr
    cfg = PipelineConfig(work=args.work, data=args.data, train_frames="1-397", eval_frames="398-795",
                         noise_sigma=args.noise_sigma, seed=args.seed, train=train, render=args.render)
    t0 = time.perf_counter()
    results = run_pipeline(cfg)
    total = time.perf_counter() - t0
    print()
    print(f"PETS09-S2L1, train frames 1-397, scored on frames 398-795; {args.epochs} epochs at "
          f"{h}x{w}, batch {args.batch_size}, seed {args.seed}")
    print(results_table(results))
    s = results["scores"]
    for name, q in results.get("pseudo_quality", {}).items():
        print(f"pseudo boxes ({name}) vs gt on frames 1-397: mean IoU {q['mean_iou']:.3f}, "
              f">=0.5 {q['frac_iou50']:.3f}, >=0.7 {q['frac_iou70']:.3f}, Spearman(score, IoU) {q['spearman']:.3f}")
    for mode in s:
        t = s[mode]["timing"]
        print(f"{mode}: tracking {t['fps']:.1f} fps end to end (detector {t['detector_fps']:.1f} fps, "
              f"association {t['association_fps']:.0f} fps), IDSW {s[mode]['combined']['IDSW']}")
    print("wall time per step (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["timings"].items()))
    print(f"this run: {total:.0f} s (finished steps of an earlier run are not counted again)")
    if "ratio" in results:
        print(f"ratio HOTA_point / HOTA_box = {results['ratio']['HOTA']:.3f}")
    out = Path(args.work) / "pets.json"
    out.write_text(json.dumps({"config": vars(args), **{k: v for k, v in results.items()}}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
