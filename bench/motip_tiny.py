"""The MOTIP arm at its tiny size: point- vs box-supervised HOTA on synthetic data with the
same training budget, and training images/s; or (``--gpu-check``) one training step and an
inference pass at the paper's size.

Usage::

    .venv/bin/python bench/motip_tiny.py [--steps 300] [--frames 60] [--seed 0] [--work DIR]
        [--threads 0]
    .venv/bin/python bench/motip_tiny.py --gpu-check [--clip 30] [--infer-frames 50]

Default mode: writes a synthetic dataset (3 sequences to train on, 1 held out), points from
the gt box centres, TFP pseudo boxes (GrabCut segmenter), then trains the tiny config
(``configs/motip_tiny.yaml``: model, input size, lr, clipping, clips per step) from the same
initial weights twice, once on points +
pseudo boxes (UGL, PEWA) and once on gt boxes, for ``--steps`` steps of the same clips
(fixed seed; the trainer's clips, :func:`pstrack.train.datasets.build_clip_dataset`: a random
interval and one augmentation draw per clip, as the tiny config says; the box baseline uses
MOTIP's L1 + GIoU, no PEWA), tracks the held-out sequence with
:class:`~pstrack.track.motip_tracker.MotipTracker` and scores it (HOTA, DetA, AssA, MOTA,
IDF1). Prints the table, the point / box HOTA ratio and the training images/s.

``--gpu-check``: the paper's config (ResNet-50 without ImageNet weights, 300 queries,
6 + 6 layers, 30-frame clips with 4 frames under gradients) at 800 x 1440 with AMP on a
random clip: one warm-up and three timed training steps (s/step, peak memory), then the
tracker over ``--infer-frames`` frames (frames/s, peak memory).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def clip_batches(dataset, batch: int, seed: int):
    """Endless batches from a :class:`~pstrack.train.datasets.ClipDataset`, reshuffled (and
    re-augmented) each epoch: ``(images float (B, T, 3, H, W) in [0, 1], targets [B][T])``."""
    from pstrack.train.datasets import collate_clips

    epoch = 0
    while True:
        dataset.set_epoch(epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(dataset))
        for s in range(0, len(order) - batch + 1, batch):
            images, targets, _ = collate_clips([dataset[int(i)] for i in order[s:s + batch]])
            yield images.float().div_(255.0), targets
        epoch += 1


def train_tiny(model: torch.nn.Module, groups: list[dict], dataset, steps: int, seed: int, lr: float,
               grad_clip: float, batch: int) -> tuple[torch.nn.Module, float]:
    """Train a tiny query-based model (MOTIP or AR-MOT, already built) for ``steps`` steps
    with AdamW over its parameter ``groups``; returns the model and training images/s."""
    model.train()
    opt = torch.optim.AdamW(groups, lr=lr)
    torch.manual_seed(seed)
    batches = clip_batches(dataset, batch, seed)
    n_images, seconds = 0, 0.0
    for step in range(steps):
        images, targets = next(batches)
        t0 = time.perf_counter()
        losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        opt.step()
        seconds += time.perf_counter() - t0
        n_images += images.shape[0] * images.shape[1]
        if step % 50 == 0 or step == steps - 1:
            print(f"  step {step + 1}/{steps}: " + ", ".join(
                f"{k} {float(v.detach()):.3f}" for k, v in losses.items()), flush=True)
    return model.eval(), n_images / max(seconds, 1e-9)


def tiny_data(args, prefix: str):
    """The tiny benches' data: 4 synthetic sequences of ``args.frames`` frames (3 to train,
    1 held out), clicks at the box centres and their TFP pseudo boxes. Returns ``(work,
    points_dir, pseudo_dir, train_sequences, held_out_sequence)``."""
    from pstrack.commands.points import make_points
    from pstrack.data.sequence import open_sequence
    from pstrack.data.synthetic import generate_dataset
    from pstrack.pseudo.labelling import PseudoConfig, pseudo_label

    work = Path(args.work or tempfile.mkdtemp(prefix=prefix))
    data, points, pseudo = work / "data", work / "points", work / "pseudo"
    print(f"work folder: {work}")
    dirs = generate_dataset(data, overwrite=True, num_seqs=4, num_frames=args.frames,
                            num_objects=4, seed=args.seed)
    make_points(data, points, seed=args.seed)
    t0 = time.perf_counter()
    pseudo_label(PseudoConfig(data=str(data), points=str(points), out=str(pseudo)), progress=False)
    print(f"TFP pseudo boxes (GrabCut): {time.perf_counter() - t0:.0f} s")
    seqs = [open_sequence(d) for d in dirs]
    return work, points, pseudo, seqs[:3], seqs[3]


def run_tiny(args) -> int:
    from pstrack.eval.metrics import evaluate
    from pstrack.model.inference import MotipInference
    from pstrack.model.motip import build_motip, load_motip_config, motip_param_groups
    from pstrack.track.motip_tracker import MotipTracker
    from pstrack.track.sequence import track_sequence
    from pstrack.train.config import load_train_config
    from pstrack.train.datasets import build_clip_dataset

    work, points, pseudo, train_seqs, eval_seq = tiny_data(args, "motip_tiny_")
    import yaml

    tiny = ROOT / "configs" / "motip_tiny.yaml"
    cfg = load_motip_config(tiny)
    augment = load_train_config(tiny).augmentation()
    schedule = yaml.safe_load(tiny.read_text())
    input_size = tuple(schedule["input_size"])
    lr = args.lr if args.lr is not None else float(schedule["lr"])
    torch.manual_seed(args.seed)
    init = build_motip(cfg).state_dict()
    rows = {}
    for mode in ("points", "box"):
        # PS-Track: UGL + PEWA on pseudo boxes; baseline: MOTIP's L1 (5) + GIoU (2) on gt boxes
        mode_cfg = dataclasses.replace(cfg, box_loss="ugl" if mode == "points" else "l1",
                                       lambda_giou=0.0 if mode == "points" else 0.4,
                                       use_pewa=mode == "points")
        ds = build_clip_dataset(train_seqs, mode, input_size, points, pseudo, augment=augment,
                                seed=args.seed, clip_length=cfg.clip_length,
                                max_interval=cfg.clip_max_interval, include_empty=True, progress=False)
        print(f"{mode}: training {args.steps} steps ...", flush=True)
        model = build_motip(mode_cfg)
        model.load_state_dict(init, strict=False)
        model, ips = train_tiny(model, motip_param_groups(model, lr, 0.1, 5e-4), ds, args.steps, args.seed,
                                lr, float(schedule["grad_clip"]), int(schedule["batch_size"]))
        res = track_sequence(MotipInference(model, input_size), MotipTracker(model), eval_seq, batch_size=1)
        pred = work / f"tracks_{mode}"
        res.write(pred / f"{eval_seq.name}.txt")
        figures = evaluate(eval_seq.path, pred)["combined"]
        rows[mode] = {**{k: figures[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")},
                      "train img/s": ips, "track fps": res.fps}
    print()
    print(f"{'labels':8s}" + "".join(f"{k:>13s}" for k in rows["box"]))
    for mode, r in rows.items():
        print(f"{mode:8s}" + "".join(f"{v:13.3f}" for v in r.values()))
    if rows["box"]["HOTA"] > 0:
        print(f"point / box HOTA: {rows['points']['HOTA'] / rows['box']['HOTA']:.3f}")
    return 0


def run_gpu_check(args) -> int:
    from pstrack.model.inference import MotipInference
    from pstrack.model.motip import build_motip, load_motip_config
    from pstrack.track.base import Detections
    from pstrack.track.motip_tracker import MotipTracker

    if not torch.cuda.is_available():
        print("--gpu-check needs a CUDA device")
        return 1
    dev = "cuda"
    cfg = dataclasses.replace(load_motip_config(ROOT / "configs" / "motip_dancetrack.yaml"),
                              pretrained=None, clip_length=args.clip)
    dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    model = build_motip(cfg).to(dev).train()
    print(f"device {torch.cuda.get_device_name()}, AMP {dtype}, params "
          f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M, deformable attention: "
          f"{'compiled kernel' if __import__('pstrack.model.motip', fromlist=['x']).compiled_kernel() else 'pure PyTorch'}")
    h, w = 800, 1440
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, args.clip, 3, h, w, generator=g).to(dev)
    n = 20
    centres = torch.rand(n, 2, generator=g) * torch.tensor([w - 200, h - 300]) + torch.tensor([100, 150])
    targets = [[{"points": (centres + t * 2).to(dev), "ids": torch.arange(n, device=dev),
                 "boxes": torch.cat([centres + t * 2 - torch.tensor([40, 100]),
                                     centres + t * 2 + torch.tensor([40, 100])], 1).to(dev),
                 "box_scores": torch.full((n,), 0.8, device=dev)} for t in range(args.clip)]]
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
    times = []
    torch.cuda.reset_peak_memory_stats()
    for i in range(4):
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        with torch.autocast("cuda", dtype=dtype):
            losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        scaler.scale(losses["loss"]).backward()
        scaler.unscale_(opt)
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
        scaler.step(opt)
        scaler.update()
        torch.cuda.synchronize()
        if i:
            times.append(time.perf_counter() - t0)
        print(f"  step {i}: " + ", ".join(f"{k} {float(v.detach()):.3f}" for k, v in losses.items()))
    print(f"training: {np.mean(times):.2f} s/step ({1 / np.mean(times):.3f} it/s, "
          f"{args.clip / np.mean(times):.1f} clip frames/s), peak memory "
          f"{torch.cuda.max_memory_allocated() / 2 ** 30:.1f} GiB")
    del opt, losses
    torch.cuda.empty_cache()
    torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        model.class_embed[-1].bias.fill_(0.0)        # untrained: make some queries confident
    detector = MotipInference(model, tuple(images.shape[-2:]), "cuda", dtype)
    tracker = MotipTracker(model)
    frames = [(f * 255).to(torch.uint8).permute(1, 2, 0).contiguous().cpu().numpy()
              for f in images[0, :min(args.clip, args.infer_frames)]]

    def step(rgb):
        (det,) = detector.detect_frames([rgb])
        return tracker.update(Detections(det["boxes"], det["scores"], det["embeddings"]))

    step(frames[0])
    torch.cuda.synchronize()
    t0 = time.perf_counter()
    count = 0
    while count < args.infer_frames:
        step(frames[count % len(frames)])
        count += 1
    torch.cuda.synchronize()
    sec = time.perf_counter() - t0
    print(f"inference (detector + ID decoder + assignment): {count / sec:.2f} frames/s, peak memory "
          f"{torch.cuda.max_memory_allocated() / 2 ** 30:.1f} GiB")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gpu-check", action="store_true", help="paper-size step + inference on CUDA")
    p.add_argument("--steps", type=int, default=300, help="training steps per label mode")
    p.add_argument("--frames", type=int, default=60, help="frames per synthetic sequence")
    p.add_argument("--lr", type=float, default=None, help="default: configs/motip_tiny.yaml's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--work", default=None, help="output folder (default: a new temporary one)")
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (0: torch's default; 1 is faster on a busy machine)")
    p.add_argument("--clip", type=int, default=30, help="--gpu-check: clip length")
    p.add_argument("--infer-frames", type=int, default=50, help="--gpu-check: frames to track")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch threads: {torch.get_num_threads()}")
    return run_gpu_check(args) if args.gpu_check else run_tiny(args)


if __name__ == "__main__":
    sys.exit(main())
