"""Training throughput with PEWA on and off, and inference speed of the two trained models.

Usage::

    .venv/bin/python bench/train_speed.py [--input-size 288x384] [--batch-size 4]
        [--blocks 5] [--steps 4] [--device auto] [--amp auto] [--threads 0]
        [--pewa-compile auto|1|0] [--compare pewa|precision]

``--compare precision`` times float32 against bf16 autocast training instead (both with
PEWA), side by side in the same alternating blocks, and says which of the two ``amp: auto``
picks on this machine (bf16 only on a CPU with bf16 units or a GPU; without the units bf16 is
emulated and several times slower).

Builds a small synthetic dataset (box labels, augmentation on: the trainer's real data
path), two detectors from the same initial weights, one with PEWA and one without, and
times the trainer's own optimizer step (:func:`pstrack.train.loop.train_step`, data
loading included) in alternating blocks of ``--steps`` steps after a warm-up, the order
inside each round swapped every round, so that both variants see the same machine load.
Prints per-block figures, the median images/s of each, their ratio and PEWA's cost, both in
wall-clock time and in this process's CPU time (with one thread, the CPU time a step takes
is its work whatever else runs on the machine; the load average is printed too). Then
times eval-mode inference (the tracker's path: ``prepare_image`` + forward + decode, frames
per second) of the PEWA-trained and the PEWA-free weights the same way. The target of the
issue: PEWA costs <= 5 % of training throughput; inference should not change (PEWA is
bypassed in eval mode). ``--pewa-compile`` sets ``PSTRACK_PEWA_COMPILE`` (see
:mod:`pstrack.model.excite`; the warm-up steps include the compilation, timed apart).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch


def _size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    return h, w


def main(argv=None) -> int:
    from pstrack.data.sequence import find_sequences
    from pstrack.data.synthetic import generate_dataset
    from pstrack.devices import amp_dtype, cpu_has_bf16_units, resolve_device
    from pstrack.model.detector import DetectorConfig, PointDetector
    from pstrack.model.transform import prepare_image
    from pstrack.train.augment import Augment
    from pstrack.train.datasets import build_frame_dataset, collate_frames
    from pstrack.train.loop import param_groups, train_step

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input-size", type=_size, default=(288, 384), help="H x W (default 288x384)")
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--blocks", type=int, default=5, help="timed blocks per variant")
    ap.add_argument("--steps", type=int, default=4, help="steps per timed block")
    ap.add_argument("--warmup", type=int, default=3, help="untimed steps per variant first")
    ap.add_argument("--infer-batch", type=int, default=8, help="frames per inference call (the tracker's 8)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--amp", default="auto", choices=("auto", "bf16", "fp16", "off"))
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--backbone", default="resnet18")
    ap.add_argument("--compare", default="pewa", choices=("pewa", "precision"),
                    help="pewa: PEWA on vs off at --amp (default); precision: float32 vs bf16, PEWA on")
    ap.add_argument("--pewa-compile", default=None, choices=("auto", "1", "0"),
                    help="PSTRACK_PEWA_COMPILE for this run (default: the environment's, else auto)")
    args = ap.parse_args(argv)
    if args.pewa_compile is not None:
        os.environ["PSTRACK_PEWA_COMPILE"] = args.pewa_compile

    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    dtype = amp_dtype(args.amp, device)
    H, W = args.input_size
    if args.compare == "precision":
        auto = amp_dtype("auto", device)
        print(f"amp auto picks {'bf16' if auto == torch.bfloat16 else auto or 'float32'} on this machine "
              f"(CPU bf16 units: {cpu_has_bf16_units()})")
    print(f"device {device}, autocast {dtype}, torch threads {torch.get_num_threads()}, "
          f"input {H}x{W}, batch {args.batch_size}, backbone {args.backbone}, "
          f"PSTRACK_PEWA_COMPILE={os.environ.get('PSTRACK_PEWA_COMPILE', 'auto')}")
    print(f"load average at start: {_load()} ({os.cpu_count()} CPUs)")

    with tempfile.TemporaryDirectory() as tmp:
        generate_dataset(Path(tmp) / "data", num_seqs=2, num_frames=24, num_objects=6, width=W, height=H, seed=0)
        seqs = find_sequences(Path(tmp) / "data")
        ds = build_frame_dataset(seqs, "box", (H, W), augment=Augment(), seed=0, progress=False)
        raw_frames = [seqs[0].frame(k) for k in seqs[0].frame_numbers[:args.infer_batch]]

    def loader_for(epoch: int):
        ds.set_epoch(epoch)
        g = torch.Generator().manual_seed(epoch)
        return iter(torch.utils.data.DataLoader(ds, batch_size=args.batch_size, shuffle=True, generator=g,
                                                collate_fn=collate_frames, drop_last=True))

    if args.compare == "precision":
        plan = (("float32", True, None), ("bf16", True, torch.bfloat16))
    else:
        plan = (("PEWA on", True, dtype), ("PEWA off", False, dtype))
    variants = {}
    for name, pewa, variant_dtype in plan:
        torch.manual_seed(0)
        model = PointDetector(DetectorConfig(backbone=args.backbone, num_ids=ds.num_ids, use_pewa=pewa)).to(device)
        model.train()
        opt = torch.optim.AdamW(param_groups(model, 1e-3, 0.1, 5e-4), lr=1e-3)
        scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
        variants[name] = {"model": model, "opt": opt, "scaler": scaler, "epoch": 0, "it": loader_for(0),
                          "dtype": variant_dtype,
                          "train": [], "cpu": [], "infer": []}

    def next_batch(v):
        try:
            return next(v["it"])
        except StopIteration:
            v["epoch"] += 1
            v["it"] = loader_for(v["epoch"])
            return next(v["it"])

    def run_steps(v, n: int) -> tuple[float, float]:
        """images/s of ``n`` steps in wall-clock and in process CPU time."""
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t, c = time.perf_counter(), time.process_time()
        for _ in range(n):
            images, targets, _ = next_batch(v)
            train_step(v["model"], v["opt"], v["scaler"], images, targets, device, v["dtype"], 0.1)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return n * args.batch_size / (time.perf_counter() - t), n * args.batch_size / (time.process_time() - c)

    names = list(variants)
    for name in names:
        t0 = time.perf_counter()
        run_steps(variants[name], args.warmup)
        print(f"warm-up {name}: {args.warmup} steps in {time.perf_counter() - t0:.1f} s"
              + (" (includes compiling PEWA)" if name == names[0] else ""))
    for r in range(args.blocks):
        for name in (names if r % 2 == 0 else names[::-1]):
            wall, cpu = run_steps(variants[name], args.steps)
            variants[name]["train"].append(wall)
            variants[name]["cpu"].append(cpu)

    if args.compare == "precision":
        return _report_precision(variants, names)

    @torch.no_grad()
    def infer(v) -> float:
        model = v["model"].eval()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t = time.perf_counter()
        batch = torch.stack([prepare_image(f, (H, W))[0] for f in raw_frames]).to(device)
        with torch.autocast("cuda" if device.startswith("cuda") else "cpu", dtype=dtype or torch.float32,
                            enabled=dtype is not None and device.startswith("cuda")):
            model(batch)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return len(raw_frames) / (time.perf_counter() - t)

    for name in names:
        infer(variants[name])                      # warm-up
    for r in range(args.blocks):
        for name in (names if r % 2 == 0 else names[::-1]):
            variants[name]["infer"].append(infer(variants[name]))

    print("\ntraining images/s per block (after warm-up):")
    for name in names:
        print(f"  {name:9s} " + "  ".join(f"{x:6.2f}" for x in variants[name]["train"]))
    med = {n: statistics.median(variants[n]["train"]) for n in names}
    ratio = med["PEWA on"] / med["PEWA off"]
    paired = statistics.median(a / b for a, b in zip(variants["PEWA on"]["train"], variants["PEWA off"]["train"]))
    print(f"median: PEWA on {med['PEWA on']:.2f} images/s, PEWA off {med['PEWA off']:.2f} images/s, "
          f"ratio on/off {ratio:.3f} -> PEWA costs {100 * (1 - ratio):.1f} % of training throughput "
          f"(target <= 5 %)")
    print(f"median of the per-round ratios (blocks run back to back): {paired:.3f} "
          f"-> {100 * (1 - paired):.1f} %")
    print("training images per CPU-second per block (process CPU time):")
    for name in names:
        print(f"  {name:9s} " + "  ".join(f"{x:6.2f}" for x in variants[name]["cpu"]))
    cmed = {n: statistics.median(variants[n]["cpu"]) for n in names}
    cpaired = statistics.median(a / b for a, b in zip(variants["PEWA on"]["cpu"], variants["PEWA off"]["cpu"]))
    print(f"CPU time: PEWA on {cmed['PEWA on']:.2f}, off {cmed['PEWA off']:.2f} images per CPU-s, "
          f"median per-round ratio {cpaired:.3f} -> PEWA costs {100 * (1 - cpaired):.1f} % (target <= 5 %)")
    spread = max(max(v["train"]) / min(v["train"]) for v in variants.values())
    if spread > 1.3:
        print(f"warning: block timings vary {spread:.1f}x (a busy machine?); rerun, e.g. with --threads 1")
    print(f"\ninference frames/s per block (eval mode, batch {len(raw_frames)}, "
          f"{'fp32' if not (dtype and device.startswith('cuda')) else dtype}):")
    for name in names:
        print(f"  {name:9s} " + "  ".join(f"{x:6.2f}" for x in variants[name]["infer"]))
    imed = {n: statistics.median(variants[n]["infer"]) for n in names}
    print(f"median: PEWA-trained {imed['PEWA on']:.2f} fps, PEWA-free {imed['PEWA off']:.2f} fps, "
          f"ratio {imed['PEWA on'] / imed['PEWA off']:.3f}")
    params = {n: sum(p.numel() for p in variants[n]["model"].parameters()) for n in names}
    print(f"parameters: PEWA on {params['PEWA on'] / 1e6:.2f} M, PEWA off {params['PEWA off'] / 1e6:.2f} M")
    print(f"load average at the end: {_load()}")
    return 0


def _report_precision(variants: dict, names: list[str]) -> int:
    """Print float32 against bf16 training throughput (images/s, wall and CPU time)."""
    a, b = names
    print("\ntraining images/s per block (after warm-up; wall clock, then process CPU time):")
    for key in ("train", "cpu"):
        for name in names:
            print(f"  {key:5s} {name:8s} " + "  ".join(f"{x:6.2f}" for x in variants[name][key]))
    med = {n: statistics.median(variants[n]["train"]) for n in names}
    paired = statistics.median(x / y for x, y in zip(variants[b]["train"], variants[a]["train"]))
    print(f"median: {a} {med[a]:.2f} images/s, {b} {med[b]:.2f} images/s; "
          f"{b}/{a} per round {paired:.2f}x")
    print(f"load average at the end: {_load()}")
    return 0


def _load() -> str:
    """The 1, 5 and 15 minute load averages, or '?' where the OS does not say."""
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "?"


if __name__ == "__main__":
    sys.exit(main())
