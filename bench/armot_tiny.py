"""The AR-MOT arm at its tiny size: point- vs box-supervised HOTA on synthetic data with the
same training budget, training images/s and tracking frames/s; or (``--gpu-check``) one
training step and an inference pass at the paper-size setting.

Usage::

    .venv/bin/python bench/armot_tiny.py [--steps 300] [--frames 60] [--seed 0] [--work DIR]
        [--threads 1] [--no-raa]
    .venv/bin/python bench/armot_tiny.py --gpu-check [--clip 30] [--infer-frames 50]
    .venv/bin/python bench/armot_tiny.py --gpu-check --device cpu --config configs/armot_tiny.yaml \
        --size 128x160 --clip 4 --objects 3 --infer-frames 5        # a smoke run of that mode

Default mode, as ``bench/motip_tiny.py``: a synthetic dataset (3 sequences to train on, 1
held out), points from the gt box centres, TFP pseudo boxes (GrabCut), then the tiny config
(``configs/armot_tiny.yaml``) trained from the same initial weights twice for ``--steps``
steps of the same clips: on points + pseudo boxes (UGL, PEWA; identity tags from the point
tracks) and on gt boxes (L1 + GIoU, no PEWA). The held-out sequence is tracked with
:class:`~pstrack.model.armot.inference.ArmotInference` +
:class:`~pstrack.track.armot_tracker.ArmotTracker` (constrained decoding) and scored (HOTA,
DetA, AssA, MOTA, IDF1). Prints the table, the point / box HOTA ratio, training images/s
(clip frames) and tracking frames/s (detector + decoding).

``--gpu-check``: ``configs/armot_dancetrack.yaml`` (ResNet-50 without ImageNet weights, 300
queries, 6 + 6 detector layers, 30-frame clips with 4 frames under gradients, a 6 x 512 LM)
at 800 x 1440 with AMP on a random clip of 20 objects: one warm-up and three timed training
steps (s/step, peak memory), then the tracker over ``--infer-frames`` frames (frames/s,
peak memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from motip_tiny import mode_config, tiny_data, train_tiny  # noqa: E402


def run_tiny(args) -> int:
    import yaml

    from pstrack.eval.metrics import evaluate
    from pstrack.model.armot import armot_param_groups, build_armot, load_armot_config
    from pstrack.model.armot.inference import ArmotInference
    from pstrack.track.armot_tracker import ArmotTracker
    from pstrack.track.sequence import track_sequence
    from pstrack.train.config import load_train_config
    from pstrack.train.datasets import build_clip_dataset

    work, points, pseudo, train_seqs, eval_seq = tiny_data(args, "armot_tiny_")
    tiny = ROOT / "configs" / "armot_tiny.yaml"
    cfg = load_armot_config(tiny, {"raa": False} if args.no_raa else None)
    augment = load_train_config(tiny).augmentation()
    schedule = yaml.safe_load(tiny.read_text())
    input_size = tuple(schedule["input_size"])
    lr = args.lr if args.lr is not None else float(schedule["lr"])
    torch.manual_seed(args.seed)
    init = build_armot(cfg).state_dict()
    rows = {}
    points_giou = mode_config(cfg, "points", args.points_giou).lambda_giou
    for mode in ("points", "box"):
        mode_cfg = mode_config(cfg, mode, args.points_giou)
        ds = build_clip_dataset(train_seqs, mode, input_size, points, pseudo, augment=augment,
                                seed=args.seed, clip_length=cfg.clip_length,
                                max_interval=cfg.clip_max_interval, include_empty=True, progress=False)
        print(f"{mode}: training {args.steps} steps ...", flush=True)
        model = build_armot(mode_cfg)
        model.load_state_dict(init, strict=False)
        model, ips = train_tiny(model, armot_param_groups(model, lr, 0.1, 5e-4), ds, args.steps, args.seed,
                                lr, float(schedule["grad_clip"]), int(schedule["batch_size"]))
        res = track_sequence(ArmotInference(model, input_size), ArmotTracker(model), eval_seq, batch_size=1)
        pred = work / f"tracks_{mode}"
        res.write(pred / f"{eval_seq.name}.txt")
        figures = evaluate(eval_seq.path, pred)["combined"]
        rows[mode] = {**{k: figures[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")},
                      "train img/s": ips, "track fps": res.fps}
    print()
    print(f"AR-MOT tiny ({'no RAA' if args.no_raa else 'RAA'}), {args.steps} steps, seed {args.seed}, "
          f"{args.frames} frames per sequence, points mode's GIoU weight {points_giou:g}")
    print(f"{'labels':8s}" + "".join(f"{k:>13s}" for k in rows["box"]))
    for mode, r in rows.items():
        print(f"{mode:8s}" + "".join(f"{v:13.3f}" for v in r.values()))
    if rows["box"]["HOTA"] > 0:
        print(f"point / box HOTA: {rows['points']['HOTA'] / rows['box']['HOTA']:.3f}")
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
    p.add_argument("--frames", type=int, default=60, help="frames per synthetic sequence")
    p.add_argument("--lr", type=float, default=None, help="default: configs/armot_tiny.yaml's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-raa", action="store_true", help="switch Region-Aware Alignment off")
    p.add_argument("--points-giou", type=float, default=None, metavar="W",
                   help="points mode: W times the GIoU loss, each box weighted by its S_joint, beside "
                        "UGL (default: configs/armot_tiny.yaml's lambda_giou, 0: the paper's single term)")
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
    return run_gpu_check(args) if args.gpu_check else run_tiny(args)


if __name__ == "__main__":
    sys.exit(main())
