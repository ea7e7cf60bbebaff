"""The config of ``pstrack train`` (:class:`TrainConfig`) and its loader."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from pstrack.config import resolve_config
from pstrack.data.ranges import parse_frame_range
from pstrack.errors import PstrackError
from pstrack.labels.modes import LABEL_MODES
from pstrack.model.armot import ArmotConfig, armot_config_from_dict
from pstrack.model.detector import DetectorConfig, detector_config_from_dict
from pstrack.devices import TRAINING_PRECISIONS as AMP_MODES
from pstrack.model.motip import MotipConfig, motip_config_from_dict
from pstrack.model.transform import check_input_size
from pstrack.runs import ARCHS
from pstrack.train.augment import Augment

SCHEDULES = ("step", "cosine")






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
    Input: ``input_size`` ``(H, W)`` pixels (letterbox; :mod:`pstrack.model.transform`).
    Augmentation: ``augment`` on/off, ``hflip_p``, ``scale_range``, ``brightness``,
    ``contrast``, ``saturation``, ``hue``, ``mosaic_p``, ``copy_paste_p``, ``copy_paste_max``
    (:class:`~pstrack.train.augment.Augment`).
    Optimisation: ``epochs``, ``batch_size`` (per process), ``lr``, ``backbone_lr_mult``,
    ``weight_decay``, ``warmup`` and ``lr_drops`` (fractions of all steps), ``lr_gamma``,
    ``schedule`` (``'step'``: the drops; ``'cosine'``: cosine decay to 0 after the warm-up,
    ``lr_drops`` ignored), ``ema`` (decay of an exponential moving average of the weights
    per step, e.g. 0.99; 0 = off; with it ``model.pt`` and the epoch hook get the averaged
    weights), ``grad_clip`` (max gradient norm; 0 = off).
    Runtime: ``device`` (``auto|cpu|cuda``), ``amp`` (``auto|bf16|fp16|off``),
    ``num_workers`` (data-loader processes), ``threads`` (torch CPU threads; 0 = torch's
    default), ``seed``, ``progress``.
    Model: ``model``, :class:`~pstrack.model.detector.DetectorConfig` fields (``num_ids`` is
    set from the data), or :class:`~pstrack.model.motip.MotipConfig` fields for
    ``arch: motip`` (clip length and interval, inference thresholds included), or
    :class:`~pstrack.model.armot.ArmotConfig` fields for ``arch: armot``.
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
    mosaic_p: float = 0.0
    copy_paste_p: float = 0.0
    copy_paste_max: int = 3
    epochs: int = 10
    batch_size: int = 4
    lr: float = 1e-3
    backbone_lr_mult: float = 0.1
    weight_decay: float = 5e-4
    warmup: float = 0.1
    lr_drops: tuple[float, ...] = (0.6, 0.9)
    lr_gamma: float = 0.1
    schedule: str = "step"
    ema: float = 0.0
    grad_clip: float = 0.1
    device: str = "auto"
    amp: str = "auto"
    num_workers: int = 0
    threads: int = 0
    seed: int = 0
    progress: bool = True
    model: dict = field(default_factory=dict)

    # config loading checks ``model`` against the arch's model config, key by key
    _nested_fields = staticmethod(lambda values: {
        "model": {"motip": MotipConfig, "armot": ArmotConfig}.get(values.get("arch"), DetectorConfig)})

    def __post_init__(self):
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
        if not (0 < self.lr < float("inf")) or not all(v >= 0 for v in (self.backbone_lr_mult, self.weight_decay,
                                                                          self.grad_clip)):    # NaN fails both
            problems.append("lr must be a finite number > 0; backbone_lr_mult, weight_decay, grad_clip >= 0")
        if not 0 <= self.warmup < 1 or any(not 0 < d <= 1 for d in self.lr_drops):
            problems.append("warmup must be in [0, 1) and lr_drops in (0, 1] (fractions of all steps)")
        if self.num_workers < 0 or self.threads < 0:
            problems.append("num_workers and threads must be >= 0")
        if self.schedule not in SCHEDULES:
            problems.append(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if not 0.0 <= self.ema < 1.0:
            problems.append(f"ema must be in [0, 1), got {self.ema}")
        if problems:
            raise PstrackError("bad train config: " + "; ".join(problems))

    def augmentation(self):
        """The :class:`~pstrack.train.augment.Augment` of this config, or ``None`` when off."""
        if not self.augment:
            return None
        return Augment(self.hflip_p, self.scale_range, self.brightness, self.contrast,
                       self.saturation, self.hue, self.mosaic_p, self.copy_paste_p, self.copy_paste_max)

    def detector_config(self, num_ids: int | None = None):
        """The :class:`~pstrack.model.detector.DetectorConfig` of ``model`` (unknown keys are
        an error), with ``num_ids`` replaced when given."""
        values = dict(self.model)
        if num_ids is not None:
            values["num_ids"] = int(num_ids)
        return detector_config_from_dict(values)

    def motip_config(self):
        """The :class:`~pstrack.model.motip.MotipConfig` of ``model`` (``arch: motip``;
        unknown keys are an error)."""
        return motip_config_from_dict(dict(self.model))

    def model_config(self, num_ids: int | None = None):
        """The model config of ``arch`` with what the model resolves written down
        (``frozen_bn``: frozen exactly when pretrained, unless set); ``num_ids`` (dense only)
        as in :meth:`detector_config`."""
        if self.arch == "armot":
            mcfg = armot_config_from_dict(dict(self.model))
        else:
            mcfg = self.motip_config() if self.arch == "motip" else self.detector_config(num_ids)
        if mcfg.frozen_bn is None:
            mcfg = dataclasses.replace(mcfg, frozen_bn=mcfg.pretrained is not None)
        return mcfg



def load_train_config(yaml_path=None, overrides: dict[str, Any] | None = None,
                      model_overrides: dict[str, Any] | None = None) -> TrainConfig:
    """:class:`TrainConfig` from defaults, a YAML file and flag values (``None`` = unset);
    ``model_overrides`` update the ``model`` entry key by key."""
    cfg = resolve_config(TrainConfig, yaml_path, overrides)
    extra = {k: v for k, v in (model_overrides or {}).items() if v is not None}
    if extra:
        cfg = dataclasses.replace(cfg, model={**cfg.model, **extra})
    return cfg
