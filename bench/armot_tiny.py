"""The AR-MOT arm at its tiny size: point- vs box-supervised tracking on synthetic data with
the same training budget, as ``bench/motip_tiny.py`` measures the MOTIP arm; or
(``--gpu-check``) one training step and an inference pass at the paper-size setting.

Usage::

    .venv/bin/python bench/armot_tiny.py [--steps 300 | --minutes 45] [--frames 60] [--train-seqs 10]
        [--seed 0] [--threads 1] [--modes points,box] [--set FIELD=VALUE ...] [--lr LR] [--warmup F]
        [--lr-drops F,F] [--no-score] [--init-detector FILE] [--work DIR]
    .venv/bin/python bench/armot_tiny.py --pets-labels WORK/seed0 [--minutes 60] [--pets-size 192x256]
    .venv/bin/python bench/armot_tiny.py --gpu-check [--clip 30] [--infer-frames 50]
    .venv/bin/python bench/armot_tiny.py --gpu-check --device cpu --config configs/armot_tiny.yaml \
        --size 128x160 --clip 4 --objects 3 --infer-frames 5        # a smoke run of that mode

Default mode, the protocol of ``bench/motip_tiny.py``: a synthetic dataset (``--train-seqs``
sequences to train on, 2 to validate, 2 held out), points from the gt box centres, TFP pseudo
boxes (GrabCut), then the tiny config (``configs/armot_tiny.yaml``: model, input size, lr with
its warm-up and drops, clipping, clips per step) trained from the same initial weights once
per label mode for ``--steps`` steps of the same clips: on points + pseudo boxes (UGL plus
the YAML's ``lambda_giou`` times the S_joint-weighted GIoU, PEWA; identity tags from the
point tracks) and on gt boxes (MOTIP's L1 + GIoU, no PEWA). The tracker's ``det_thresh`` /
``newborn_thresh`` are chosen per mode on the validation sequences (best HOTA over
``motip_tiny.THRESHOLD_GRID``); the held-out sequences are tracked once with them by
:class:`~pstrack.track.armot_tracker.ArmotTracker` (constrained decoding) and scored.
Per mode it prints HOTA, DetA, AssA, MOTA, IDF1, detections per frame above ``det_thresh``,
training images/s, tracking fps, the chosen thresholds, the validation HOTA, the mean of
each loss over the last 20 steps and the ID loss's chance level ``ln(K + 1)``; then the
point / box HOTA ratio. ``--no-score`` stops after the validation sequences (a lever run
that must not see the held-out ones). ``--init-detector FILE``: the detector's weights
(backbone, encoder, decoder, heads) from a MOTIP or AR-MOT state dict of the same detector
size, before training (a points row must start from a points-trained file: a box-trained
one has seen gt boxes). Each finished mode is kept in ``--work`` (``result_<mode>.json``,
``model_<mode>.pt``): a rerun with the same settings skips it.

``--pets-labels SEED_DIR``: the same tiny config on PETS09-S2L1 under the detector benchmark's
protocol, as ``motip_tiny.py --pets-labels``: fit frames 1-317 (``--fit``) on the points and
TFP pseudo boxes that ``bench/pets.py`` made in ``SEED_DIR`` (or the gt boxes, box mode),
thresholds chosen on 318-397 (``--val``; against the pseudo boxes there in points mode,
never gt), 398-795 scored (``--score``); 192 x 256 input, 16 ID slots.

``--gpu-check``: ``configs/armot_dancetrack.yaml`` (ResNet-50 without ImageNet weights, 300
queries, 6 + 6 detector layers, 30-frame clips with 4 frames under gradients, a 6 x 512 LM)
at 800 x 1440 with AMP on a random clip of 20 objects: one warm-up and three timed training
steps (s/step, peak memory), then the tracker over ``--infer-frames`` frames (frames/s,
peak memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from motip_tiny import (  # noqa: E402
    FIGURES,
    pets_inputs,
    ROW_KEYS,
    THRESHOLD_GRID,
    CountingDetector,
    kept_row,
    last_losses,
    mode_config,
    print_rows,
    tiny_data_with_validation,
    train_tiny,
)

TINY = ROOT / "configs" / "armot_tiny.yaml"


class ReplayDetector:
    """A detector that runs once per sequence and replays its detections on later passes
    (the tracker thresholds change between passes, the detections do not): call
    :meth:`start` with the sequence's name before each pass."""

    def __init__(self, detector):
        self.detector = detector
        self.cache: dict[tuple[str, int], list] = {}
        self.key, self.calls = "", 0

    def start(self, name: str) -> None:
        self.key, self.calls = name, 0

    def detect_frames(self, frames):
        key = (self.key, self.calls)
        self.calls += 1
        if key not in self.cache:
            self.cache[key] = self.detector.detect_frames(frames)
        return self.cache[key]


def tiny_setup(args):
    """``(ArmotConfig with --set applied, augmentation, the YAML's schedule, lr, initial
    weights)``; the initial weights are drawn from ``args.seed``, the same for every mode."""
    import yaml

    from pstrack.model.armot import build_armot, load_armot_config
    from pstrack.train.config import load_train_config

    overrides = {k: yaml.safe_load(v) for k, v in (x.split("=", 1) for x in args.set)}
    if args.no_raa:
        overrides["raa"] = False
    cfg = load_armot_config(TINY, overrides)
    schedule = yaml.safe_load(TINY.read_text())
    for key in ("warmup", "lr_gamma"):
        if getattr(args, key) is not None:
            schedule[key] = getattr(args, key)
    if args.lr_drops is not None:
        schedule["lr_drops"] = [float(v) for v in args.lr_drops.split(",") if v]
    lr = args.lr if args.lr is not None else float(schedule["lr"])
    torch.manual_seed(args.seed)
    return cfg, load_train_config(TINY).augmentation(), schedule, lr, build_armot(cfg).state_dict()


def train_for_minutes(model, groups: list[dict], dataset, minutes: float, seed: int, grad_clip: float,
                      batch: int, warmup: float, drops: tuple[float, ...], gamma: float,
                      history: list) -> tuple[torch.nn.Module, float, int]:
    """Train ``model`` with AdamW over ``groups`` (each at its own ``lr``) for ``minutes`` of
    wall-clock time (clip loading included), the lr schedule (:func:`pstrack.train.loop.lr_factor`:
    warm-up, drops at fractions) running on the elapsed fraction of that time instead of the
    steps: on a machine whose load changes the budget is the time, not a step count. Each
    step's losses go to ``history``. Returns ``(model, training images/s, steps done)``."""
    from motip_tiny import clip_batches

    from pstrack.train.loop import lr_factor

    model.train()
    opt = torch.optim.AdamW(groups)
    base = [g["lr"] for g in opt.param_groups]
    torch.manual_seed(seed)
    batches = clip_batches(dataset, batch, seed)
    budget, n_images, step = minutes * 60.0, 0, 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < budget:
        factor = lr_factor(int(1000 * elapsed / budget), 1000, warmup, drops, gamma, "step")
        for g, lr in zip(opt.param_groups, base):
            g["lr"] = lr * factor
        images, targets = next(batches)
        losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        opt.step()
        n_images += images.shape[0] * images.shape[1]
        history.append({k: float(v.detach()) for k, v in losses.items()})
        if step % 50 == 0:
            print(f"  step {step + 1} ({elapsed / 60:.1f} of {minutes:g} min, lr x{factor:.3g}): " + ", ".join(
                f"{k} {v:.3f}" for k, v in history[-1].items())
                + f" ({n_images / (time.perf_counter() - start):.2f} img/s)",
                flush=True)
        step += 1
    print(f"  {step} steps in {minutes:g} min", flush=True)
    return model.eval(), n_images / max(time.perf_counter() - start, 1e-9), step


def train_mode(mode: str, cfg, init: dict, sequences, points, pseudo, input_size, schedule: dict,
               augment, lr: float, args, frame_range=None):
    """Train the tiny AR-MOT model in label ``mode`` from ``init`` (then ``--init-detector``'s
    detector) for ``args.steps`` steps, or ``args.minutes``, on the clips of ``sequences``
    (``frame_range`` 1-based inclusive, or None: all frames): ``(model, training images/s,
    per-step losses)``."""
    from pstrack.model.armot import armot_param_groups, build_armot, load_detector_weights
    from pstrack.train.datasets import build_clip_dataset

    mode_cfg = mode_config(cfg, mode, args.points_giou)
    ds = build_clip_dataset(sequences, mode, input_size, points, pseudo, frame_range=frame_range,
                            augment=augment, seed=args.seed, clip_length=cfg.clip_length,
                            max_interval=cfg.clip_max_interval, include_empty=True, progress=False)
    warmup, drops = float(schedule["warmup"]), tuple(schedule["lr_drops"])
    budget = f"{args.minutes:g} min" if args.minutes else f"{args.steps} steps"
    print(f"{mode}: training {budget} on {len(ds)} clips (lr {lr}, warm-up {warmup}, drops "
          f"{drops}, GIoU weight {mode_cfg.lambda_giou:g}; ID loss at chance: ln {cfg.num_id_vocabulary + 1} "
          f"= {math.log(cfg.num_id_vocabulary + 1):.3f}) ...", flush=True)
    model = build_armot(mode_cfg)
    model.load_state_dict(init, strict=False)
    if args.init_detector:
        print(f"  detector: {load_detector_weights(model, args.init_detector)} tensors from {args.init_detector}")
    history: list[dict] = []
    groups = armot_param_groups(model, lr, float(schedule["backbone_lr_mult"]), float(schedule["weight_decay"]))
    if args.minutes:
        model, ips, steps = train_for_minutes(model, groups, ds, args.minutes, args.seed,
                                              float(schedule["grad_clip"]), int(schedule["batch_size"]),
                                              warmup, drops, float(schedule["lr_gamma"]), history)
        return model, ips, history
    model, ips = train_tiny(model, groups, ds, args.steps, args.seed, lr, float(schedule["grad_clip"]),
                            int(schedule["batch_size"]), warmup, drops, float(schedule["lr_gamma"]), history)
    return model, ips, history


def post_process(res, fps: float):
    """``pstrack track``'s post-processing at its defaults: gaps of up to
    ``DEFAULT_MAX_GAP`` frames filled inside each track, then each track's boxes smoothed by
    a Gaussian of ``DEFAULT_SMOOTH_SECONDS`` (``fps``: the sequence's frames per second)."""
    from pstrack.track.interpolate import DEFAULT_MAX_GAP
    from pstrack.track.smoothing import DEFAULT_SMOOTH_SECONDS

    return res.with_gaps_filled(DEFAULT_MAX_GAP).with_boxes_smoothed(DEFAULT_SMOOTH_SECONDS * fps)


def track_and_score(replay: ReplayDetector, model, root: Path, out: Path, det_thresh: float,
                    newborn_thresh: float, post: bool = False):
    """Track every sequence under ``root`` with the AR-MOT tracker at the given thresholds
    (``post``: then :func:`post_process`) and score them together: ``(figures, detections
    per frame above det_thresh, fps)``."""
    from pstrack.data.sequence import find_sequences
    from pstrack.eval.metrics import evaluate
    from pstrack.track.armot_tracker import ArmotTracker
    from pstrack.track.sequence import track_sequence

    det = _Counting(replay, det_thresh)
    frames = seconds = 0.0
    for seq in find_sequences(root):
        replay.start(seq.name)
        res = track_sequence(det, ArmotTracker(model, det_thresh=det_thresh, newborn_thresh=newborn_thresh),
                             seq, batch_size=1, prefetch=False)
        (post_process(res, seq.fps) if post else res).write(out / f"{seq.name}.txt")
        frames += seq.num_frames
        seconds += seq.num_frames / max(res.fps, 1e-9)
    figures = evaluate(root, out)["combined"]
    return {k: float(figures[k]) for k in FIGURES}, det.above / max(det.frames, 1), frames / max(seconds, 1e-9)


class _Counting:
    """``motip_tiny.CountingDetector`` over a detector with ``detect_frames`` only."""

    def __init__(self, detector, threshold: float):
        self.detector, self.threshold = detector, threshold
        self.frames = self.above = 0

    def detect_frames(self, frames):
        return CountingDetector._count(self, self.detector.detect_frames(frames))


def choose_thresholds(validate) -> tuple[float, float, float]:
    """``(val HOTA, det_thresh, newborn_thresh)``: the best of :data:`THRESHOLD_GRID` by the
    HOTA of ``validate(d, n)`` (validation sequences only)."""
    best = None
    for d, n in THRESHOLD_GRID:
        hota = validate(d, n)["HOTA"]
        print(f"  validation det {d} newborn {n}: HOTA {hota:.3f}", flush=True)
        if best is None or hota > best[0]:
            best = (hota, d, n)
    return best


def run_modes(args, work: Path, settings: dict, input_size, train, track) -> dict:
    """Each label mode of ``args.modes``: kept from ``work`` when it finished there with
    ``settings``; else ``train(mode)`` -> ``(model, images/s, losses)`` (weights saved as
    ``model_<mode>.pt``), the thresholds chosen on the validation part by ``track(replay,
    model, mode, 'val', out, d, n)`` -> ``(figures, det/frame, fps)``, then (unless
    ``--no-score``) the scored part tracked once with them (``'score'``), and its tracks
    once more post-processed as ``pstrack track`` does (``post=True``: the row's
    ``'post-processed'`` figures). Kept as
    ``result_<mode>.json`` with the per-step losses. Returns mode -> row."""
    import json

    from pstrack.model.armot.inference import ArmotInference

    rows = {}
    for mode in args.modes.split(","):
        done = work / f"result_{mode}.json"
        rows[mode] = kept_row(done, settings)
        if rows[mode] is not None:
            continue
        model, ips, history = train(mode)
        torch.save(model.state_dict(), work / f"model_{mode}.pt")
        replay = ReplayDetector(ArmotInference(model, input_size))
        val_hota, d, n = choose_thresholds(
            lambda d, n: track(replay, model, mode, "val", work / f"val_{mode}_{d}_{n}", d, n)[0])
        row = {"steps": len(history), "det_thresh": d, "newborn_thresh": n, "val HOTA": val_hota,
               "train img/s": ips, "last losses": last_losses(history)}
        if args.no_score:
            _, row["val det/frame"], row["track fps"] = track(replay, model, mode, "val",
                                                              work / f"val_{mode}_{d}_{n}", d, n)
        else:
            scored = ReplayDetector(replay.detector)
            figures, row["det/frame"], row["track fps"] = track(scored, model, mode, "score",
                                                                work / f"tracks_{mode}", d, n)
            row.update(figures)
            row["post-processed"] = track(scored, model, mode, "score", work / f"tracks_post_{mode}", d, n,
                                          post=True)[0]
        rows[mode] = row
        done.write_text(json.dumps({"settings": settings, "row": row, "history": history}, indent=1))
    return rows


def print_post(rows: dict) -> None:
    """Each mode's scored figures after ``pstrack track``'s post-processing."""
    for mode, r in rows.items():
        if "post-processed" in r:
            print(f"{mode} with pstrack track's gap filling + smoothing: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in r["post-processed"].items()))


def run_settings(args, schedule: dict, lr: float, cfg, **extra) -> dict:
    """What a finished mode's result is kept for: a rerun with other settings trains again."""
    return {"steps": args.steps, "minutes": args.minutes, "seed": args.seed, "lr": lr, "set": sorted(args.set),
            "raa": cfg.raa, "warmup": float(schedule["warmup"]), "drops": list(schedule["lr_drops"]),
            "gamma": float(schedule["lr_gamma"]),
            "points_giou": args.points_giou, "init_detector": args.init_detector, "score": not args.no_score,
            "config": TINY.read_text(), **extra}


def tiny_data(args):
    """``motip_tiny.tiny_data_with_validation``'s data, made once per ``--work``: a rerun with
    the same ``--frames``, ``--train-seqs`` and ``--seed`` reuses it (``data.json`` records
    them) instead of drawing and pseudo-labelling it again."""
    import json

    from pstrack.data.sequence import find_sequences

    stamp = {"frames": args.frames, "train_seqs": args.train_seqs, "seed": args.seed}
    work = Path(args.work) if args.work else None
    if work is not None and (work / "data.json").is_file() and json.loads((work / "data.json").read_text()) == stamp:
        print(f"work folder: {work} (data kept)")
        seqs = sorted(find_sequences(work / "data"), key=lambda q: q.name)
        return (work, work / "points", work / "pseudo", seqs[:args.train_seqs], work / "validation",
                work / "held_out")
    out = tiny_data_with_validation(args, "armot_tiny_")
    (out[0] / "data.json").write_text(json.dumps(stamp))
    return out


def run_tiny(args) -> int:
    work, points, pseudo, train_seqs, val_root, eval_root = tiny_data(args)
    cfg, augment, schedule, lr, init = tiny_setup(args)
    input_size = tuple(schedule["input_size"])
    settings = run_settings(args, schedule, lr, cfg, frames=args.frames, train_seqs=args.train_seqs)

    def train(mode):
        return train_mode(mode, cfg, init, train_seqs, points, pseudo, input_size, schedule, augment, lr, args)

    def track(replay, model, mode, part, out, d, n, post=False):
        return track_and_score(replay, model, val_root if part == "val" else eval_root, out, d, n, post)

    rows = run_modes(args, work, settings, input_size, train, track)
    print()
    budget = f"{args.minutes:g} min of training" if args.minutes else f"{args.steps} steps"
    print(f"AR-MOT tiny ({'RAA' if cfg.raa else 'no RAA'}), {budget} per mode ("
          + ", ".join(f"{m} {r.get('steps', args.steps)} steps" for m, r in rows.items()) + f"), seed {args.seed}, "
          f"{args.frames} frames per sequence, {args.train_seqs} training sequences; thresholds chosen on "
          f"{', '.join(sorted(x.name for x in val_root.iterdir()))}"
          + ("" if args.no_score else f", scored on {', '.join(sorted(x.name for x in eval_root.iterdir()))}")
          + f"; ID loss at chance ln {cfg.num_id_vocabulary + 1} = {math.log(cfg.num_id_vocabulary + 1):.3f}")
    if args.no_score:
        keys = ("val HOTA", "val det/frame", "det_thresh", "newborn_thresh", "train img/s", "track fps")
        print(f"{'labels':8s}" + "".join(f"{k:>15s}" for k in keys))
        for mode, r in rows.items():
            print(f"{mode:8s}" + "".join(f"{r[k]:15.3f}" for k in keys))
            print(f"{mode} last losses (mean of the last 20 steps): "
                  + ", ".join(f"{k} {v:.3f}" for k, v in r["last losses"].items()))
    else:
        print_rows(rows, ROW_KEYS)
        print_post(rows)
    return 0


def track_frames(replay: ReplayDetector, model, seq, frames: tuple[int, int], reference, out: Path,
                 det_thresh: float, newborn_thresh: float, post: bool = False):
    """Track ``frames`` (1-based, inclusive) of ``seq`` with the AR-MOT tracker (``post``:
    then :func:`post_process`) and score them against ``reference`` (a MotTable, xywh pixels:
    gt, or pseudo boxes on validation frames of points mode): ``(figures, detections per
    frame above det_thresh, tracking fps)``."""
    from pstrack.data.motio import read_mot
    from pstrack.eval.metrics import score_sequence, summarise
    from pstrack.track.armot_tracker import ArmotTracker
    from pstrack.track.sequence import track_sequence

    det = _Counting(replay, det_thresh)
    replay.start(f"{seq.name}:{frames[0]}-{frames[1]}")
    res = track_sequence(det, ArmotTracker(model, det_thresh=det_thresh, newborn_thresh=newborn_thresh),
                         seq, frames=frames, batch_size=1, prefetch=False)
    pred = read_mot((post_process(res, seq.fps) if post else res).write(out / f"{seq.name}.txt"))
    figures = summarise(score_sequence(reference, pred, frames=frames))
    return {k: float(figures[k]) for k in FIGURES}, det.above / max(det.frames, 1), res.fps


def run_pets(args) -> int:
    """The tiny AR-MOT arm on PETS09-S2L1 under the detector benchmark's protocol, as
    ``motip_tiny.py --pets-labels``: fit ``--fit`` (1-317) on the points and TFP pseudo boxes
    of a ``bench/pets.py`` seed folder (or the gt boxes, box mode), choose the tracker's
    thresholds on ``--val`` (318-397; against gt in box mode, against the pseudo boxes in
    points mode, never gt), score ``--score`` (398-795); 16 ID slots (up to 9 people share a
    clip)."""
    from pstrack.data.groundtruth import read_gt
    from pstrack.data.motio import read_mot

    seq, points, pseudo, (fit, val, score_frames), work, input_size = pets_inputs(args, "armot")
    labels = Path(args.pets_labels)
    args.set = ["num_id_vocabulary=16", *args.set]
    cfg, augment, schedule, lr, init = tiny_setup(args)
    settings = run_settings(args, schedule, lr, cfg, data=str(seq.path), labels=str(labels), fit=args.fit,
                            val=args.val, score=args.score, input_size=list(input_size))
    pseudo_val = read_mot(pseudo / f"{seq.name}.txt", what="pseudo-box")
    pseudo_val = pseudo_val.select(pseudo_val.score > 0)
    gt = functools.cache(lambda: read_gt(seq))

    def train(mode):
        return train_mode(mode, cfg, init, [seq], points, pseudo, input_size, schedule, augment, lr, args, fit)

    def track(replay, model, mode, part, out, d, n, post=False):
        if part == "val":       # against what the mode may read there: gt boxes (box), its pseudo boxes (points)
            return track_frames(replay, model, seq, val, gt() if mode == "box" else pseudo_val, out, d, n)
        return track_frames(replay, model, seq, score_frames, gt(), out, d, n, post)

    rows = run_modes(args, work, settings, input_size, train, track)
    print()
    print(f"AR-MOT tiny on {seq.name}, {args.minutes or args.steps} {'min' if args.minutes else 'steps'} per "
          f"mode, seed {args.seed}, input {args.pets_size}; fit {args.fit}, thresholds chosen on {args.val}, "
          f"scored on {args.score}")
    if not args.no_score:
        print_rows(rows, ROW_KEYS)
        print_post(rows)
    return 0


def run_gpu_check(args) -> int:
    from pstrack.model.armot import build_armot, load_armot_config
    from pstrack.model.armot.inference import ArmotInference
    from pstrack.model.motip import compiled_kernel
    from pstrack.track.armot_tracker import ArmotTracker
    from pstrack.track.base import Detections

    dev = args.device
    cuda = dev.startswith("cuda")
    if cuda and not torch.cuda.is_available():
        print("--gpu-check needs a CUDA device (or --device cpu with a small --config for a smoke run)")
        return 1
    cfg = dataclasses.replace(load_armot_config(args.config), pretrained=None, clip_length=args.clip)
    if cuda:
        dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    else:
        dtype = torch.bfloat16

    def sync():
        if cuda:
            torch.cuda.synchronize()

    def peak() -> str:
        return f"{torch.cuda.max_memory_allocated() / 2 ** 30:.1f} GiB" if cuda else "n/a (CPU)"

    model = build_armot(cfg).to(dev).train()
    lm = sum(p.numel() for p in model.lm.parameters())
    name = torch.cuda.get_device_name() if cuda else "CPU"
    print(f"device {name}, AMP {dtype}, config {args.config}, params "
          f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M (LM {lm / 1e6:.2f} M), deformable "
          f"attention: {'compiled kernel' if compiled_kernel() else 'pure PyTorch'}", flush=True)
    h, w = args.size
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, args.clip, 3, h, w, generator=g).to(dev)
    n = args.objects
    half = torch.tensor([w / 36, h / 8])
    centres = torch.rand(n, 2, generator=g) * torch.tensor([w * 0.7, h * 0.6]) + torch.tensor([w * 0.15, h * 0.2])
    targets = [[{"points": (centres + t * 2).to(dev), "ids": torch.arange(n, device=dev),
                 "boxes": torch.cat([centres + t * 2 - half, centres + t * 2 + half], 1).to(dev),
                 "box_scores": torch.full((n,), 0.8, device=dev)} for t in range(args.clip)]]
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    scaler = torch.amp.GradScaler("cuda", enabled=cuda and dtype == torch.float16)
    times = []
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    for i in range(4):
        sync()
        t0 = time.perf_counter()
        with torch.autocast(torch.device(dev).type, dtype=dtype):
            losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        scaler.scale(losses["loss"]).backward()
        scaler.unscale_(opt)
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
        scaler.step(opt)
        scaler.update()
        sync()
        if i:
            times.append(time.perf_counter() - t0)
        print(f"  step {i}: " + ", ".join(f"{k} {float(v.detach()):.3f}" for k, v in losses.items()), flush=True)
    print(f"training: {np.mean(times):.2f} s/step ({1 / np.mean(times):.3f} it/s, "
          f"{args.clip / np.mean(times):.1f} clip frames/s), peak memory {peak()}", flush=True)
    del opt, losses
    if cuda:
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        model.class_embed[-1].bias.fill_(0.0)        # untrained: make some queries confident
    detector = ArmotInference(model, tuple(images.shape[-2:]), dev, dtype)
    tracker = ArmotTracker(model)
    frames = [(f * 255).to(torch.uint8).permute(1, 2, 0).contiguous().cpu().numpy()
              for f in images[0, :min(args.clip, args.infer_frames)]]
    kept, passes = [], []

    def step(rgb):
        (det,) = detector.detect_frames([rgb])
        kept.append(int((det["scores"] > tracker.det_thresh).sum()))
        with torch.autocast(torch.device(dev).type, dtype=dtype):
            out = tracker.update(Detections(det["boxes"], det["scores"], det["embeddings"], det["frame_tokens"]))
        passes.append(tracker.last_passes)
        return out

    step(frames[0])
    sync()
    t0 = time.perf_counter()
    count = 0
    while count < args.infer_frames:
        step(frames[count % len(frames)])
        count += 1
    sync()
    sec = time.perf_counter() - t0
    print(f"inference (detector + tokens + constrained decoding, {np.mean(kept):.0f} detections/frame, "
          f"{np.mean(passes[1:]):.1f} LM passes/frame): {count / sec:.2f} frames/s, peak memory {peak()}, "
          f"{len(tracker.tracks)} live tracks")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gpu-check", action="store_true", help="paper-size step + inference on CUDA")
    p.add_argument("--steps", type=int, default=300, help="training steps per label mode")
    p.add_argument("--minutes", type=float, default=None,
                   help="train each mode for this many minutes of wall-clock time instead of --steps "
                        "(the lr schedule then runs on the elapsed time)")
    p.add_argument("--modes", default="points,box", help="label modes to run (comma separated); "
                   "a mode already finished in --work with the same settings is kept")
    p.add_argument("--frames", type=int, default=60, help="frames per synthetic sequence")
    p.add_argument("--train-seqs", type=int, default=10, help="synthetic training sequences "
                   "(2 more validate, 2 more are held out)")
    p.add_argument("--lr", type=float, default=None, help="default: configs/armot_tiny.yaml's")
    p.add_argument("--warmup", type=float, default=None, help="warm-up fraction of the steps (default: the YAML's)")
    p.add_argument("--lr-drops", default=None, metavar="F,F", help="fractions of the steps where the lr "
                   "drops (default: the YAML's; '' for none)")
    p.add_argument("--lr-gamma", type=float, default=None, help="factor of each drop (default: the YAML's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an ArmotConfig field of the tiny config (repeatable), e.g. lm_dim=64")
    p.add_argument("--no-raa", action="store_true", help="switch Region-Aware Alignment off")
    p.add_argument("--points-giou", type=float, default=None, metavar="W",
                   help="points mode: W times the GIoU loss, each box weighted by its S_joint, beside "
                        "UGL (default: configs/armot_tiny.yaml's lambda_giou, 0: the paper's single term)")
    p.add_argument("--init-detector", default=None, metavar="FILE",
                   help="start the detector from this MOTIP / AR-MOT state dict (same detector size)")
    p.add_argument("--no-score", action="store_true",
                   help="stop after choosing the thresholds on the validation sequences (lever runs)")
    p.add_argument("--pets-labels", default=None, metavar="SEED_DIR",
                   help="train on PETS09-S2L1 instead of synthetic data, with the points and pseudo "
                        "boxes of this bench/pets.py seed folder (e.g. WORK/seed0)")
    p.add_argument("--pets-data", default=str(ROOT.parent / "shared" / "data" / "PETS09-S2L1"))
    p.add_argument("--pets-size", default="192x256", help="--pets-labels: input HxW pixels")
    p.add_argument("--fit", default="1-317", help="--pets-labels: training frames")
    p.add_argument("--val", default="318-397", help="--pets-labels: frames choosing the thresholds")
    p.add_argument("--score", default="398-795", help="--pets-labels: scored frames")
    p.add_argument("--work", default=None, help="output folder (default: a new temporary one)")
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default; 1 is faster on a busy machine)")
    p.add_argument("--clip", type=int, default=30, help="--gpu-check: clip length")
    p.add_argument("--infer-frames", type=int, default=50, help="--gpu-check: frames to track")
    p.add_argument("--objects", type=int, default=20, help="--gpu-check: objects in the random clip")
    p.add_argument("--size", type=lambda t: tuple(int(v) for v in t.split("x")), default=(800, 1440),
                   help="--gpu-check: input HxW (default 800x1440)")
    p.add_argument("--config", default=str(ROOT / "configs" / "armot_dancetrack.yaml"),
                   help="--gpu-check: model config (default the paper-size configs/armot_dancetrack.yaml)")
    p.add_argument("--device", default="cuda", help="--gpu-check: cuda, or cpu for a smoke run")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch threads: {torch.get_num_threads()}")
    if args.gpu_check:
        return run_gpu_check(args)
    return run_pets(args) if args.pets_labels else run_tiny(args)


if __name__ == "__main__":
    sys.exit(main())
