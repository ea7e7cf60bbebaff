"""Trained runs: rebuild the model of a run folder (any arch) for tracking or evaluation.

A run folder is what :func:`pstrack.train.train` writes: ``config.yaml`` (the resolved
training config, whose ``model`` entry rebuilds the model and whose ``input_size`` says how
frames are letterboxed), ``model.pt`` and, while training, ``checkpoint.pt``.
"""

from __future__ import annotations

from pathlib import Path

import torch
import yaml

from pstrack.devices import resolve_device
from pstrack.errors import PstrackError, warn
from pstrack.model.armot import armot_config_from_dict, load_armot
from pstrack.model.detector import detector_config_from_dict, load_detector
from pstrack.model.motip import load_motip, motip_config_from_dict

ARCHS = ("dense", "motip", "armot")


def run_arch(cfg: dict) -> str:
    """The ``arch`` of a run's config dict (``'dense'`` for runs made before the setting)."""
    return str(cfg.get("arch") or "dense")



def read_run_config(run_dir: str | Path) -> dict:
    """A run folder's ``config.yaml`` as a plain dict (an error when it is no run)."""
    run = Path(run_dir)
    cfg_path = run / "config.yaml"
    if not cfg_path.is_file():
        raise PstrackError("not a training run: no config.yaml", run)
    try:
        return yaml.safe_load(cfg_path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise PstrackError(f"malformed YAML: {exc}".splitlines()[0], cfg_path) from None


def load_model(run_dir: str | Path, device: str = "cpu",
               weights: str | Path | None = None) -> tuple[torch.nn.Module, dict]:
    """The trained model of a run folder, in eval mode on ``device``, and the run's
    config as a plain dict (``arch``, ``input_size`` ``[H, W]``, ``labels``, ``model`` = the
    DetectorConfig or, for ``arch: motip`` / ``armot``, the MotipConfig / ArmotConfig
    fields, ...). Uses ``model.pt``,
    or the last ``checkpoint.pt`` of a run that has not finished (with a warning); or
    ``weights``, a state-dict file of the same model (e.g. ``val_best.pt``, the checkpoint
    chosen on validation frames)."""
    run = Path(run_dir)
    cfg_path = run / "config.yaml"
    cfg = read_run_config(run)
    if weights is not None:
        weights = Path(weights)
        if not weights.is_file():
            raise PstrackError("no such weights file", weights)
    else:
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
        model = load_motip(motip_config_from_dict(model_cfg, cfg_path), weights)
    elif arch == "armot":
        model = load_armot(armot_config_from_dict(model_cfg, cfg_path), weights)
    else:
        model = load_detector(detector_config_from_dict(model_cfg, cfg_path), weights)
    return model.to(resolve_device(device)).eval(), cfg
