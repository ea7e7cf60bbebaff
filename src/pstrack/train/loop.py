"""Training the point-supervised detector: ``pstrack train`` and :func:`train`.

Two architectures (``arch``) share this one training loop, checkpointing, resume, precision
and DDP code and differ only in the model and the samples:

- ``'dense'`` (default): :class:`~pstrack.model.detector.PointDetector`, trained on single
  frames (:func:`~pstrack.train.datasets.build_frame_dataset`), batches ``(B, 3, H, W)``;
- ``'motip'``: the query-based arm, :class:`~pstrack.model.motip.MOTIP` (Deformable DETR +
  ID decoder), trained on clips of ``model.clip_length`` frames
  (:func:`~pstrack.train.datasets.build_clip_dataset`; one augmentation draw per clip),
  batches ``(B, T, 3, H, W)`` and targets ``[B][T]``; ``batch_size`` counts clips and
  ``images_per_s`` frames. Optimiser groups in Deformable DETR's way
  (:func:`~pstrack.model.motip.motip_param_groups`).

A run folder ``RUN`` (``--out``) holds:

- ``config.yaml``: the resolved :class:`TrainConfig`; its ``model`` entry is the full
  :class:`~pstrack.model.detector.DetectorConfig` (``num_ids`` filled from the data) or
  :class:`~pstrack.model.motip.MotipConfig` (``arch: motip``), and ``input_size`` /
  ``labels`` say how frames were prepared — everything :func:`load_model` needs to rebuild
  the model for tracking.
- ``checkpoint.pt``: written atomically after every epoch: model, optimizer, scheduler,
  grad-scaler and RNG states (per process), epoch and the loss history; ``resume``
  continues from it exactly.
- ``model.pt``: the final weights (a plain state dict), written when training ends.
- ``losses.csv`` (one row per step: epoch, step, lr, loss, loss_cls, loss_reg, loss_id;
  bit-identical for a fixed seed), ``epochs.csv`` (per epoch means, throughput and what the
  ``on_epoch_end`` hook returned) and ``losses.png``.

Optimisation (paper appendix A, scaled for short CPU runs; all configurable): AdamW, weight
decay 5e-4 on weights (not on biases and norm parameters), backbone learning rate x 0.1,
gradient clipping at norm 0.1. The schedule is per step: a linear warm-up over the first
``warmup`` fraction of all steps (the paper's 1 epoch of 10), then the learning rate times
``lr_gamma`` at each fraction in ``lr_drops`` of all steps (the paper's epochs 6 and 9 of
10). The base learning rate is 1e-3, not the paper's 1e-4: that value is for a pretrained
Deformable-DETR over 10 long epochs; the dense CNN detector here trains from random
initialisation (no weights can be downloaded) over few, short epochs.

Precision: ``amp='auto'`` is bf16 autocast on a CPU with bf16 units (AVX512-BF16 or AMX)
and on CUDA devices that support it, fp16 with a gradient scaler on other GPUs, and float32
on a CPU without bf16 units, where bf16 is emulated and about 10x slower; ``'off'`` is
float32 (:func:`pstrack.devices.amp_dtype`).

Determinism: sample ``i`` of epoch ``e`` is augmented from ``(seed, e, i)``, the shuffle of
epoch ``e`` from ``(seed, e)``, the model is initialised from ``seed``: the same config on
the same machine gives the same losses. Resuming restores the RNG states, so two epochs in
one go equal one epoch plus a resumed one.

Multi-GPU: run under ``torchrun`` (see :mod:`pstrack.train.ddp`); ``batch_size`` is per
process, each process sees its share of every epoch (``DistributedSampler``) and rank 0
writes the files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import random
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from pstrack.progress import progress_bar

from pstrack.config import config_to_dict, save_config
from pstrack.data.sequence import find_sequences
from pstrack.devices import amp_dtype, resolve_device
from pstrack.errors import PstrackError, warn
from pstrack.fingerprint import check_record, digest, read_record, write_record
from pstrack.locks import folder_lock, refuse_input_as_output
from pstrack.model.armot import armot_param_groups, build_armot
from pstrack.model.detector import PointDetector
from pstrack.model.motip import build_motip, motip_param_groups
from pstrack.train import ddp
from pstrack.train.checkpoint import (
    restore_checkpoint,
    rng_state,
    save_checkpoint,
    save_torch,
)
from pstrack.train.config import TrainConfig
from pstrack.train.datasets import (
    build_clip_dataset,
    build_frame_dataset,
    collate_clips,
    collate_frames,
)
from pstrack.train.logs import LOSS_KEYS, plot_losses, write_epoch_log, write_step_log
from pstrack.train.record import RECORD_NAME, check_pseudo_matches_points, run_record

logger = logging.getLogger(__name__)

# -- devices, precision, optimiser ---------------------------------------------------------


def param_groups(model: torch.nn.Module, lr: float, backbone_lr_mult: float,
                 weight_decay: float) -> list[dict]:
    """AdamW groups: backbone / rest x with / without weight decay (biases and norm
    parameters, i.e. tensors of one dimension, get none)."""
    groups: dict[tuple[bool, bool], list] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        key = (name.startswith("backbone."), p.ndim > 1)
        groups.setdefault(key, []).append(p)
    out = []
    for (is_backbone, decay), params in sorted(groups.items()):
        out.append({"params": params, "lr": lr * (backbone_lr_mult if is_backbone else 1.0),
                    "weight_decay": weight_decay if decay else 0.0})
    return out


def lr_factor(step: int, total: int, warmup: float, drops: tuple[float, ...], gamma: float,
              schedule: str = "step") -> float:
    """Learning-rate factor at optimizer step ``step`` (0-based) of ``total``: linear warm-up
    over ``warmup * total`` steps, then (``schedule='step'``) times ``gamma`` after each
    fraction in ``drops``, or (``'cosine'``) ``0.5 * (1 + cos(pi * t))`` with ``t`` going
    from 0 to 1 over the steps after the warm-up."""
    n_warm = int(round(warmup * total))
    factor = (step + 1) / n_warm if step < n_warm else 1.0
    if schedule == "cosine":
        if step < n_warm:
            return factor
        t = (step - n_warm) / max(1, total - n_warm)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))
    for d in drops:
        if step >= int(round(d * total)):
            factor *= gamma
    return factor


def make_ema(model: torch.nn.Module, decay: float):
    """An exponential moving average of ``model``'s parameters and buffers
    (:class:`torch.optim.swa_utils.AveragedModel`), updated once per optimizer step with
    decay ``min(decay, (1 + n) / (10 + n))`` after ``n`` updates (the ramp lets a short run's
    average forget the random initialisation). Eval mode; ``.module`` is the averaged model."""
    from torch.optim.swa_utils import AveragedModel

    def avg(averaged, current, n):
        d = min(decay, (1.0 + float(n)) / (10.0 + float(n)))
        return averaged * d + current * (1.0 - d)

    ema = AveragedModel(model, avg_fn=avg, use_buffers=True)
    ema.eval()
    return ema


def targets_to(targets, device: str):
    """Target dicts of tensors (a list, or a list of lists for clips) moved to ``device``."""
    if isinstance(targets, dict):
        return {k: v.to(device, non_blocking=True) for k, v in targets.items()}
    return [targets_to(t, device) for t in targets]


def train_step(model, optimizer, scaler, images: torch.Tensor, targets: list, device: str,
               dtype: torch.dtype | None, grad_clip: float, where: str = "") -> torch.Tensor:
    """One optimizer step on a batch: ``images`` uint8 ``(B, 3, H, W)`` RGB and per-image
    targets (input pixels, :func:`pstrack.train.datasets.collate_frames`), or clips: ``(B, T, 3,
    H, W)`` and targets ``[B][T]`` (:func:`pstrack.train.datasets.collate_clips`). Runs the forward pass
    under autocast ``dtype`` (``None``: fp32), backward through ``scaler``, clips the gradient
    norm at ``grad_clip`` (0: no clipping) and steps ``optimizer``. Returns the detached
    float32 losses ``(loss, loss_cls, loss_reg, loss_id)``; a non-finite loss raises
    :class:`PstrackError` before any update (``where`` names the step)."""
    images = images.to(device, non_blocking=True).float().div_(255.0)
    targets = targets_to(targets, device)
    dev_type = "cuda" if str(device).startswith("cuda") else "cpu"
    with torch.autocast(dev_type, dtype=dtype or torch.float32, enabled=dtype is not None):
        out = model(images, targets)
    values = torch.stack([out[k].detach().float() for k in LOSS_KEYS])
    if not bool(torch.isfinite(values).all()):
        raise PstrackError(f"training diverged: non-finite loss{' at ' + where if where else ''} "
                           f"({values.tolist()}); lower --lr")
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(out["loss"]).backward()
    if grad_clip > 0:
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_([p for g in optimizer.param_groups for p in g["params"]], grad_clip)
    scaler.step(optimizer)
    scaler.update()
    return values


# -- RNG states (all plain tensors / ints, loadable with weights_only=True) -----------------


# -- logging ----------------------------------------------------------------------------


# -- the run folder ------------------------------------------------------------------------


def build_samples(cfg: TrainConfig, seqs, model_cfg, progress: bool):
    """The training samples of ``cfg`` and their collate function: frames for the dense
    arch, clips of ``model_cfg.clip_length`` frames for ``motip`` and ``armot``."""
    common = (seqs, cfg.labels, cfg.input_size, cfg.points, cfg.pseudo, cfg.train_frames,
              cfg.augmentation(), cfg.seed)
    if cfg.arch in ("motip", "armot"):
        dataset = build_clip_dataset(*common, clip_length=model_cfg.clip_length,
                                     max_interval=model_cfg.clip_max_interval,
                                     include_empty=cfg.include_empty, progress=progress,
                                     cache_frames=cfg.cache_frames)
        most = max((len(lab) for lab in dataset.frames.labels), default=0)
        if most > model_cfg.num_id_vocabulary:
            warn(f"up to {most} objects in a frame but num_id_vocabulary is "
                 f"{model_cfg.num_id_vocabulary}: each clip trains identities on a random subset")
        return dataset, collate_clips
    return (build_frame_dataset(*common, cfg.include_empty, progress=progress, cache_frames=cfg.cache_frames),
            collate_frames)


def build_model(cfg: TrainConfig, model_cfg) -> tuple[torch.nn.Module, list[dict]]:
    """A fresh model of ``cfg.arch`` from its resolved ``model_cfg`` and its AdamW groups."""
    if cfg.arch == "armot":
        model = build_armot(model_cfg)
        return model, armot_param_groups(model, cfg.lr, cfg.backbone_lr_mult, cfg.weight_decay)
    if cfg.arch == "motip":
        model = build_motip(model_cfg)
        return model, motip_param_groups(model, cfg.lr, cfg.backbone_lr_mult, cfg.weight_decay)
    model = PointDetector(model_cfg)
    return model, param_groups(model, cfg.lr, cfg.backbone_lr_mult, cfg.weight_decay)


def train(cfg: TrainConfig, resume: bool = False,
          on_epoch_end: Callable[[torch.nn.Module, int], dict | None] | None = None,
          overwrite: bool = False, stop_after: int | None = None) -> Path:
    """Train the model of ``cfg.arch`` as ``cfg`` says; return the run folder (``cfg.out``).

    A folder that already holds a run made from the same settings and inputs (its
    ``fingerprint.json``, :mod:`pstrack.train.record`) is continued from its
    ``checkpoint.pt`` (more ``epochs`` are allowed), so rerunning an interrupted command
    resumes it; one made from other settings or inputs is an error naming what changed
    (``overwrite``: delete that run and start again). ``resume`` is accepted for runs from
    before fingerprints (it then only checks the checkpoint's config).
    ``on_epoch_end(model, epoch)`` runs on rank 0 at the end of each epoch, before its
    checkpoint, with the (unwrapped) model and the 1-based epoch; a returned dict of numbers
    goes into ``epochs.csv`` (the hook for validation, e.g. HOTA on a val split). Under
    ``torchrun`` each process calls this function. ``stop_after``: end after this 1-based
    epoch, the learning-rate schedule still being that of ``cfg.epochs`` (a rerun with the
    choices of an earlier one fixed, e.g. the epoch chosen on validation).
    """
    if cfg.out is None:
        raise PstrackError("no run folder: set out (--out RUN)")
    if cfg.data is None:
        raise PstrackError("no training data: set data (--data ROOT)")
    if cfg.labels == "points" and (cfg.points is None or cfg.pseudo is None):
        raise PstrackError("label mode 'points' needs --points DIR and --pseudo DIR")
    run = Path(cfg.out)
    refuse_input_as_output(run, {"data": cfg.data, "points": cfg.points, "pseudo": cfg.pseudo})
    device = resolve_device(cfg.device)
    info, own_group = ddp.init_distributed(device)
    lock = contextlib.ExitStack()
    try:
        if device == "cuda" and info.distributed:
            device = f"cuda:{info.local_rank}"
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        elif info.distributed and device == "cpu":
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // info.world))
        ckpt_path = run / "checkpoint.pt"
        seqs = find_sequences(cfg.data, split=cfg.split, seqmap=cfg.seqmap)
        if info.is_main:
            lock.enter_context(folder_lock(run, "run folder"))
        resume = prepare_run_folder(cfg, run, seqs, resume, overwrite, write=info.is_main)
        made_of = digest(run_record(cfg, seqs))        # sealed into each checkpoint
        ddp.barrier()

        model_cfg = cfg.model_config()                 # checks the model keys before any work
        dataset, collate = build_samples(cfg, seqs, model_cfg, progress=cfg.progress and info.is_main)
        if cfg.arch == "dense":                        # the identity classes come from the data
            model_cfg = cfg.model_config(num_ids=dataset.num_ids)
        cfg = dataclasses.replace(cfg, model=config_to_dict(model_cfg))
        cfg_dict = config_to_dict(cfg)
        frames_per_sample = model_cfg.clip_length if cfg.arch in ("motip", "armot") else 1

        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed % 2 ** 32)
        random.seed(cfg.seed)
        model, groups = build_model(cfg, model_cfg)
        model = model.to(device)
        optimizer = torch.optim.AdamW(groups, lr=cfg.lr)
        sampler = torch.utils.data.DistributedSampler(dataset, num_replicas=info.world, rank=info.rank,
                                                      shuffle=True, seed=cfg.seed, drop_last=False)
        loader_gen = torch.Generator()
        loader = torch.utils.data.DataLoader(
            dataset, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.num_workers,
            collate_fn=collate, pin_memory=device.startswith("cuda"), drop_last=False,
            generator=loader_gen, persistent_workers=False)
        steps_per_epoch = len(loader)
        total_steps = steps_per_epoch * cfg.epochs
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda s: lr_factor(s, total_steps, cfg.warmup, cfg.lr_drops, cfg.lr_gamma, cfg.schedule))
        dtype = amp_dtype(cfg.amp, device)
        scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
        dev_type = "cuda" if device.startswith("cuda") else "cpu"

        ema = make_ema(model, cfg.ema) if cfg.ema > 0 else None

        start_epoch, history, epoch_log = 0, [], []
        if resume and ckpt_path.exists():
            start_epoch, history, epoch_log = restore_checkpoint(
                ckpt_path, cfg_dict, model, optimizer, scheduler, scaler, info.rank, info.world, cfg.seed,
                ema=ema, record=made_of)
        elif resume and info.is_main:
            warn(f"{ckpt_path} not found: starting a new run")
        if info.rank and start_epoch == 0:
            torch.manual_seed(cfg.seed + info.rank)        # each process its own random stream
        if info.is_main:
            run.mkdir(parents=True, exist_ok=True)
            save_config(cfg, run / "config.yaml")

        train_model = model
        if info.distributed:
            train_model = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[info.local_rank] if dev_type == "cuda" else None,
                # PEWA skipped in some steps (pewa_p < 1) leaves its parameters without gradient;
                # so do empty frames, and MOTIP's earlier decoder-layer heads without aux_loss
                find_unused_parameters=bool(model_cfg.use_pewa and model_cfg.pewa_p < 1)
                or cfg.include_empty or (cfg.arch in ("motip", "armot") and not model_cfg.aux_loss))

        for epoch in range(start_epoch, min(cfg.epochs, stop_after or cfg.epochs)):
            sampler.set_epoch(epoch)
            dataset.set_epoch(epoch)
            loader_gen.manual_seed(cfg.seed * 100003 + epoch)
            train_model.train()
            sums = torch.zeros(len(LOSS_KEYS), dtype=torch.float64)
            t0 = time.perf_counter()
            bar = progress_bar(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch",
                               disable=not (cfg.progress and info.is_main), leave=False)
            for images, targets, _meta in bar:
                values = train_step(train_model, optimizer, scaler, images, targets, device, dtype,
                                    cfg.grad_clip, where=f"epoch {epoch + 1}, step {len(history) + 1}")
                lr = max(g["lr"] for g in optimizer.param_groups)    # the base (non-backbone) lr
                scheduler.step()
                if ema is not None:
                    ema.update_parameters(model)
                values = ddp.mean_over_ranks(values.cpu().double())
                sums += values
                history.append([epoch + 1, len(history) + 1, float(lr)] + [float(v) for v in values])
                bar.set_postfix(loss=f"{float(values[0]):.3f}")
            bar.close()
            seconds = time.perf_counter() - t0
            n_images = len(sampler) * info.world * frames_per_sample
            means = (sums / max(1, steps_per_epoch)).tolist()
            record = {"epoch": epoch + 1, **dict(zip(LOSS_KEYS, means)), "images": n_images,
                      "seconds": round(seconds, 3), "images_per_s": round(n_images / max(seconds, 1e-9), 3)}
            rng_states = ddp.gather_objects(rng_state())
            if info.is_main:
                if on_epoch_end is not None:
                    extra = on_epoch_end(model if ema is None else ema.module, epoch + 1)
                    if extra:
                        record.update({k: float(v) for k, v in extra.items()})
                    model.train()
                epoch_log.append(record)
                save_checkpoint(ckpt_path, {
                    "epoch": epoch + 1, "config": cfg_dict, "model": model.state_dict(),
                    **({"ema": ema.state_dict()} if ema is not None else {}),
                    "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                    "scaler": scaler.state_dict(), "rng": rng_states,
                    "history": torch.tensor(history, dtype=torch.float64), "epochs": epoch_log,
                    "record": made_of})
                write_step_log(run, history)
                write_epoch_log(run, epoch_log)
                plot_losses(run, history, steps_per_epoch)
                if cfg.progress:
                    logger.info(f"epoch {epoch + 1}/{cfg.epochs}: loss {means[0]:.4f} (cls {means[1]:.4f}, "
                          f"reg {means[2]:.4f}, id {means[3]:.4f}), "
                          f"{record['images_per_s']:.1f} images/s")
            ddp.barrier()
        if info.is_main:
            final = model if ema is None else ema.module
            save_torch(run / "model.pt", final.state_dict())
            if start_epoch >= cfg.epochs and history:
                write_step_log(run, history)
                write_epoch_log(run, epoch_log)
        ddp.barrier()
        return run
    finally:
        lock.close()
        if own_group:
            ddp.shutdown()


RUN_FILES = ("checkpoint.pt", "model.pt", "losses.csv", "epochs.csv", "losses.png", "config.yaml",
             RECORD_NAME)


def prepare_run_folder(cfg: TrainConfig, run: Path, seqs, resume: bool, overwrite: bool,
                       write: bool = True) -> bool:
    """Check ``run`` against the run ``cfg`` would make; returns whether to resume.

    A run there (checkpoint or model) from the same settings and inputs resumes; one from
    others raises :class:`PstrackError` naming what changed, unless ``overwrite`` (its files
    are then deleted). Pseudo boxes made from other points or frames are refused
    (:func:`~pstrack.train.record.check_pseudo_matches_points`). With ``write`` (rank 0)
    the record is written, before any epoch."""
    if cfg.labels == "points":
        check_pseudo_matches_points(cfg, seqs)
    record = run_record(cfg, seqs)
    has_run = (run / "checkpoint.pt").exists() or (run / "model.pt").exists()
    found = read_record(run / RECORD_NAME)
    if has_run and overwrite:
        if write:
            for name in RUN_FILES:
                (run / name).unlink(missing_ok=True)
        has_run, resume, found = False, False, None
    if has_run and found is None and not resume:
        raise PstrackError("the run folder holds a run without a fingerprint record (made by an "
                           "older pstrack): pass --resume to continue it, --overwrite to start "
                           "again, or choose another --out", run)
    if has_run and found is not None:
        check_record(found, record, run, "the run in this folder",
                     "rerun with --overwrite to train it again, or choose another --out")
        resume = True
    if write:
        if not (run / "checkpoint.pt").exists() and (run / "model.pt").exists() and found is None:
            pass                                      # an old finished run: leave it as it was
        else:
            write_record(run / RECORD_NAME, record)
    return resume


