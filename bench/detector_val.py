"""Detector experiments on PETS09-S2L1 measured on validation frames only.

Trains the dense detector on frames 1-317 (box or point labels) with the given train /
model overrides and, every ``--val-every`` epochs, measures on the validation frames
318-397: HOTA at the best BYTE thresholds of a small sweep and detector recall at IoU 0.5,
plus recall on every 4th training frame (the generalisation gap). Frames 398-795 are
never read. Appends one JSON line per evaluation to ``<work>/val.jsonl``.

Usage::

    .venv/bin/python bench/detector_val.py --work /work/runs12/exp/base --epochs 15 \
        --set backbone_lr_mult=1.0 --model head_channels=64
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import yaml

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "PETS09-S2L1"


def _kv(items):
    out = {}
    for s in items or []:
        k, v = s.split("=", 1)
        out[k] = yaml.safe_load(v)
    return out


def main(argv=None) -> int:
    import torch

    from pstrack.data.groundtruth import read_gt
    from pstrack.data.sequence import open_sequence
    from pstrack.eval.validation import detect_frames_of, detection_recall, validate
    from pstrack.train import load_train_config, train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--work", required=True)
    ap.add_argument("--labels", default="box", choices=("box", "points"))
    ap.add_argument("--points", default=None)
    ap.add_argument("--pseudo", default=None)
    ap.add_argument("--train-frames", default="1-317")
    ap.add_argument("--val-frames", default="318-397")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--val-every", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs="*", help="TrainConfig overrides key=value (YAML values)")
    ap.add_argument("--model", nargs="*", help="DetectorConfig overrides key=value")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    seq = open_sequence(args.data)
    gt = read_gt(seq)
    a, b = (int(v) for v in args.val_frames.split("-"))
    ta, tb = (int(v) for v in args.train_frames.split("-"))
    train_probe = list(range(ta, tb + 1, 4))
    log = work / "val.jsonl"
    t_start = time.perf_counter()

    def hook(model, epoch):
        if epoch % args.val_every and epoch != args.epochs:
            return None
        t0 = time.perf_counter()
        model.eval()
        v = validate(model, [(seq, gt)], tuple(cfg.input_size), (a, b))
        dets_tr = detect_frames_of(model, _Subset(seq, train_probe), tuple(cfg.input_size), (ta, tb))
        rec_tr = {f"{t:.2f}": detection_recall(dets_tr, gt, t) for t in (0.3, 0.4, 0.5)}
        row = {"epoch": epoch, "HOTA": v.hota, "DetA": v.summary["DetA"], "AssA": v.summary["AssA"],
               "MOTA": v.summary["MOTA"], "IDF1": v.summary["IDF1"], "assoc": v.association,
               "recall_val": v.recall, "recall_train": rec_tr,
               "elapsed_min": (time.perf_counter() - t_start) / 60, "val_s": time.perf_counter() - t0}
        with open(log, "a") as f:
            f.write(json.dumps(row) + "\n")
        print(json.dumps(row), flush=True)
        return {"val_hota": v.hota, "val_recall50": v.recall["0.50"]}

    overrides = {"data": args.data, "labels": args.labels, "out": str(work / "run"),
                 "train_frames": args.train_frames, "epochs": args.epochs, "seed": args.seed,
                 "threads": args.threads, "progress": False, "batch_size": 8, **_kv(args.set)}
    if args.labels == "points":
        overrides.update(points=args.points, pseudo=args.pseudo)
    cfg = load_train_config(None, overrides, _kv(args.model))
    (work / "args.json").write_text(json.dumps(vars(args), indent=1))
    train(cfg, resume=(work / "run" / "checkpoint.pt").is_file(), on_epoch_end=hook)
    print(f"total {(time.perf_counter() - t_start) / 60:.1f} min")
    return 0


class _Subset:
    """A view of a sequence showing only some frame numbers (for a cheap recall probe)."""

    def __init__(self, seq, numbers):
        self._seq, self._numbers = seq, sorted(numbers)
        self.fps = seq.fps

    @property
    def frame_numbers(self):
        return self._numbers

    def frame(self, k):
        return self._seq.frame(k)


if __name__ == "__main__":
    sys.exit(main())
