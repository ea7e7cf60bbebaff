"""Training the point-supervised detector: ``pstrack train`` and :func:`train`.

Two architectures (``arch``) share this one training loop, checkpointing, resume, precision
and DDP code and differ only in the model and the samples:

- ``'dense'`` (default): :class:`~pstrack.model.detector.PointDetector`, trained on single
  frames (:func:`~pstrack.data.clips.build_frame_dataset`), batches ``(B, 3, H, W)``;
- ``'motip'``: the query-based arm, :class:`~pstrack.model.motip.MOTIP` (Deformable DETR +
  ID decoder), trained on clips of ``model.clip_length`` frames
  (:func:`~pstrack.data.clips.build_clip_dataset`; one augmentation draw per clip),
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

Precision: ``amp='auto'`` is bf16 autocast on CPU (about 2x faster than fp32 there) and on
CUDA devices that support it, else fp16 with a gradient scaler; ``'off'`` is fp32.

Determinism: sample ``i`` of epoch ``e`` is augmented from ``(seed, e, i)``, the shuffle of
epoch ``e`` from ``(seed, e)``, the model is initialised from ``seed``: the same config on
the same machine gives the same losses. Resuming restores the RNG states, so two epochs in
one go equal one epoch plus a resumed one.

Multi-GPU: run under ``torchrun`` (see :mod:`pstrack.train.ddp`); ``batch_size`` is per
process, each process sees its share of every epoch (``DistributedSampler``) and rank 0
writes the files.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import yaml

from pstrack.config import config_to_dict, resolve_config, save_config
from pstrack.errors import PstrackError, warn
from pstrack.fsutil import atomic_save, atomic_write_text
from pstrack.devices import resolve_device
from pstrack.train import ddp

LOSS_KEYS = ("loss", "loss_cls", "loss_reg", "loss_id")
STEP_COLUMNS = ("epoch", "step", "lr") + LOSS_KEYS
AMP_MODES = ("auto", "bf16", "fp16", "off")
ARCHS = ("dense", "motip")


@dataclass
class TrainConfig:
    """Everything ``pstrack train`` does (defaults, then ``--config`` YAML, then flags).

    Architecture: ``arch`` (``'dense'``: the point detector; ``'motip'``: the query-based
    arm, trained on clips; module doc).
    Data: ``data`` (dataset root, a sequence folder, ...; see
    :func:`~pstrack.data.sequence.find_sequences`), ``split``, ``seqmap``; ``labels``
    (``'points'``: ``points`` and ``pseudo`` folders; ``'box'``: gt boxes, the
    box-supervised baseline); ``train_frames`` (``'FIRST-LAST'``, 1-based inclusive, or
    ``None`` for all); ``include_empty`` (also train on frames without any label);
    ``cache_frames`` (keep resized frames in memory, default; off: read each from disk when drawn).
    Input: ``input_size`` ``(H, W)`` pixels (letterbox; :mod:`pstrack.data.clips`).
    Augmentation: ``augment`` on/off, ``hflip_p``, ``scale_range``, ``brightness``,
    ``contrast``, ``saturation``, ``hue`` (:class:`~pstrack.data.clips.Augment`).
    Optimisation: ``epochs``, ``batch_size`` (per process), ``lr``, ``backbone_lr_mult``,
    ``weight_decay``, ``warmup`` and ``lr_drops`` (fractions of all steps), ``lr_gamma``,
    ``grad_clip`` (max gradient norm; 0 = off).
    Runtime: ``device`` (``auto|cpu|cuda``), ``amp`` (``auto|bf16|fp16|off``),
    ``num_workers`` (data-loader processes), ``threads`` (torch CPU threads; 0 = torch's
    default), ``seed``, ``progress``.
    Model: ``model``, :class:`~pstrack.model.detector.DetectorConfig` fields (``num_ids`` is
    set from the data), or :class:`~pstrack.model.motip.MotipConfig` fields for
    ``arch: motip`` (clip length and interval, inference thresholds included).
    """

    arch: str = "dense"
    data: str | None = None
    split: str | None = None
    seqmap: str | None = None
    labels: str = "points"
    points: str | None = None
    pseudo: str | None = None
    out: str | None = None
    train_frames: str | None = None
    include_empty: bool = False
    cache_frames: bool = True
    input_size: tuple[int, int] = (288, 384)
    augment: bool = True
    hflip_p: float = 0.5
    scale_range: tuple[float, float] = (0.75, 1.25)
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.02
    epochs: int = 10
    batch_size: int = 4
    lr: float = 1e-3
    backbone_lr_mult: float = 0.1
    weight_decay: float = 5e-4
    warmup: float = 0.1
    lr_drops: tuple[float, ...] = (0.6, 0.9)
    lr_gamma: float = 0.1
    grad_clip: float = 0.1
    device: str = "auto"
    amp: str = "auto"
    num_workers: int = 0
    threads: int = 0
    seed: int = 0
    progress: bool = True
    model: dict = field(default_factory=dict)

    def __post_init__(self):
        from pstrack.data.clips import LABEL_MODES, check_input_size, parse_frame_range

        self.input_size = check_input_size(self.input_size)
        self.scale_range = tuple(float(v) for v in self.scale_range)
        self.lr_drops = tuple(float(v) for v in self.lr_drops)
        if self.train_frames is not None and not isinstance(self.train_frames, str):
            first, last = parse_frame_range(self.train_frames)
            self.train_frames = f"{first}-{last}"
        parse_frame_range(self.train_frames)
        self.model = dict(self.model or {})
        problems = []
        if self.arch not in ARCHS:
            problems.append(f"arch must be one of {ARCHS}, got {self.arch!r}")
        if self.labels not in LABEL_MODES:
            problems.append(f"labels must be one of {LABEL_MODES}, got {self.labels!r}")
        if self.amp not in AMP_MODES:
            problems.append(f"amp must be one of {AMP_MODES}, got {self.amp!r}")
        if self.device not in ("auto", "cpu", "cuda") and not str(self.device).startswith("cuda:"):
            problems.append(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.epochs < 1 or self.batch_size < 1:
            problems.append("epochs and batch_size must be >= 1")
        if self.lr <= 0 or self.backbone_lr_mult < 0 or self.weight_decay < 0 or self.grad_clip < 0:
            problems.append("lr must be > 0; backbone_lr_mult, weight_decay, grad_clip >= 0")
        if not 0 <= self.warmup < 1 or any(not 0 < d <= 1 for d in self.lr_drops):
            problems.append("warmup must be in [0, 1) and lr_drops in (0, 1] (fractions of all steps)")
        if self.num_workers < 0 or self.threads < 0:
            problems.append("num_workers and threads must be >= 0")
        if problems:
            raise PstrackError("bad train config: " + "; ".join(problems))

    def augmentation(self):
        """The :class:`~pstrack.data.clips.Augment` of this config, or ``None`` when off."""
        from pstrack.data.clips import Augment

        if not self.augment:
            return None
        return Augment(self.hflip_p, self.scale_range, self.brightness, self.contrast,
                       self.saturation, self.hue)

    def detector_config(self, num_ids: int | None = None):
        """The :class:`~pstrack.model.detector.DetectorConfig` of ``model`` (unknown keys are
        an error), with ``num_ids`` replaced when given."""
        from pstrack.model.detector import DetectorConfig

        names = {f.name for f in dataclasses.fields(DetectorConfig)}
        unknown = sorted(set(self.model) - names)
        if unknown:
            raise PstrackError(f"unknown model settings: {', '.join(unknown)} "
                               f"(known: {', '.join(sorted(names))})")
        values = dict(self.model)
        if num_ids is not None:
            values["num_ids"] = int(num_ids)
        return DetectorConfig(**values)

    def motip_config(self):
        """The :class:`~pstrack.model.motip.MotipConfig` of ``model`` (``arch: motip``;
        unknown keys are an error)."""
        from pstrack.model.motip import motip_config_from_dict

        return motip_config_from_dict(dict(self.model))

    def model_config(self, num_ids: int | None = None):
        """The model config of ``arch`` with what the model resolves written down
        (``frozen_bn``: frozen exactly when pretrained, unless set); ``num_ids`` (dense only)
        as in :meth:`detector_config`."""
        mcfg = self.motip_config() if self.arch == "motip" else self.detector_config(num_ids)
        if mcfg.frozen_bn is None:
            mcfg = dataclasses.replace(mcfg, frozen_bn=mcfg.pretrained is not None)
        return mcfg


# -- devices, precision, optimiser ---------------------------------------------------------
def amp_dtype(amp: str, device: str) -> torch.dtype | None:
    """The autocast dtype for ``amp`` on ``device`` (``None``: fp32)."""
    if amp == "off":
        return None
    if amp == "fp16":
        if not device.startswith("cuda"):
            raise PstrackError("amp 'fp16' needs a CUDA device (use bf16 on CPU)")
        return torch.float16
    if amp == "bf16" or not device.startswith("cuda"):
        return torch.bfloat16
    return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16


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


def lr_factor(step: int, total: int, warmup: float, drops: tuple[float, ...], gamma: float) -> float:
    """Learning-rate factor at optimizer step ``step`` (0-based) of ``total``: linear warm-up
    over ``warmup * total`` steps, times ``gamma`` after each fraction in ``drops``."""
    n_warm = int(round(warmup * total))
    factor = (step + 1) / n_warm if step < n_warm else 1.0
    for d in drops:
        if step >= int(round(d * total)):
            factor *= gamma
    return factor


def targets_to(targets, device: str):
    """Target dicts of tensors (a list, or a list of lists for clips) moved to ``device``."""
    if isinstance(targets, dict):
        return {k: v.to(device, non_blocking=True) for k, v in targets.items()}
    return [targets_to(t, device) for t in targets]


def train_step(model, optimizer, scaler, images: torch.Tensor, targets: list, device: str,
               dtype: torch.dtype | None, grad_clip: float, where: str = "") -> torch.Tensor:
    """One optimizer step on a batch: ``images`` uint8 ``(B, 3, H, W)`` RGB and per-image
    targets (input pixels, :func:`pstrack.data.clips.collate_frames`), or clips: ``(B, T, 3,
    H, W)`` and targets ``[B][T]`` (:func:`pstrack.data.clips.collate_clips`). Runs the forward pass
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
def _rng_state() -> dict:
    np_state = np.random.get_state()
    state = {"torch": torch.get_rng_state(),
             "numpy_keys": torch.from_numpy(np_state[1].astype(np.int64)),
             "numpy_pos": int(np_state[2]),
             "python": random.getstate()[1]}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", state["numpy_keys"].numpy().astype(np.uint32), state["numpy_pos"], 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


# -- logging ----------------------------------------------------------------------------
def _csv_text(header, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([repr(v) if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def write_step_log(run: Path, history: list[list]) -> None:
    """``losses.csv``: one row per optimizer step (floats written exactly)."""
    atomic_write_text(run / "losses.csv", _csv_text(STEP_COLUMNS, history))


def write_epoch_log(run: Path, epochs: list[dict]) -> None:
    """``epochs.csv``: one row per epoch (means, throughput, hook metrics)."""
    keys: list[str] = []
    for e in epochs:
        keys += [k for k in e if k not in keys]
    atomic_write_text(run / "epochs.csv", _csv_text(keys, [[e.get(k, "") for k in keys] for e in epochs]))


def plot_losses(run: Path, history: list[list], steps_per_epoch: int) -> None:
    """``losses.png``: per-step losses (thin) and their running means over fractional epochs."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not history:
        return
    arr = np.asarray([r[3:] for r in history], np.float64)
    x = np.arange(1, len(arr) + 1) / max(1, steps_per_epoch)
    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    win = max(1, min(50, len(arr) // 10))
    kernel = np.ones(win) / win
    for j, name in enumerate(LOSS_KEYS):
        line, = ax.plot(x, arr[:, j], lw=0.5, alpha=0.35)
        if len(arr) >= win:
            smooth = np.convolve(arr[:, j], kernel, mode="valid")
            ax.plot(x[win - 1:], smooth, lw=1.5, color=line.get_color(), label=name)
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(f"training losses ({run.name})")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    fig.tight_layout()
    atomic_save(run / "losses.png", lambda tmp: fig.savefig(tmp, format="png"))


# -- the run folder ------------------------------------------------------------------------
def _compatible(saved: dict, now: dict) -> None:
    keys = ("arch", "labels", "input_size", "model", "train_frames", "batch_size")
    saved = {"arch": "dense", **saved}               # runs from before the arch setting
    diff = [k for k in keys if saved.get(k) != now.get(k)]
    if diff:
        raise PstrackError(f"cannot resume: the run was made with other settings for "
                           f"{', '.join(diff)} (use another --out for a new run)")


def _save_checkpoint(path: Path, state: dict) -> None:
    atomic_save(path, lambda tmp: torch.save(state, tmp))


def build_samples(cfg: TrainConfig, seqs, model_cfg, progress: bool):
    """The training samples of ``cfg`` and their collate function: frames for the dense
    arch, clips of ``model_cfg.clip_length`` frames for ``motip``."""
    from pstrack.data.clips import build_clip_dataset, build_frame_dataset, collate_clips, collate_frames

    common = (seqs, cfg.labels, cfg.input_size, cfg.points, cfg.pseudo, cfg.train_frames,
              cfg.augmentation(), cfg.seed)
    if cfg.arch == "motip":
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
    if cfg.arch == "motip":
        from pstrack.model.motip import build_motip, motip_param_groups

        model = build_motip(model_cfg)
        return model, motip_param_groups(model, cfg.lr, cfg.backbone_lr_mult, cfg.weight_decay)
    from pstrack.model.detector import PointDetector

    model = PointDetector(model_cfg)
    return model, param_groups(model, cfg.lr, cfg.backbone_lr_mult, cfg.weight_decay)


def train(cfg: TrainConfig, resume: bool = False,
          on_epoch_end: Callable[[torch.nn.Module, int], dict | None] | None = None) -> Path:
    """Train the model of ``cfg.arch`` as ``cfg`` says; return the run folder (``cfg.out``).

    ``resume``: continue the run in ``cfg.out`` from its ``checkpoint.pt`` (an error when the
    run was made with other data, labels, input size, batch size or model; more ``epochs``
    are allowed). Without ``resume`` a folder that already holds a run is an error.
    ``on_epoch_end(model, epoch)`` runs on rank 0 at the end of each epoch, before its
    checkpoint, with the (unwrapped) model and the 1-based epoch; a returned dict of numbers
    goes into ``epochs.csv`` (the hook for validation, e.g. HOTA on a val split). Under
    ``torchrun`` each process calls this function.
    """
    from tqdm import tqdm

    from pstrack.data.sequence import find_sequences

    if cfg.out is None:
        raise PstrackError("no run folder: set out (--out RUN)")
    if cfg.data is None:
        raise PstrackError("no training data: set data (--data ROOT)")
    if cfg.labels == "points" and (cfg.points is None or cfg.pseudo is None):
        raise PstrackError("label mode 'points' needs --points DIR and --pseudo DIR")
    run = Path(cfg.out)
    device = resolve_device(cfg.device)
    info, own_group = ddp.init_distributed(device)
    try:
        if device == "cuda" and info.distributed:
            device = f"cuda:{info.local_rank}"
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        elif info.distributed and device == "cpu":
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // info.world))
        ckpt_path = run / "checkpoint.pt"
        if not resume and (ckpt_path.exists() or (run / "model.pt").exists()):
            raise PstrackError("the run folder already holds a run (pass --resume to continue it, "
                               "or choose another --out)", run)
        ddp.barrier()

        seqs = find_sequences(cfg.data, split=cfg.split, seqmap=cfg.seqmap)
        model_cfg = cfg.model_config()                 # checks the model keys before any work
        dataset, collate = build_samples(cfg, seqs, model_cfg, progress=cfg.progress and info.is_main)
        if cfg.arch == "dense":                        # the identity classes come from the data
            model_cfg = cfg.model_config(num_ids=dataset.num_ids)
        cfg = dataclasses.replace(cfg, model=config_to_dict(model_cfg))
        cfg_dict = config_to_dict(cfg)
        frames_per_sample = model_cfg.clip_length if cfg.arch == "motip" else 1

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
            optimizer, lambda s: lr_factor(s, total_steps, cfg.warmup, cfg.lr_drops, cfg.lr_gamma))
        dtype = amp_dtype(cfg.amp, device)
        scaler = torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)
        dev_type = "cuda" if device.startswith("cuda") else "cpu"

        start_epoch, history, epoch_log = 0, [], []
        if resume and ckpt_path.exists():
            state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
            _compatible(state["config"], cfg_dict)
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            scheduler.load_state_dict(state["scheduler"])
            scaler.load_state_dict(state["scaler"])
            rng = state["rng"]
            if len(rng) == info.world:
                _set_rng_state(rng[info.rank])
            else:
                warn(f"resuming with {info.world} processes, the run had {len(rng)}: "
                     "random streams restart")
                torch.manual_seed(cfg.seed + state["epoch"] * 1000 + info.rank)
            start_epoch = int(state["epoch"])
            history = state["history"].tolist()
            history = [[int(r[0]), int(r[1])] + r[2:] for r in history]
            epoch_log = list(state.get("epochs", []))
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
                or cfg.include_empty or (cfg.arch == "motip" and not model_cfg.aux_loss))

        for epoch in range(start_epoch, cfg.epochs):
            sampler.set_epoch(epoch)
            dataset.set_epoch(epoch)
            loader_gen.manual_seed(cfg.seed * 100003 + epoch)
            train_model.train()
            sums = torch.zeros(len(LOSS_KEYS), dtype=torch.float64)
            t0 = time.perf_counter()
            bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch",
                       disable=not (cfg.progress and info.is_main), leave=False)
            for images, targets, _meta in bar:
                values = train_step(train_model, optimizer, scaler, images, targets, device, dtype,
                                    cfg.grad_clip, where=f"epoch {epoch + 1}, step {len(history) + 1}")
                lr = max(g["lr"] for g in optimizer.param_groups)    # the base (non-backbone) lr
                scheduler.step()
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
            rng_states = ddp.gather_objects(_rng_state())
            if info.is_main:
                if on_epoch_end is not None:
                    extra = on_epoch_end(model, epoch + 1)
                    if extra:
                        record.update({k: float(v) for k, v in extra.items()})
                    model.train()
                epoch_log.append(record)
                _save_checkpoint(ckpt_path, {
                    "epoch": epoch + 1, "config": cfg_dict, "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                    "scaler": scaler.state_dict(), "rng": rng_states,
                    "history": torch.tensor(history, dtype=torch.float64), "epochs": epoch_log})
                write_step_log(run, history)
                write_epoch_log(run, epoch_log)
                plot_losses(run, history, steps_per_epoch)
                if cfg.progress:
                    print(f"epoch {epoch + 1}/{cfg.epochs}: loss {means[0]:.4f} (cls {means[1]:.4f}, "
                          f"reg {means[2]:.4f}, id {means[3]:.4f}), "
                          f"{record['images_per_s']:.1f} images/s", flush=True)
            ddp.barrier()
        if info.is_main:
            atomic_save(run / "model.pt", lambda tmp: torch.save(model.state_dict(), tmp))
            if start_epoch >= cfg.epochs and history:
                write_step_log(run, history)
                write_epoch_log(run, epoch_log)
        ddp.barrier()
        return run
    finally:
        if own_group:
            ddp.shutdown()


def run_arch(cfg: dict) -> str:
    """The ``arch`` of a run's config dict (``'dense'`` for runs made before the setting)."""
    return str(cfg.get("arch") or "dense")


def load_model(run_dir: str | Path, device: str = "cpu") -> tuple[torch.nn.Module, dict]:
    """The trained model of a run folder, in eval mode on ``device``, and the run's
    config as a plain dict (``arch``, ``input_size`` ``[H, W]``, ``labels``, ``model`` = the
    DetectorConfig or, for ``arch: motip``, the MotipConfig fields, ...). Uses ``model.pt``,
    or the last ``checkpoint.pt`` of a run that has not finished (with a warning)."""
    from pstrack.model.detector import load_detector

    run = Path(run_dir)
    cfg_path = run / "config.yaml"
    if not cfg_path.is_file():
        raise PstrackError("not a training run: no config.yaml", run)
    try:
        cfg = yaml.safe_load(cfg_path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise PstrackError(f"malformed YAML: {exc}".splitlines()[0], cfg_path) from None
    weights = run / "model.pt"
    if not weights.is_file():
        weights = run / "checkpoint.pt"
        if not weights.is_file():
            raise PstrackError("the run has no model.pt and no checkpoint.pt", run)
        warn(f"{run} has no model.pt (training did not finish): using {weights.name}")
    model_cfg = dict(cfg.get("model") or {})
    if model_cfg.get("frozen_bn") is None:
        model_cfg["frozen_bn"] = model_cfg.get("pretrained") is not None
    model_cfg["pretrained"] = None                   # the weights come from the run
    arch = run_arch(cfg)
    if arch not in ARCHS:
        raise PstrackError(f"unknown arch {arch!r} (known: {', '.join(ARCHS)})", cfg_path)
    if arch == "motip":
        from pstrack.model.motip import load_motip, motip_config_from_dict

        model = load_motip(motip_config_from_dict(model_cfg, cfg_path), weights)
    else:
        det_cfg = TrainConfig(model=model_cfg, input_size=cfg.get("input_size", (288, 384))).detector_config()
        model = load_detector(det_cfg, weights)
    return model.to(resolve_device(device)).eval(), cfg


def load_train_config(yaml_path=None, overrides: dict[str, Any] | None = None,
                      model_overrides: dict[str, Any] | None = None) -> TrainConfig:
    """:class:`TrainConfig` from defaults, a YAML file and flag values (``None`` = unset);
    ``model_overrides`` update the ``model`` entry key by key."""
    cfg = resolve_config(TrainConfig, yaml_path, overrides)
    extra = {k: v for k, v in (model_overrides or {}).items() if v is not None}
    if extra:
        cfg = dataclasses.replace(cfg, model={**cfg.model, **extra})
    return cfg
