"""Tracking speed of the dense detector + BYTE, one frame end to end, and what changes it.

Usage::

    .venv/bin/python bench/track_speed.py [--data SEQ] [--model RUN] [--frames 1-160]
        [--input-size 288x384] [--threads 2] [--batch-size 8] [--rounds 3]
        [--check-frames 318-397 ...] [--flip-test]

1. **Split**: one pass over the frames with each stage timed apart (wall-clock ms per frame
   and this process's CPU ms per frame, all threads): decode (the sequence's reader),
   letterbox, network (the traced dense part), peaks (max-pool NMS, top-k, boxes), boxes to
   frame pixels, BYTE.
2. **End to end**: :func:`pstrack.track.sequence.track_sequence` over the same frames, a fresh
   sequence reader each time (nothing cached), variants in alternating rounds so that they
   see the same machine load; median frames per second of the whole loop (decoding
   included): ``fp32`` (reading on the same thread, as before issue 16), ``fp32 + prefetch``
   (the next batch decoded and letterboxed on a second thread; the tracks are asserted
   equal to the first), ``bf16 + prefetch`` (the traced network in bf16 channels-last: the
   CPU's bf16 units; what ``precision: auto`` runs on a CPU that has them, its outputs
   differ from float32's); ``default`` (what ``pstrack track`` runs by default: the
   precision ``auto`` picks, prefetching, and no embedding head, since BYTE without
   appearance, SORT and OC-SORT read no embeddings; its tracks are asserted equal to those of
   the same precision with the head); with ``--flip-test`` also both with the
   flip test (each frame and its mirror image through the network, outputs fused).
3. **bf16 against float32** on ``--check-frames`` (with ``--model`` and gt): detections
   matched at IoU >= 0.5, score differences, and HOTA / IDF1 of both (BYTE with the run's
   validation thresholds where the run has them, else the defaults).

Without ``--model`` the detector has random weights (the same speed as a trained one of the
same config; only BYTE's share depends on the number of detections) and part 3 is skipped.
The machine's load average is printed at the start and the end: on a shared machine the
absolute figures move with it, the ratios much less.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "PETS09-S2L1"


def _range(text: str) -> tuple[int, int]:
    a, b = (int(v) for v in text.split("-"))
    return a, b


def _size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def _load() -> str:
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "?"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="a sequence folder or video (default PETS09-S2L1)")
    ap.add_argument("--model", default=None, help="a training run folder (default: random weights)")
    ap.add_argument("--frames", type=_range, default=(1, 160), help="frames timed, first-last")
    ap.add_argument("--input-size", type=_size, default=None, help="H x W (default: the run's, else 288x384)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3, help="end-to-end rounds per variant")
    ap.add_argument("--check-frames", type=_range, action="append", default=None,
                    help="frames on which bf16 is compared with float32 (repeatable; needs --model)")
    ap.add_argument("--no-bf16", action="store_true", help="skip the bf16 variant")
    ap.add_argument("--flip-test", action="store_true",
                    help="also time the flip test (each frame and its mirror image through the network)")
    ap.add_argument("--synthetic", action="store_true", help="a synthetic sequence instead of --data")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    return ap


def _open(args, tmp: Path):
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset

    if args.synthetic or not Path(args.data).exists():
        if not args.synthetic:
            print(f"no {args.data}: using a synthetic sequence")
        last = args.frames[1]
        if not (tmp / "synth").exists():
            generate_dataset(tmp / "synth", num_seqs=1, num_frames=last, num_objects=8, width=768,
                             height=576, seed=0)
        return lambda: find_sequences(tmp / "synth")[0]
    return lambda: find_sequences(args.data)[0]


def _model(args):
    from pstrack.model.detector import DetectorConfig, PointDetector
    from pstrack.runs import load_model

    if args.model:
        model, cfg = load_model(args.model, device="cpu")
        return model.eval(), cfg
    torch.manual_seed(0)
    return PointDetector(DetectorConfig()).eval(), {}


def split_stages(detector, seq, numbers, tracker, batch_size) -> dict[str, tuple[float, float]]:
    """Per stage ``(wall ms, CPU ms)`` per frame, stages run one after the other."""
    from pstrack.model.inference import _numpy_detections
    from pstrack.track.base import Detections

    names = ("decode", "letterbox", "network", "peaks", "to frame", "BYTE")
    wall = dict.fromkeys(names, 0.0)
    cpu = dict.fromkeys(names, 0.0)
    tracker.reset()
    clock = [time.perf_counter(), time.process_time()]

    def tick(name):
        w, c = time.perf_counter(), time.process_time()
        wall[name] += w - clock[0]
        cpu[name] += c - clock[1]
        clock[:] = [w, c]

    size = detector.letterbox.input_size
    with torch.no_grad():
        for s in range(0, len(numbers), batch_size):
            clock[:] = [time.perf_counter(), time.process_time()]
            frames = [seq.frame(k) for k in numbers[s:s + batch_size]]
            tick("decode")
            batch, metas = detector.prepare_frames(frames)
            tick("letterbox")
            heatmap, ltrb, emb = detector.maps(detector._network_input(batch))
            tick("network")
            outs = detector.model.decode({"heatmap": heatmap, "ltrb": ltrb, "embedding": emb}, size)
            tick("peaks")
            dets = [_numpy_detections(o, m) for o, m in zip(outs, metas)]
            tick("to frame")
            for d in dets:
                tracker.update(Detections(d["boxes"], d["scores"], d["embeddings"]))
            tick("BYTE")
    n = len(numbers)
    return {k: (1e3 * wall[k] / n, 1e3 * cpu[k] / n) for k in names}


def _match(a: dict, b: dict, threshold: float) -> tuple[int, int, list[float]]:
    """How many of ``a``'s detections scoring >= ``threshold`` ``b`` has too (one-to-one,
    IoU >= 0.5, any score), and the score differences of those pairs."""
    from scipy.optimize import linear_sum_assignment

    from pstrack.boxes import iou_matrix

    keep = a["scores"] >= threshold
    if not keep.any() or not len(b["scores"]):
        return int(keep.sum()), 0, []
    iou = iou_matrix(a["boxes"][keep], b["boxes"])
    rows, cols = linear_sum_assignment(-iou)
    ok = iou[rows, cols] >= 0.5
    diffs = np.abs(a["scores"][keep][rows[ok]] - b["scores"][cols[ok]])
    return int(keep.sum()), int(ok.sum()), [float(v) for v in diffs]


def main(argv=None) -> int:
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot
    from pstrack.devices import inference_bf16
    from pstrack.eval.metrics import evaluate_sequence
    from pstrack.model.inference import DenseInference
    from pstrack.model.transform import DEFAULT_INPUT_SIZE
    from pstrack.track.dataset import make_association
    from pstrack.track.sequence import track_sequence

    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    model, run_cfg = _model(args)
    size = args.input_size or tuple(run_cfg.get("input_size", DEFAULT_INPUT_SIZE))
    out: dict = {"threads": args.threads, "input_size": list(size), "load_start": _load()}
    with tempfile.TemporaryDirectory() as tmp:
        open_seq = _open(args, Path(tmp))
        seq = open_seq()
        numbers = [k for k in seq.frame_numbers if args.frames[0] <= k <= args.frames[1]]
        print(f"{seq.name}: {len(numbers)} frames {numbers[0]}-{numbers[-1]} of {seq.width}x{seq.height}, "
              f"input {size[0]}x{size[1]}, batch {args.batch_size}, torch threads "
              f"{torch.get_num_threads()}, {'run ' + args.model if args.model else 'random weights'}")
        print(f"load average at start: {out['load_start']} ({os.cpu_count()} CPUs)")
        out["precision_auto"] = "bf16" if inference_bf16("auto", "cpu") else "fp32"
        print(f"precision auto (pstrack's default) runs {out['precision_auto']} on this CPU")
        assoc = dict(run_cfg.get("association", {}) or {})
        fp32 = DenseInference(model, size, "cpu", batch_size=args.batch_size)
        variants = {"fp32": (fp32, False), "fp32 + prefetch": (fp32, True)}
        if not args.no_bf16:
            variants["bf16 + prefetch"] = (DenseInference(model, size, "cpu", batch_size=args.batch_size,
                                                          bf16=True), True)
        default_bf16 = out["precision_auto"] == "bf16" and not args.no_bf16
        with_head = "bf16 + prefetch" if default_bf16 else "fp32 + prefetch"
        variants["default (no embedding head)"] = (DenseInference(
            model, size, "cpu", batch_size=args.batch_size, bf16=default_bf16, embeddings=False), True)
        if args.flip_test:
            variants["fp32 + prefetch + flip test"] = (DenseInference(model, size, "cpu", batch_size=args.batch_size,
                                                                      flip_test=True), True)
            if not args.no_bf16:
                variants["bf16 + prefetch + flip test"] = (DenseInference(
                    model, size, "cpu", batch_size=args.batch_size, bf16=True, flip_test=True), True)

        def tracker():
            return make_association("byte", seq.fps, **assoc)

        # 1. the split (a warm-up pass first: the first calls of a traced graph optimise it)
        split_stages(fp32, open_seq(), numbers[:args.batch_size], tracker(), args.batch_size)
        split = split_stages(fp32, open_seq(), numbers, tracker(), args.batch_size)
        total_w = sum(w for w, _ in split.values())
        print("\n1. one frame, stage by stage (fp32, stages one after the other):")
        print("| stage | wall ms / frame | share | CPU ms / frame |")
        print("|---|---|---|---|")
        for k, (w, c) in split.items():
            print(f"| {k} | {w:.2f} | {100 * w / total_w:.1f} % | {c:.2f} |")
        print(f"| all | {total_w:.2f} | | {sum(c for _, c in split.values()):.2f} |")
        print(f"-> {1e3 / total_w:.1f} fps")
        out["split"] = split

        # 2. end to end, variants in alternating rounds
        for det, _ in variants.values():
            det.detect_frames([seq.frame(numbers[0])] * args.batch_size)        # warm-up
        fps = {name: [] for name in variants}
        results = {}
        names = list(variants)
        for r in range(args.rounds):
            for name in (names if r % 2 == 0 else names[::-1]):
                det, prefetch = variants[name]
                res = track_sequence(det, tracker(), open_seq(), args.frames, args.batch_size,
                                     keep_detections=r == 0, prefetch=prefetch)
                fps[name].append(res.fps)
                if r == 0:
                    results[name] = res
        for (a, b), what in (((results["fp32"], results["fp32 + prefetch"]), "the prefetching loop"),
                             ((results[with_head], results["default (no embedding head)"]),
                              "skipping the embedding head")):
            if not all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("frame", "ids", "xyxy", "scores")):
                print(f"ERROR: {what} gave other tracks", file=sys.stderr)
                return 1
        print(f"\n2. end to end (track_sequence, decoding included), {args.rounds} rounds, median:")
        print("| variant | fps per round | median fps | vs fp32 |")
        print("|---|---|---|---|")
        base = statistics.median(fps["fp32"])
        for name in names:
            m = statistics.median(fps[name])
            print(f"| {name} | {' '.join(f'{v:.1f}' for v in fps[name])} | {m:.1f} | {m / base:.2f}x |")
        print("fp32 + prefetch gave tracks identical to fp32 (frames, ids, boxes, scores): yes")
        print(f"the default gave tracks identical to {with_head} (with the embedding head): yes")
        out["end_to_end"] = {n: fps[n] for n in names}

        # 3. bf16 against float32
        if not args.no_bf16 and args.model and args.check_frames:
            print("\n3. bf16 against float32 (same weights, BYTE" + (f" {assoc}" if assoc else " defaults") + "):")
            print("| frames | fp32 dets >= 0.4 | found by bf16 (IoU >= 0.5) | median / max score diff "
                  "| HOTA fp32 | HOTA bf16 | IDF1 fp32 | IDF1 bf16 |")
            print("|---|---|---|---|---|---|---|---|")
            gt = read_gt(seq) if seq.gt_path else None
            out["bf16_check"] = []
            for fr in args.check_frames:
                res = {}
                for name in ("fp32", "bf16 + prefetch"):
                    det, _ = variants[name]
                    res[name] = track_sequence(det, tracker(), open_seq(), fr, args.batch_size,
                                               keep_detections=True)
                total = found = 0
                diffs = []
                for k, d in res["fp32"].detections.items():
                    t, f, dd = _match(d, res["bf16 + prefetch"].detections[k], 0.4)
                    total, found = total + t, found + f
                    diffs += dd
                scores = {}
                for name, r in res.items():
                    if gt is None:
                        break
                    path = Path(tmp) / f"{name.split()[0]}.txt"
                    r.write(path)
                    scores[name] = evaluate_sequence(gt, read_mot(path), frames=fr)
                med = statistics.median(diffs) if diffs else float("nan")
                mx = max(diffs) if diffs else float("nan")
                row = {"frames": list(fr), "fp32_dets": total, "found": found, "score_diff_median": med,
                       "score_diff_max": mx, **{f"{k} {n}": v[k] for n, v in scores.items() for k in ("HOTA", "IDF1")}}
                out["bf16_check"].append(row)
                h = [f"{100 * scores[n][k]:.1f}" if scores else "-" for k in ("HOTA", "IDF1")
                     for n in ("fp32", "bf16 + prefetch")]
                print(f"| {fr[0]}-{fr[1]} | {total} | {found} ({100 * found / max(total, 1):.1f} %) | "
                      f"{med:.4f} / {mx:.4f} | {h[0]} | {h[1]} | {h[2]} | {h[3]} |")
    out["load_end"] = _load()
    print(f"\nload average at the end: {out['load_end']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
