"""Pseudo-labelling a dataset: point labels -> pseudo boxes with quality scores (TFP).

:func:`pseudo_label` ``(cfg: PseudoConfig, progress=True) -> dict[str, Path]`` is what
``pstrack pseudo`` runs.

Reads frames and points only (never a gt file). Writes ``<out>/<sequence>.txt``
(``frame,id,x,y,w,h,score,s_seg,iou_prior``, see :mod:`pstrack.labels.pseudo_boxes`) per sequence,
each atomically, and ``<out>/config.yaml`` (the resolved config). A sequence whose file
exists is not redone, so an interrupted run resumes; ``--workers N`` splits the
sequences across N processes.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import yaml
from tqdm import tqdm

from pstrack.config import config_to_dict, save_config
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.errors import PstrackError, warn
from pstrack.labels.points import load_sequence_points, points_path
from pstrack.labels.pseudo_boxes import pseudo_path, write_pseudo
from pstrack.pseudo.background import sequence_background
from pstrack.pseudo.segmenters import build_segmenter
from pstrack.pseudo.tfp import TFP, TFPConfig

# keys that do not change the output (a resumed run may differ in them)
_RUN_ONLY = ("workers", "device")


@dataclass
class PseudoConfig(TFPConfig):
    """Resolved config of ``pstrack pseudo``: the TFP settings plus inputs and backend.

    Attributes (beyond :class:`~pstrack.pseudo.tfp.TFPConfig`):
        data: dataset root (any layout :func:`~pstrack.data.sequence.find_sequences` reads).
        points: points folder (``<seq>.txt`` per sequence).
        out: output folder.
        segmenter: ``grabcut`` | ``sam`` | ``sam2``.
        checkpoint: weights file for ``sam`` / ``sam2``.
        device: ``auto`` | ``cpu`` | ``cuda``.
        workers: processes (sequences are split across them).
        motion: GrabCut's motion cue from a median background: ``auto`` (when the camera
            looks static), ``on`` (warn when it does not) or ``off``.
        motion_threshold: grey levels (0-255) that count as moving.
        background_samples: frames sampled for the median background.
        grabcut_*: :class:`~pstrack.pseudo.segmenters.grabcut.GrabCutSegmenter` settings.
        sam_model_type: SAM v1 ``vit_h`` / ``vit_l`` / ``vit_b`` (default: from the file name).
        sam2_config: sam2 model config name (default: from the file name).
    """

    data: str = ""
    points: str = ""
    out: str = ""
    segmenter: str = "grabcut"
    checkpoint: str | None = None
    device: str = "auto"
    workers: int = 1
    motion: str = "auto"
    motion_threshold: float = 30.0
    background_samples: int = 30
    grabcut_iterations: int = 3
    grabcut_motion_iterations: int = 0
    grabcut_max_side: int = 160
    grabcut_default_height: float = 0.45
    grabcut_default_aspect: float = 0.4
    grabcut_box_mode: str = "soft"
    sam_model_type: str | None = None
    sam2_config: str | None = None


def tfp_config(cfg: PseudoConfig) -> TFPConfig:
    """The TFP part of a :class:`PseudoConfig`."""
    return TFPConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(TFPConfig)})


def make_segmenter(cfg: PseudoConfig):
    """The segmenter a config names (see :func:`pstrack.pseudo.segmenters.build_segmenter`)."""
    if cfg.segmenter == "grabcut":
        return build_segmenter("grabcut", iterations=cfg.grabcut_iterations,
                               motion_iterations=cfg.grabcut_motion_iterations,
                               max_side=cfg.grabcut_max_side, default_height=cfg.grabcut_default_height,
                               default_aspect=cfg.grabcut_default_aspect, box_mode=cfg.grabcut_box_mode,
                               motion_threshold=cfg.motion_threshold)
    options = {}
    if cfg.segmenter == "sam" and cfg.sam_model_type:
        options["model_type"] = cfg.sam_model_type
    if cfg.segmenter == "sam2" and cfg.sam2_config:
        options["config"] = cfg.sam2_config
    return build_segmenter(cfg.segmenter, cfg.checkpoint, cfg.device, **options)


def _check(cfg: PseudoConfig) -> None:
    for key in ("data", "points", "out"):
        if not getattr(cfg, key):
            raise PstrackError(f"pstrack pseudo needs --{key}")
    if cfg.motion not in ("auto", "on", "off"):
        raise PstrackError(f"motion must be auto, on or off, not {cfg.motion!r}")
    if cfg.workers < 1:
        raise PstrackError("--workers must be at least 1")
    try:
        tfp_config(cfg)
    except ValueError as exc:
        raise PstrackError(str(exc)) from None


def _same_run(old: dict, new: dict) -> bool:
    drop = set(_RUN_ONLY)
    return {k: v for k, v in old.items() if k not in drop} == {k: v for k, v in new.items() if k not in drop}


def process_sequence(cfg: PseudoConfig, seq, segmenter=None, progress=None) -> Path:
    """Pseudo boxes of one :class:`~pstrack.data.sequence.Sequence`, written atomically to
    ``<out>/<name>.txt``; returns that path."""
    points = load_sequence_points(cfg.points, seq)
    seg = segmenter if segmenter is not None else make_segmenter(cfg)
    if hasattr(seg, "set_background"):
        bg = None
        if cfg.motion != "off":
            bg = sequence_background(seq, cfg.background_samples, cfg.motion_threshold)
            if bg is None and cfg.motion == "on":
                warn(f"{seq.name}: the camera does not look static; GrabCut runs without motion cue")
        seg.set_background(bg)
    table = TFP(seg, tfp_config(cfg)).run(seq.frame, points, seq.width, seq.height, progress)
    return write_pseudo(pseudo_path(cfg.out, seq.name), table)


def _worker(cfg_dict: dict, seq_path: str) -> str:
    cfg = PseudoConfig(**cfg_dict)
    seq = open_sequence(seq_path)
    process_sequence(cfg, seq)
    return seq.name


def pseudo_label(cfg: PseudoConfig, progress: bool = True) -> dict[str, Path]:
    """Run TFP over every sequence of ``cfg.data`` that has a points file.

    Returns ``{sequence name: pseudo-box file}`` for all sequences done (now or by an
    earlier run with the same config). Raises :class:`PstrackError` when ``cfg.out``
    holds the output of another config, or when no sequence has points.
    """
    _check(cfg)
    out = Path(cfg.out)
    seqs = find_sequences(cfg.data)
    with_points = [s for s in seqs if points_path(cfg.points, s.name).is_file()]
    have = {s.name for s in with_points}
    for s in seqs:
        if s.name not in have:
            warn(f"{s.name}: no points file in {cfg.points}; sequence skipped")
    if not with_points:
        raise PstrackError("no sequence of the dataset has a points file here", cfg.points)
    cfg_file = out / "config.yaml"
    if cfg_file.is_file():
        old = yaml.safe_load(cfg_file.read_text()) or {}
        if not _same_run(old, config_to_dict(cfg)):
            raise PstrackError("this output folder holds pseudo boxes made with another config; "
                               "use a new --out (or delete the folder)", cfg_file)
    save_config(cfg, cfg_file)
    done = {s.name: pseudo_path(out, s.name) for s in with_points if pseudo_path(out, s.name).is_file()}
    todo = [s for s in with_points if s.name not in done]
    if cfg.workers == 1 or len(todo) <= 1:
        passes = 2 if (cfg.mode == "offline" and cfg.prior) else 1
        total = sum(len(load_sequence_points(cfg.points, s)) for s in todo) * passes
        seg = make_segmenter(cfg) if todo else None
        with tqdm(total=total, unit="obj", disable=not progress, desc="pseudo") as bar:
            for s in todo:
                bar.set_postfix_str(s.name)
                done[s.name] = process_sequence(cfg, s, seg, bar.update)
    else:
        cfg_dict = dataclasses.asdict(cfg)
        with ProcessPoolExecutor(max_workers=min(cfg.workers, len(todo)),
                                 mp_context=mp.get_context("spawn")) as pool, \
                tqdm(total=len(todo), unit="seq", disable=not progress, desc="pseudo") as bar:
            futures = {pool.submit(_worker, cfg_dict, str(s.path)): s for s in todo}
            for fut in as_completed(futures):
                name = fut.result()
                done[name] = pseudo_path(out, name)
                bar.update(1)
    return dict(sorted(done.items()))
