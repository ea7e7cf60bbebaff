"""The paper's Table S2 (computational overhead of PS-Track against its baseline) for the
dense detector and the MOTIP arm, with and without PEWA and UGL.

Usage::

    .venv/bin/python bench/overhead.py [--sizes default paper] [--arms dense motip]
        [--threads 1] [--steps 3] [--paper-steps 1] [--paper-clip 4] [--device auto]
    .venv/bin/python bench/overhead.py --smoke          # tiny sizes, seconds (the test)

Rows: every (arm, size) with PEWA off / on and the box loss L1 / UGL. Sizes:

- dense ``default``: :class:`~pstrack.model.detector.DetectorConfig` defaults (ResNet-18)
  at 288 x 384, batch 4; dense ``paper``: the same head on the paper's ResNet-50 at
  800 x 1440, batch 1.
- MOTIP ``default``: ``configs/motip_tiny.yaml``; MOTIP ``paper``:
  ``configs/motip_dancetrack.yaml`` (ResNet-50, 6 + 6 layers, 300 queries, 800 x 1440)
  with random weights; on a CPU its 30-frame clips are cut to ``--paper-clip`` frames (all
  of them with gradients, as 4 of the 30 are in the paper) and ``--paper-steps`` steps.

Columns: parameters of the trained model (PEWA's branch included, as the paper counts it)
and of the inference graph (PEWA bypassed); FLOPs per frame of inference and of the
training forward pass (``torch.utils.flop_counter``: matrix products and convolutions; the
Haar transform's additions are not counted); peak training memory
(``torch.cuda.max_memory_allocated`` on a GPU; on a CPU the growth of the process's peak
resident set over model building, i.e. activations, gradients and optimizer state, each row
in a fresh process whose allocations are capped 1.5 GB below the free memory, so that a
row too big for the machine reports "out of memory" instead of waking the OOM killer); training images per second (median over the timed steps, after one
warm-up step; autocast as the trainer: bf16 on a CPU, AMP on a GPU), in wall-clock time and
per second of this process's CPU time (with one thread the latter is the step's work, nearly
whatever else runs: compare rows by it on a shared machine); inference frames per
second (the tracker's detector: the traced dense part, or MOTIP's detector, on a batch of
frames). Random inputs (20 objects per frame with points, boxes, S_joint 0.8). The device,
threads and load are printed. Prints a markdown table to paste beside the paper's
(MOTIP 59.1 M -> 61.9 M parameters, 408.9 G FLOPs both, 23.7 -> 24.2 GB, 29.82 -> 29.48 fps).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = (("baseline", False, False), ("+ PEWA", True, False), ("+ UGL", False, True),
            ("PS-Track (PEWA + UGL)", True, True))


def _load() -> str:
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "?"


def _rss_gb() -> float:
    """Peak resident set of this process so far, GB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def _free_gb() -> float:
    """MemAvailable of /proc/meminfo in GB (inf where there is none)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 2 ** 20
    except OSError:
        pass
    return float("inf")


def setting(arm: str, size: str, smoke: bool, paper_clip: int) -> dict:
    """Model config, input size, batch and steps of one (arm, size)."""
    from pstrack.model.detector import DetectorConfig
    from pstrack.model.motip import load_motip_config

    if arm == "dense":
        if smoke:
            return {"cfg": DetectorConfig(head_channels=16, embed_dim=8, num_ids=20), "hw": (64, 96), "batch": 2}
        if size == "default":
            return {"cfg": DetectorConfig(num_ids=20), "hw": (288, 384), "batch": 4}
        return {"cfg": DetectorConfig(backbone="resnet50", num_ids=20), "hw": (800, 1440), "batch": 1}
    name = "motip_dancetrack.yaml" if size == "paper" else "motip_tiny.yaml"
    cfg = dataclasses.replace(load_motip_config(ROOT / "configs" / name), pretrained=None)
    hw = (800, 1440) if size == "paper" else (128, 160)
    if smoke:
        cfg = dataclasses.replace(cfg, clip_length=2, grad_frames=0)
        hw = (64, 96)
    elif size == "paper" and paper_clip:
        cfg = dataclasses.replace(cfg, clip_length=paper_clip, grad_frames=0)
    return {"cfg": cfg, "hw": hw, "batch": 1 if size == "paper" else 2}


def _targets(n_frames: int, hw, seed: int, device) -> list[dict]:
    h, w = hw
    g = torch.Generator().manual_seed(seed)
    n = 20
    half = torch.tensor([w / 25, h / 10])
    centres = torch.rand(n, 2, generator=g) * torch.tensor([w * 0.8, h * 0.6]) + torch.tensor([w * 0.1, h * 0.2])
    out = []
    for t in range(n_frames):
        c = centres + t * 2
        out.append({"points": c.to(device), "ids": torch.arange(n, device=device),
                    "boxes": torch.cat([c - half, c + half], 1).to(device),
                    "box_scores": torch.full((n,), 0.8, device=device)})
    return out


def _train(model, images, targets, steps: int, dtype, cuda: bool) -> tuple[float, float, float]:
    """``steps`` timed AdamW steps after one warm-up: median wall and CPU seconds per step,
    and the peak training memory in GB (module doc)."""
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
    rss0 = _rss_gb()
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    times, cpu_times = [], []
    for i in range(steps + 1):
        if cuda:
            torch.cuda.synchronize()
        t0, c0 = time.perf_counter(), time.process_time()
        with torch.autocast("cuda" if cuda else "cpu", dtype=dtype or torch.float32, enabled=dtype is not None):
            losses = model(images, targets)
        opt.zero_grad(set_to_none=True)
        scaler.scale(losses["loss"]).backward()
        scaler.step(opt)
        scaler.update()
        del losses
        if cuda:
            torch.cuda.synchronize()
        if i:                                  # step 0 is the warm-up
            times.append(time.perf_counter() - t0)
            cpu_times.append(time.process_time() - c0)
    mem = (torch.cuda.max_memory_allocated() - base) / 2 ** 30 if cuda else _rss_gb() - rss0
    return statistics.median(times), statistics.median(cpu_times), mem


def measure(arm: str, size: str, pewa: bool, ugl: bool, args) -> dict:
    """All columns of one row (runs in its own process unless --smoke)."""
    from torch.utils.flop_counter import FlopCounterMode

    from pstrack.devices import amp_dtype, resolve_device
    from pstrack.model.detector import PointDetector
    from pstrack.model.inference import DenseInference, MotipInference
    from pstrack.model.motip import build_motip

    device = resolve_device(args.device)
    cuda = device.startswith("cuda")
    dtype = amp_dtype("auto", device)
    s = setting(arm, size, args.smoke, 0 if cuda else args.paper_clip)   # a GPU runs the 30 frames
    cfg = dataclasses.replace(s["cfg"], use_pewa=pewa, box_loss="ugl" if ugl else "l1")
    hw, batch = s["hw"], s["batch"]
    torch.manual_seed(0)
    model = (PointDetector(cfg) if arm == "dense" else build_motip(cfg)).to(device)
    params = sum(p.numel() for p in model.parameters())
    params_infer = params - sum(p.numel() for n, p in model.named_parameters() if n.startswith("pewa."))
    frames_per_sample = 1 if arm == "dense" else cfg.clip_length
    g = torch.Generator().manual_seed(1)
    if arm == "dense":
        images = torch.rand(batch, 3, *hw, generator=g).to(device)
        targets = [_targets(1, hw, i, device)[0] for i in range(batch)]
    else:
        images = torch.rand(batch, cfg.clip_length, 3, *hw, generator=g).to(device)
        targets = [_targets(cfg.clip_length, hw, i, device) for i in range(batch)]

    # FLOPs per frame: inference (eval, one frame) and the training forward pass (weights
    # frozen meanwhile: the counter's module tracker cannot hook leaves under no_grad)
    one = torch.rand(1, 3, *hw, generator=g).to(device)
    trainable = [p for p in model.parameters() if p.requires_grad]
    for p in trainable:
        p.requires_grad_(False)
    model.eval()
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        model(one)
    flops_infer = fc.get_total_flops()
    model.train()
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        model(images, targets)
    flops_train_fwd = fc.get_total_flops() / (batch * frames_per_sample)
    for p in trainable:
        p.requires_grad_(True)

    # training steps (on a CPU under a memory limit: a failed allocation ends the columns)
    steps = args.paper_steps if size == "paper" else args.steps
    try:
        step_s, step_cpu, mem_gb = _train(model, images, targets, steps, dtype, cuda)
        train = {"train_mem_gb": mem_gb, "train_images_s": batch * frames_per_sample / step_s,
                 "train_images_cpu_s": batch * frames_per_sample / step_cpu}
    except (RuntimeError, MemoryError) as exc:
        if not isinstance(exc, MemoryError) and "memory" not in str(exc).lower():
            raise
        train = {"train_error": f"out of memory ({str(exc).splitlines()[0][:80]})"}
    model.zero_grad(set_to_none=True)

    # inference: the tracker's detector on a batch of frames (no frame decoding)
    model.eval()
    n_inf = 1 if size == "paper" else (2 if args.smoke else 8)
    frames = (torch.rand(n_inf, *hw, 3, generator=g) * 255).to(torch.uint8).numpy()
    frames = list(frames)
    if arm == "dense":
        det = DenseInference(model, hw, device, batch_size=n_inf)
    else:
        det = MotipInference(model, hw, device, dtype if cuda else None)
    prepared = det.prepare_frames(frames)
    det.detect_prepared(prepared)             # warm-up (traces on the CPU)
    reps = 1 if size == "paper" else 3
    ts = []
    for _ in range(reps):
        if cuda:
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        det.detect_prepared(prepared)
        if cuda:
            torch.cuda.synchronize()
        ts.append(time.perf_counter() - t0)
    return {"arm": arm, "size": size, "pewa": pewa, "ugl": ugl, "input": list(hw), "batch": batch,
            "frames_per_sample": frames_per_sample, "params_m": params / 1e6,
            "params_infer_m": params_infer / 1e6, "gflops_infer": flops_infer / 1e9,
            "gflops_train_fwd": flops_train_fwd / 1e9, **train, "train_steps": steps,
            "infer_fps": n_inf / statistics.median(ts), "device": device}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arms", nargs="+", default=["dense", "motip"], choices=("dense", "motip"))
    ap.add_argument("--sizes", nargs="+", default=["default", "paper"], choices=("default", "paper"))
    ap.add_argument("--variants", nargs="+", default=[v[0] for v in VARIANTS],
                    choices=[v[0] for v in VARIANTS])
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--steps", type=int, default=3, help="timed training steps at the default size")
    ap.add_argument("--paper-steps", type=int, default=1, help="timed training steps at the paper's size")
    ap.add_argument("--paper-clip", type=int, default=4,
                    help="clip length of the paper-size MOTIP on a CPU (0: the config's 30; on a GPU always 30)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, one step, in this process")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)     # a child process's row
    ap.add_argument("--mem-limit-gb", type=float, default=0.0, help=argparse.SUPPRESS)
    return ap


def _child(arm, size, name, args) -> dict:
    """One row in a fresh process (its peak memory is its own)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--one", json.dumps([arm, size, name]),
           "--threads", str(args.threads), "--steps", str(args.steps), "--paper-steps", str(args.paper_steps),
           "--paper-clip", str(args.paper_clip), "--device", args.device]
    if not args.device.startswith("cuda") and not torch.cuda.is_available():
        cmd += ["--mem-limit-gb", f"{max(_free_gb() - 1.5, 1.0):.1f}"]
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"arm": arm, "size": size, "variant": name, "error": f"exit {proc.returncode}: {tail[0][:200]}"}
    return json.loads(lines[-1])


def table(rows: list[dict]) -> str:
    head = ("| arm | size | variant | params (train / infer) | GFLOPs / frame (infer / train fwd) "
            "| train mem. GB | train images/s (per CPU-s) | inference fps |")
    out = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['arm']} | {r['size']} | {r['variant']} | {r['error']} | | | | |")
            continue
        if "train_error" in r:
            mem, ips = r["train_error"], "-"
        else:
            mem = f"{r['train_mem_gb']:.2f}"
            ips = (f"{r['train_images_s']:.2f} ({r['train_images_cpu_s']:.2f}; "
                   f"{r['train_steps']} step{'s' if r['train_steps'] > 1 else ''})")
        out.append(f"| {r['arm']} | {r['size']} {r['input'][0]}x{r['input'][1]} | {r['variant']} | "
                   f"{r['params_m']:.2f} M / {r['params_infer_m']:.2f} M | "
                   f"{r['gflops_infer']:.1f} / {r['gflops_train_fwd']:.1f} | {mem} | {ips} | "
                   f"{r['infer_fps']:.2f} |")
    return "\n".join(out)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    flags = {v[0]: v[1:] for v in VARIANTS}
    if args.one:
        arm, size, name = json.loads(args.one)
        if args.mem_limit_gb:                  # allocations past it fail here, not in the OOM killer
            cap = int(args.mem_limit_gb * 2 ** 30)
            resource.setrlimit(resource.RLIMIT_DATA, (cap, cap))
        row = measure(arm, size, *flags[name], args)
        print(json.dumps({**row, "variant": name}))
        return 0
    from pstrack.devices import resolve_device

    device = resolve_device(args.device)
    what = torch.cuda.get_device_name() if device.startswith("cuda") else f"CPU ({os.cpu_count()} cores)"
    print(f"device {device}: {what}, torch threads {torch.get_num_threads()}, load average {_load()}")
    if args.smoke:
        args.steps = args.paper_steps = 1
        args.sizes, args.variants = ["default"], ["baseline", "PS-Track (PEWA + UGL)"]
        print("smoke: tiny sizes, one timed step, every row in this process (memory not per row)")
    elif not device.startswith("cuda") and "paper" in args.sizes:
        print(f"paper size on a CPU: {args.paper_steps} timed training step(s) at batch 1 after one warm-up; "
              f"MOTIP clips of {args.paper_clip or 30} frames instead of 30")
    rows = []
    for arm in args.arms:
        for size in args.sizes:
            for name in args.variants:
                t0 = time.perf_counter()
                if args.smoke:
                    row = {**measure(arm, size, *flags[name], args), "variant": name}
                else:
                    row = _child(arm, size, name, args)
                rows.append(row)
                print(f"  {arm} {size} {name}: {time.perf_counter() - t0:.0f} s"
                      + (f" ({row['error']})" if "error" in row else ""), flush=True)
    print()
    print(table(rows))
    print(f"\nload average at the end: {_load()}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
