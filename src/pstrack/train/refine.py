"""Self-training (issue 13; beyond the paper, standard in point-supervised detection).

After a first training on TFP's pseudo boxes, the trained dense detector predicts a box at
every labelled object of the training frames, and the prediction and the pseudo box are
fused per object by their reliabilities; the detector then trains again on the fused boxes.

Per pseudo-box row (one per click):

- **prediction**: the frame is letterboxed as for tracking; the box is the one the detector
  regresses from the cell under the object's centre (the pseudo box's centre: the click, or
  TFP's denoised click), *whatever the cell's heat-map score*: cell centre minus / plus the
  predicted side distances, back to frame pixels;
- **its confidence** ``c``: the same on the horizontally flipped frame, flipped back;
  ``c = IoU(box, flipped box)`` (a box the detector is sure of does not move when the frame
  is mirrored) and the prediction is the mean of the two (``flip=False``: one pass, ``c`` =
  the cell's heat-map score);
- **fusion** with the pseudo box ``B_t`` of score ``S_t`` (``S_joint``): weights ``S_t`` and
  ``c``; the fused box is the weighted mean of the two boxes' widths and heights, centred on
  the pseudo box's centre (``recentre``; the click is the object's centre in the paper's
  protocol) or at the weighted mean centre;
- **score**: ``S = (S_t^2 + c^2) / (S_t + c) * (alpha * IoU(B_t, B_pred) + beta)``, the
  reliability-weighted mean of the two reliabilities times the ``S_joint``-style agreement
  term of the two independent estimates; written with ``s_seg = c`` and
  ``iou_prior = IoU(B_t, B_pred)``. A failed pseudo box (``S_t = 0``) takes the prediction
  (agreement term ``no_prior_iou``) unless ``c`` is below ``min_confidence``, then it stays
  failed.

Reads frames, points and pseudo boxes only: never a gt file. Output: a pseudo-box folder
(``<out>/<sequence>.txt`` per sequence, :mod:`pstrack.labels.pseudo_boxes`), each written
atomically, plus ``<out>/config.yaml``; a sequence whose file exists is not redone (resume).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from pstrack.boxes import iou_pairs, xyxy_to_xywh
from pstrack.config import config_to_dict, save_config
from pstrack.errors import PstrackError
from pstrack.fingerprint import check_record, file_digest, frames_digest, read_record, write_record
from pstrack.labels.points import load_sequence_points, points_path
from pstrack.labels.pseudo_boxes import (
    PseudoTable,
    pseudo_path,
    read_pseudo,
    write_pseudo,
)
from pstrack.model.transform import Letterbox, boxes_to_frame, points_to_input
from pstrack.pseudo.labelling import check_output, made_from, record_path, seal_output

logger = logging.getLogger("pstrack")
_RUN_ONLY = ("device", "batch_size")


@dataclass
class RefineConfig:
    """Settings of ``pstrack refine`` (one round of self-training; see the module doc).

    Attributes:
        run: trained run folder (a dense-arch ``pstrack train`` output).
        data: dataset root; ``split``: its split (``None``: any layout).
        points: points folder the pseudo boxes were made from.
        pseudo: pseudo-box folder to refine (TFP's, or an earlier round's).
        out: output pseudo-box folder.
        device: ``auto`` | ``cpu`` | ``cuda``; ``batch_size``: frames per forward pass.
        flip: confidence from flip agreement (else the cell's heat-map score).
        recentre: centre fused boxes on the pseudo box's centre.
        alpha, beta, no_prior_iou: the agreement term (as in ``S_joint``).
        min_confidence: a failed pseudo box takes the prediction only when ``c`` reaches this.
    """

    run: str = ""
    data: str = ""
    split: str | None = None
    points: str = ""
    pseudo: str = ""
    out: str = ""
    device: str = "auto"
    batch_size: int = 8
    flip: bool = True
    recentre: bool = True
    alpha: float = 0.8
    beta: float = 0.2
    no_prior_iou: float = 0.5
    min_confidence: float = 0.3


# -- predictions at given points ------------------------------------------------------------
def cell_boxes(ltrb: torch.Tensor, points: np.ndarray, stride: float) -> np.ndarray:
    """Boxes regressed from the cells under ``points``.

    Args:
        ltrb: ``(4, h, w)`` side distances (input pixels) of one image.
        points: ``(N, 2)`` input pixels.
        stride: input pixels per cell.

    Returns:
        ``(N, 4)`` float32 xyxy input pixels (cell centre minus / plus the distances).
    """
    _, h, w = ltrb.shape
    p = np.asarray(points, np.float64).reshape(-1, 2)
    col = np.clip(np.floor(p[:, 0] / stride), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor(p[:, 1] / stride), 0, h - 1).astype(np.int64)
    d = ltrb.float()[:, torch.as_tensor(row), torch.as_tensor(col)].T.cpu().numpy()   # (N, 4)
    cx, cy = (col + 0.5) * stride, (row + 0.5) * stride
    return np.stack([cx - d[:, 0], cy - d[:, 1], cx + d[:, 2], cy + d[:, 3]], 1).astype(np.float32)


def cell_scores(heatmap_logits: torch.Tensor, points: np.ndarray, stride: float) -> np.ndarray:
    """Heat-map scores (sigmoid, in [0, 1]) of the cells under ``points`` (``(N, 2)`` input
    pixels) of one image's ``(1, h, w)`` logits."""
    _, h, w = heatmap_logits.shape
    p = np.asarray(points, np.float64).reshape(-1, 2)
    col = np.clip(np.floor(p[:, 0] / stride), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor(p[:, 1] / stride), 0, h - 1).astype(np.int64)
    return torch.sigmoid(heatmap_logits.float()[0, torch.as_tensor(row), torch.as_tensor(col)]).cpu().numpy()


def unflip_boxes(xyxy: np.ndarray, width: float) -> np.ndarray:
    """xyxy boxes on a horizontally mirrored image of ``width`` pixels -> on the image."""
    b = np.asarray(xyxy, np.float32).reshape(-1, 4)
    return np.stack([width - b[:, 2], b[:, 1], width - b[:, 0], b[:, 3]], 1).astype(np.float32)


@torch.no_grad()
def predict_at_points(model, frames: list[np.ndarray], points: list[np.ndarray], input_size,
                      device: str = "cpu", flip: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """The dense detector's box at given points of each frame, with a confidence.

    Args:
        model: a :class:`~pstrack.model.detector.PointDetector` in eval mode.
        frames: RGB uint8 frames (any size).
        points: per frame ``(N_i, 2)`` frame pixels.
        input_size: ``(H, W)`` network input (the run's).
        device: torch device of the model.
        flip: confidence from flip agreement (module doc), else the heat-map score.

    Returns:
        per frame ``(boxes (N_i, 4) float32 xyxy frame pixels, confidence (N_i,) float32)``.
    """
    letterbox = Letterbox(input_size)
    batch, metas = letterbox.images(frames)
    batch = batch.to(device)
    out = model.forward_dense(batch)
    out_f = model.forward_dense(torch.flip(batch, dims=[-1])) if flip else None
    width_in = float(batch.shape[-1])
    results = []
    for i, (meta, pts) in enumerate(zip(metas, points)):
        p_in = points_to_input(pts, meta.scale, meta.pad)
        box = cell_boxes(out["ltrb"][i], p_in, model.stride)
        if flip:
            p_f = p_in.copy()
            p_f[:, 0] = width_in - p_f[:, 0]
            box_f = unflip_boxes(cell_boxes(out_f["ltrb"][i], p_f, model.stride), width_in)
            conf = iou_pairs(box, box_f) if len(box) else np.zeros(0, np.float32)
            box = (box + box_f) / 2
        else:
            conf = cell_scores(out["heatmap"][i], p_in, model.stride)
        fb = boxes_to_frame(box, meta.scale, meta.pad)
        w, h = meta.size
        fb[:, 0::2] = np.clip(fb[:, 0::2], 0, w)
        fb[:, 1::2] = np.clip(fb[:, 1::2], 0, h)
        results.append((fb.astype(np.float32), np.asarray(conf, np.float32)))
    return results


# -- fusion -----------------------------------------------------------------------------
def fuse_boxes(tfp_xyxy, tfp_score, pred_xyxy, pred_conf, recentre: bool = True, alpha: float = 0.8,
               beta: float = 0.2, no_prior_iou: float = 0.5, min_confidence: float = 0.3
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fuse pseudo boxes with predictions by their reliabilities (module doc).

    Args:
        tfp_xyxy, pred_xyxy: ``(N, 4)`` xyxy pixels.
        tfp_score: ``(N,)`` ``S_joint`` in [0, 1] (0: failed pseudo box).
        pred_conf: ``(N,)`` prediction confidences in [0, 1].

    Returns:
        fused ``(N, 4)`` xyxy pixels, score ``(N,)`` in [0, 1] and ``IoU(B_t, B_pred)`` ``(N,)``.
    """
    bt = np.asarray(tfp_xyxy, np.float64).reshape(-1, 4)
    bp = np.asarray(pred_xyxy, np.float64).reshape(-1, 4)
    st = np.clip(np.asarray(tfp_score, np.float64), 0, 1)
    cp = np.clip(np.asarray(pred_conf, np.float64), 0, 1)
    iou = iou_pairs(bt.astype(np.float32), bp.astype(np.float32)).astype(np.float64) if len(bt) else np.zeros(0)
    tot = st + cp
    wt = np.where(tot > 0, st / np.maximum(tot, 1e-12), 0.5)
    size = wt[:, None] * (bt[:, 2:] - bt[:, :2]) + (1 - wt[:, None]) * (bp[:, 2:] - bp[:, :2])
    if recentre:
        centre = (bt[:, :2] + bt[:, 2:]) / 2
    else:
        centre = wt[:, None] * (bt[:, :2] + bt[:, 2:]) / 2 + (1 - wt[:, None]) * (bp[:, :2] + bp[:, 2:]) / 2
    failed = st <= 0
    # a failed pseudo box's box is the zero-size box at the point: its centre is the point
    agree = np.where(failed, no_prior_iou, iou)
    score = np.where(tot > 0, (st ** 2 + cp ** 2) / np.maximum(tot, 1e-12), 0.0) * (alpha * agree + beta)
    keep_failed = failed & (cp < min_confidence)
    fused = np.concatenate([centre - size / 2, centre + size / 2], 1)
    fused[keep_failed] = bt[keep_failed]
    score[keep_failed] = 0.0
    return fused.astype(np.float32), np.clip(score, 0, 1).astype(np.float32), iou.astype(np.float32)


# -- a dataset --------------------------------------------------------------------------
def refine_sequence(cfg: RefineConfig, seq, model, input_size, device: str) -> PseudoTable:
    """One sequence's refined pseudo boxes (nothing is written)."""
    table = read_pseudo(pseudo_path(cfg.pseudo, seq.name))
    seq.check_labelled_boxes(table.frame, table.xywh, table.line, table.path, "pseudo-box")
    table = table.sorted()
    points = load_sequence_points(cfg.points, seq)
    key_p = set(zip(points.frame.tolist(), points.id.tolist()))
    missing = [i for i, k in enumerate(zip(table.frame.tolist(), table.id.tolist())) if k not in key_p]
    if missing:
        i = missing[0]
        raise PstrackError(f"pseudo box of id {int(table.id[i])} has no point in {points_path(cfg.points, seq.name)}",
                           table.path, int(table.line[i]), int(table.frame[i]))
    bt = table.xyxy
    centres = (bt[:, :2] + bt[:, 2:]) / 2
    pred = np.zeros_like(bt)
    conf = np.zeros(len(table), np.float32)
    frames = np.unique(table.frame)
    for start in range(0, len(frames), cfg.batch_size):
        chunk = frames[start:start + cfg.batch_size]
        rows = [np.flatnonzero(table.frame == k) for k in chunk]
        out = predict_at_points(model, [seq.frame(int(k)) for k in chunk], [centres[r] for r in rows],
                                input_size, device, cfg.flip)
        for r, (b, c) in zip(rows, out):
            pred[r], conf[r] = b, c
    fused, score, iou = fuse_boxes(bt, table.score, pred, conf, cfg.recentre, cfg.alpha, cfg.beta,
                                   cfg.no_prior_iou, cfg.min_confidence)
    return PseudoTable.make(table.frame, table.id, xyxy_to_xywh(fused), score, conf, iou)


def _same(old: dict, new: dict) -> bool:
    return ({k: v for k, v in old.items() if k not in _RUN_ONLY}
            == {k: v for k, v in new.items() if k not in _RUN_ONLY})


def refine(cfg: RefineConfig) -> dict[str, Path]:
    """One round of self-training's labels over every sequence with a pseudo-box file
    (module doc). Returns ``{sequence: refined file}``. Resumable: a sequence whose refined
    file is still the one written from the same inputs (its record, :func:`refine_record`,
    and the file's digest sealed into it) is kept; one without a record is redone; a record
    of other inputs, or a kept file changed since, raises :class:`PstrackError`, as does an
    output folder made with another config."""
    from pstrack.data.sequence import find_sequences
    from pstrack.devices import resolve_device
    from pstrack.runs import load_model, run_arch

    for key in ("run", "data", "points", "pseudo", "out"):
        if not getattr(cfg, key):
            raise PstrackError(f"pstrack refine needs --{key}")
    if cfg.batch_size < 1:
        raise PstrackError("batch_size must be at least 1")
    out = Path(cfg.out)
    if out.resolve() == Path(cfg.pseudo).resolve():
        raise PstrackError("--out must differ from --pseudo (the input would be overwritten)", out)
    cfg_file = out / "config.yaml"
    if cfg_file.is_file():
        old = yaml.safe_load(cfg_file.read_text()) or {}
        if not _same(old, config_to_dict(cfg)):
            raise PstrackError("this output folder holds refined boxes made with another config; "
                               "use a new --out (or delete the folder)", cfg_file)
    seqs = [s for s in find_sequences(cfg.data, split=cfg.split) if pseudo_path(cfg.pseudo, s.name).is_file()]
    if not seqs:
        raise PstrackError("no sequence of the dataset has a pseudo-box file here", cfg.pseudo)
    device = resolve_device(cfg.device)
    model, run_cfg = load_model(cfg.run, device)
    if run_arch(run_cfg) != "dense":
        raise PstrackError("refine needs a dense-arch run (the query-based arm has no cell under a point)",
                           Path(cfg.run) / "config.yaml")
    save_config(cfg, cfg_file)
    done = {}
    for seq in seqs:
        path = pseudo_path(out, seq.name)
        record = refine_record(cfg, seq)
        found = read_record(record_path(out, seq.name)) if path.is_file() else None
        if found is not None:
            check_record(made_from(found), record, path, path.name,
                         "use a new --out (or delete the folder)")
        if found is None or not check_output(out, seq.name, found):
            write_record(record_path(out, seq.name), record)    # the record first, sealed after
            table = refine_sequence(cfg, seq, model, tuple(run_cfg["input_size"]), str(device))
            write_pseudo(path, table)
            seal_output(out, seq.name)
            logger.info(f"refine: {seq.name}: {len(table)} boxes, mean confidence "
                        f"{float(np.mean(table.s_seg)) if len(table) else float('nan'):.3f}")
        done[seq.name] = path
    return done


def refine_record(cfg: RefineConfig, seq) -> dict:
    """What the refined boxes of ``seq`` are made from (a record as ``pstrack pseudo``
    writes, :mod:`pstrack.fingerprint`): the settings that shape them and digests of the
    points file, the frames, the pseudo-box file refined and the run's weights."""
    weights = Path(cfg.run) / "model.pt"
    if not weights.is_file():
        weights = Path(cfg.run) / "checkpoint.pt"
    settings = {k: v for k, v in config_to_dict(cfg).items()
                if k not in _RUN_ONLY + ("run", "data", "points", "pseudo", "out")}
    return {"settings": settings,
            "inputs": {f"points file {seq.name}.txt": file_digest(points_path(cfg.points, seq.name)),
                       f"frames of {seq.name}": frames_digest(seq),
                       f"refined pseudo-box file {seq.name}.txt": file_digest(pseudo_path(cfg.pseudo, seq.name)),
                       f"weights {weights.name}": file_digest(weights)}}


def refine_config_from_dict(d: dict) -> RefineConfig:
    """A :class:`RefineConfig` from a dict (unknown keys are an error)."""
    names = {f.name for f in dataclasses.fields(RefineConfig)}
    bad = sorted(set(d) - names)
    if bad:
        raise PstrackError(f"unknown refine setting(s): {', '.join(bad)}")
    return RefineConfig(**d)


