"""``pstrack demo``: the pipeline end to end, offline, in minutes on a CPU.

On a freshly generated synthetic dataset (or ``--data ROOT``, with your clicks
``--points CLICKS``): points -> TFP pseudo
boxes -> train (points mode) -> track -> eval, and the same with box supervision; prints
the table (HOTA, DetA, AssA, MOTA, IDF1 of both and their ratio) and writes an HTML
report. Python: :func:`demo_config` + :func:`pstrack.pipeline.run_pipeline`.
"""

from __future__ import annotations

import argparse
import time

from pstrack.errors import PstrackError
from pstrack.pipeline import PipelineConfig, results_table, run_pipeline
from pstrack.pipeline.eta import StepClock

DEFAULT_EPOCHS = 6
# Wall seconds per step of the synthetic demo at --epochs 1 (REFERENCE_EPOCHS), default
# threads, GrabCut segmenter (no model file fetched), on a 2-core AVX2 CPU without bf16 units
# while other jobs loaded it (load 5-7; README, "Quick start"); the training steps are scaled
# by the epochs asked for
REFERENCE_WHERE = ("measured on a 2-core CPU without bf16 units while other jobs ran; "
                   "less on an idle machine, one with bf16 units or more cores")
REFERENCE_EPOCHS = 1
REFERENCE_STEPS = {"synth": 7.0, "points": 0.1, "pseudo": 11.0, "pseudo_picture": 7.0, "train_points": 467.0,
                   "track_points": 45.0, "train_box": 295.0, "track_box": 46.0}
TRAIN_STEPS = ("train_points", "train_box")


def demo_config(work: str = "pstrack-demo", data: str | None = None, epochs: int | None = None,
                seed: int = 0, train_frames: str | None = None, eval_frames: str | None = None,
                threads: int | None = None, points: str | None = None):
    """The demo's :class:`~pstrack.pipeline.PipelineConfig`: 4 synthetic sequences of 120
    frames; points of frames 1-80 of each to train on, frames 81-120 held out to score (each
    synthetic sequence has its own outfit colours, so the split is in time, as MOT17's
    "half" protocol); a ResNet-18 detector at 256x320 trained in bf16 on a CPU with bf16 units (float32 elsewhere). With
    ``data`` the same on a real dataset (all its sequences, split by ``train_frames`` /
    ``eval_frames`` when given, else by the default half split of
    :mod:`pstrack.data.splits`; overlapping ranges are refused). The last 20 % of the
    training frames validate (checkpoint and BYTE's thresholds), never the scored ones.
    ``points``: your clicks of ``data`` (a points folder) instead of points synthesised from
    gt; on data without gt the run trains on the clicked frames, tracks every frame and
    scores nothing (box mode, which needs gt boxes, is skipped). ``threads``: torch CPU
    threads (``None``: torch's default, all cores)."""
    train = {"epochs": epochs or DEFAULT_EPOCHS, "input_size": [256, 320], "batch_size": 8}
    if threads is not None:
        train["threads"] = threads
    if data is None:
        # the synthetic figures' gt boxes are their drawn extents, which the masks follow:
        # TFP's width calibration (width_scale 0.85, made for annotators' boxes of real
        # pedestrians) lowers their pseudo boxes' IoU (0.530 -> 0.469 on held-out synthetic
        # sequences, docs/results.md), so the synthetic demo keeps the masks' widths
        return PipelineConfig(work=work, seed=seed, pseudo={"width_scale": 1.0},
                              synth={"num_seqs": 4, "num_frames": 120, "num_objects": 6, "seed": seed},
                              train_frames=train_frames or "1-80", eval_frames=eval_frames or "81-120",
                              train=train)
    return PipelineConfig(work=work, data=data, seed=seed, train=train, points_dir=points,
                          train_frames=train_frames, eval_frames=eval_frames)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="redo the steps made before from other settings or inputs (a rerun that "
                        "differs is otherwise an error); matching steps are kept")
    p.add_argument("--work", default="pstrack-demo", help="output folder (default ./pstrack-demo)")
    p.add_argument("--data", default=None, help="run on this dataset root instead of synthetic data")
    p.add_argument("--train-frames", default=None, help="train on frames A-B (synthetic default 1-80; with --data: the first half)")
    p.add_argument("--eval-frames", default=None, help="score on frames A-B (synthetic default 81-120; with --data: the second half); "
                        "must not overlap the training frames")
    p.add_argument("--epochs", type=int, default=None, help="training epochs per label mode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--points", default=None,
                   help="with --data: your clicks (a points folder from pstrack annotate / import) instead "
                        "of points synthesised from gt; the data may have no gt (then nothing is scored)")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's choice, all cores; --threads 1 for a steady benchmark)")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.points and not args.data:
        raise PstrackError("--points needs --data: the footage the clicks were made on")
    cfg = demo_config(args.work, args.data, args.epochs, args.seed, args.train_frames, args.eval_frames,
                      args.threads, args.points)
    print("pstrack demo: points -> TFP pseudo boxes -> train (points) -> track -> eval, "
          "and the same trained on boxes, in", cfg.work)
    clock = demo_clock(args)
    if clock is not None and clock.reference:
        clock.announce()
    results = run_pipeline(cfg, overwrite=args.overwrite, on_step=clock)
    print()
    print(results_table(results))
    print()
    t = results["timings"]
    print("time per step: " + ", ".join(f"{k} {v:.0f} s" for k, v in t.items()))
    if clock is not None and clock.cpu:
        print("CPU time per step: " + ", ".join(f"{k} {v:.0f} s" for k, v in clock.cpu.items()))
    print(f"report: {results['report']}   (total {time.perf_counter() - t0:.0f} s)")
    return 0


def demo_clock(args) -> StepClock | None:
    """The synthetic demo's :class:`StepClock` (training steps scaled by ``--epochs``);
    ``None`` on your data (nothing to compare it with)."""
    if args.data:
        return None
    scale = (args.epochs or DEFAULT_EPOCHS) / REFERENCE_EPOCHS
    steps = {k: v * scale if k in TRAIN_STEPS else v for k, v in REFERENCE_STEPS.items()}
    return StepClock(steps, REFERENCE_WHERE)

