"""Pseudo-labelling a dataset: point labels -> pseudo boxes with quality scores (TFP).

:func:`pseudo_label` ``(cfg: PseudoConfig, progress=True) -> dict[str, Path]`` is what
``pstrack pseudo`` runs.

Reads frames, points and the points folder's drawn boxes (``<points>/drawn/<sequence>.txt``,
:mod:`pstrack.pseudo.drawn_boxes`) only (never a gt file). Writes ``<out>/<sequence>.txt``
(``frame,id,x,y,w,h,score,s_seg,iou_prior``, see :mod:`pstrack.labels.pseudo_boxes`) per sequence,
each atomically, and ``<out>/config.yaml`` (the resolved config). A sequence whose file
exists is not redone, so an interrupted run resumes; ``--workers N`` splits the
sequences across N processes. What TFP decided per sequence from the data (the click
noise it estimated and whether it smoothed the clicks, the scene prior's fit and whether it
was used, whether GrabCut had a background; :func:`tfp_summary`) is reported on the
"pstrack" logger, one line per sequence (the CLI prints it).

Resume and reruns: before a sequence is labelled, ``<out>/fingerprints/<sequence>.json``
records the settings that shape its boxes and digests of its inputs (the sequence's
points file, its frames' list and sizes; :mod:`pstrack.fingerprint`); once its file is
written, the record gets that file's digest too (:func:`seal_output`). A rerun keeps a
sequence whose file and record are there, whose record matches and whose file still has
the digest it was written with; a record that differs (other points, frames or settings)
or a file changed since it was written stops the run naming what changed (``overwrite``
redoes those); a file whose digest never got into its record is redone. ``out`` may not be the points or data folder, and one process at a time
writes it (:func:`pstrack.locks.folder_lock`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import multiprocessing as mp
import os
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pstrack.progress import progress_bar

from pstrack.config import config_to_dict, save_config
from pstrack.data.sequence import find_sequences, open_sequence
from pstrack.errors import PstrackError, warn
from pstrack.fingerprint import (
    check_record,
    file_digest,
    frames_digest,
    read_record,
    write_record,
)
from pstrack.labels.drawn_boxes import drawn_boxes_path, load_sequence_drawn_boxes
from pstrack.labels.points import load_sequence_points, points_path
from pstrack.labels.pseudo_boxes import pseudo_path, write_pseudo
from pstrack.locks import folder_lock, refuse_input_as_output
from pstrack.pseudo.background import (
    NOISE_FACTOR,
    background_model,
    background_noise,
    clicks_on_motion,
    motion_threshold_from_noise,
)
from pstrack.pseudo.drawn_boxes import DrawnBoxTFP
from pstrack.pseudo.segmenters import SEGMENTERS, build_segmenter
from pstrack.pseudo.tfp import TFP, TFPConfig

logger = logging.getLogger("pstrack")

# keys that do not change the output (a resumed run may differ in them); the input
# folders are recorded by content, not by path
_RUN_ONLY = ("workers", "device", "data", "points", "out", "segmenter_threads")
RECORDS = "fingerprints"
OUTPUT = "output"          # a record's digest of the pseudo-box file written from it


@dataclass
class PseudoConfig(TFPConfig):
    """Resolved config of ``pstrack pseudo``: the TFP settings plus inputs and backend.

    Attributes (beyond :class:`~pstrack.pseudo.tfp.TFPConfig`):
        data: dataset root (any layout :func:`~pstrack.data.sequence.find_sequences` reads).
        points: points folder (``<seq>.txt`` per sequence).
        out: output folder.
        segmenter: ``auto`` (default) | ``grabcut`` | ``blazepose`` | ``sam`` | ``sam2`` | ``sam3``;
            ``auto``: per sequence, TFP with ``grabcut`` and with ``blazepose`` (where LiteRT and
            its model file are present; else ``grabcut`` alone), keeping the one whose
            second-pass masks agree better with their own motion prior (:func:`choose_table`).
        checkpoint: weights file for ``sam`` / ``sam2`` / ``sam3``.
        segmenter_weights: the BlazePose model file (``None``: an installed mediapipe's or
            the one ``pstrack fetch-model blazepose`` wrote, :mod:`pstrack.pseudo.model_files`).
        segmenter_threads: CPU threads of the BlazePose backend.
        device: ``auto`` | ``cpu`` | ``cuda``.
        workers: processes (sequences are split across them).
        motion: GrabCut's motion cue from a median background: ``auto`` (when the camera
            looks static), ``on`` (warn when it does not) or ``off``.
        motion_threshold: grey levels (0-255) that count as moving; ``None`` (default; 30
            before): ``motion_noise_factor`` (22) times the background's noise level
            (:func:`~pstrack.pseudo.background.background_model`).
        motion_min_clicks: with ``motion: auto``, the background is used only when at least
            this share of the clicks falls on moving pixels
            (:func:`~pstrack.pseudo.background.clicks_on_motion`; 0: no check).
        background_samples: frames sampled for the median background.
        grabcut_*: :class:`~pstrack.pseudo.segmenters.grabcut.GrabCutSegmenter` settings.
        sam_model_type: SAM v1 ``vit_h`` / ``vit_l`` / ``vit_b`` (default: from the file name).
        sam2_config: sam2 model config name (default: from the file name).
        size_template: a person-size template file (``.npz``,
            :mod:`pstrack.pseudo.size_template`) fitted on pseudo boxes of other footage;
            with it ``size_source`` decides per sequence whether the priors' sizes come from
            the masks or from the template (``None``: the masks).
    """

    data: str = ""
    points: str = ""
    out: str = ""
    segmenter: str = "auto"
    checkpoint: str | None = None
    segmenter_weights: str | None = None
    segmenter_threads: int = 2
    device: str = "auto"
    workers: int = 1
    motion: str = "auto"
    motion_threshold: float | None = None
    motion_noise_factor: float = NOISE_FACTOR
    motion_min_clicks: float = 0.25
    background_samples: int = 30
    grabcut_iterations: int = 3
    grabcut_motion_iterations: int = 0
    grabcut_max_side: int = 160
    grabcut_default_height: float = 0.45
    grabcut_default_aspect: float = 0.4
    grabcut_box_mode: str = "soft"
    grabcut_motion_gate: float = 0.0
    sam_model_type: str | None = None
    sam2_config: str | None = None
    size_template: str | None = None

    def __post_init__(self):
        super().__post_init__()
        problems = []
        if self.motion not in ("auto", "on", "off"):
            problems.append(f"motion must be auto, on or off, not {self.motion!r}")
        if self.segmenter not in SEGMENTERS + ("auto",):
            problems.append(f"segmenter must be auto or one of {', '.join(SEGMENTERS)}, not {self.segmenter!r}")
        if self.segmenter_threads < 1:
            problems.append(f"segmenter_threads must be at least 1, not {self.segmenter_threads!r}")
        if self.workers < 1:
            problems.append(f"workers must be at least 1, not {self.workers!r}")
        for key in ("max_negatives", "size_window", "max_gap", "motion_noise_factor",
                    "denoise_min_px", "denoise_accel_px"):
            if not getattr(self, key) >= 0:                 # NaN too
                problems.append(f"{key} must be >= 0, not {getattr(self, key)!r}")
        for key in ("negative_core", "max_box_fraction", "fail_score", "no_prior_iou"):
            if not 0 <= getattr(self, key) <= 1:
                problems.append(f"{key} must be in [0, 1], not {getattr(self, key)!r}")
        if self.background_samples < 1 or self.grabcut_iterations < 1 or self.grabcut_max_side < 8:
            problems.append("background_samples and grabcut_iterations must be >= 1, grabcut_max_side >= 8")
        if self.motion_threshold is not None and not self.motion_threshold >= 0:
            problems.append(f"motion_threshold must be >= 0 grey levels (or null: from the noise), "
                            f"not {self.motion_threshold!r}")
        if problems:
            raise ValueError("; ".join(problems))


def tfp_config(cfg: PseudoConfig) -> TFPConfig:
    """The TFP part of a :class:`PseudoConfig`."""
    return TFPConfig(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(TFPConfig)})


def candidate_segmenters(cfg: PseudoConfig) -> tuple[str, ...]:
    """The segmenters TFP runs for each sequence: the one the config names, or for
    ``auto`` ``grabcut`` and, where LiteRT and the BlazePose model file are present,
    ``blazepose``."""
    if cfg.segmenter != "auto":
        return (cfg.segmenter,)
    from pstrack.pseudo.model_files import blazepose_available

    return ("grabcut", "blazepose") if blazepose_available(cfg.segmenter_weights) else ("grabcut",)


def make_segmenter(cfg: PseudoConfig, name: str | None = None):
    """The segmenter ``name`` (default: the config's; for ``auto``, whose choice needs whole
    runs, the offline ``grabcut``, so that a caller wanting one segmenter, e.g. a live
    preview, keeps the offline one) with the config's settings (see
    :func:`pstrack.pseudo.segmenters.build_segmenter`)."""
    name = name or candidate_segmenters(cfg)[0]
    if name == "blazepose":
        return build_segmenter("blazepose", cfg.segmenter_weights, threads=cfg.segmenter_threads)
    if name == "grabcut":
        fixed = {} if cfg.motion_threshold is None else {"motion_threshold": cfg.motion_threshold}
        return build_segmenter("grabcut", iterations=cfg.grabcut_iterations,
                               motion_iterations=cfg.grabcut_motion_iterations,
                               max_side=cfg.grabcut_max_side, default_height=cfg.grabcut_default_height,
                               default_aspect=cfg.grabcut_default_aspect, box_mode=cfg.grabcut_box_mode,
                               motion_gate=cfg.grabcut_motion_gate, **fixed)
    options = {}
    if cfg.segmenter == "sam" and cfg.sam_model_type:
        options["model_type"] = cfg.sam_model_type
    if cfg.segmenter == "sam2" and cfg.sam2_config:
        options["config"] = cfg.sam2_config
    return build_segmenter(name, cfg.checkpoint, cfg.device, **options)


def _check(cfg: PseudoConfig) -> None:
    for key in ("data", "points", "out"):
        if not getattr(cfg, key):
            raise PstrackError(f"pstrack pseudo needs --{key}")
    if cfg.motion not in ("auto", "on", "off"):
        raise PstrackError(f"motion must be auto, on or off, not {cfg.motion!r}")
    if cfg.workers < 1:
        raise PstrackError("--workers must be at least 1")


def sequence_record(cfg: PseudoConfig, seq) -> dict:
    """What a sequence's pseudo boxes are made from: the settings that shape them and
    digests of the sequence's points file and frames (see :mod:`pstrack.fingerprint`)."""
    settings = {k: v for k, v in config_to_dict(cfg).items() if k not in _RUN_ONLY}
    run = candidate_segmenters(cfg)
    settings.pop("segmenter_weights", None)
    if cfg.segmenter == "auto":
        settings["segmenters_run"] = list(run)
    if "blazepose" in run:
        from pstrack.pseudo.model_files import require_blazepose

        settings["segmenter_weights"] = file_digest(require_blazepose(cfg.segmenter_weights))
    if cfg.checkpoint:
        ck = Path(cfg.checkpoint)
        settings["checkpoint"] = [ck.name, ck.stat().st_size if ck.is_file() else None]
    if cfg.size_template:
        settings["size_template"] = file_digest(cfg.size_template)
    else:
        # without a template the size settings change nothing: keep the records of runs
        # made before they existed valid
        settings.pop("size_template", None)
        settings.pop("size_source", None)
    inputs = {f"points file {seq.name}.txt": file_digest(points_path(cfg.points, seq.name)),
              f"frames of {seq.name}": frames_digest(seq)}
    if drawn_boxes_path(cfg.points, seq.name).is_file():
        inputs[f"drawn boxes {seq.name}.txt"] = file_digest(drawn_boxes_path(cfg.points, seq.name))
    return {"settings": settings, "inputs": inputs}


def record_path(out: str | Path, name: str) -> Path:
    """Where the fingerprint record of sequence ``name`` lives in a pseudo-box folder."""
    return Path(out) / RECORDS / f"{name}.json"


def seal_output(out: str | Path, name: str) -> None:
    """Add the digest of sequence ``name``'s pseudo-box file to its record (after the file
    is written), so that a resume can tell the kept file is the one written here. Without
    a record (a call outside :func:`pseudo_label`) nothing is added."""
    rec = read_record(record_path(out, name))
    if rec is not None:
        rec[OUTPUT] = file_digest(pseudo_path(out, name))
        write_record(record_path(out, name), rec)


def check_output(out: str | Path, name: str, found: dict) -> bool:
    """Whether the pseudo-box file of ``name`` in ``out`` is the one its record ``found``
    was sealed with (:func:`seal_output`): ``False`` for an unsealed record (a run stopped
    between writing the file and its digest, or a folder of an older pstrack: the sequence
    is redone); a sealed one whose file changed since raises :class:`PstrackError`."""
    sealed = found.get(OUTPUT)
    if sealed is None:
        return False
    file = pseudo_path(out, name)
    if file_digest(file) != sealed:
        raise PstrackError(f"{file.name} was changed after pstrack pseudo wrote it (its content no "
                           f"longer matches the digest in {RECORDS}/{name}.json); rerun with "
                           "--overwrite to make it again, or write to a new --out", file)
    return True


def made_from(record: dict) -> dict:
    """A record without its output digest: what the output was made from."""
    return {k: v for k, v in record.items() if k != OUTPUT}


def process_sequence(cfg: PseudoConfig, seq, segmenter=None, progress=None) -> Path:
    """Pseudo boxes of one :class:`~pstrack.data.sequence.Sequence`, written atomically to
    ``<out>/<name>.txt``; returns that path. ``segmenter``: a segmenter, or ``{name:
    segmenter}`` of :func:`candidate_segmenters` (default: made from the config); with
    several, TFP runs with each and :func:`choose_table` keeps one."""
    points = load_sequence_points(cfg.points, seq)
    segs = segmenter if isinstance(segmenter, dict) else (
        {cfg.segmenter: segmenter} if segmenter is not None
        else {n: make_segmenter(cfg, n) for n in candidate_segmenters(cfg)})
    runs = {name: run_tfp(cfg, seq, points, seg, progress) for name, seg in segs.items()}
    name, why = choose_table({n: r[0] for n, r in runs.items()})
    table, tfp, bg, on_motion = runs[name]
    path = write_pseudo(pseudo_path(cfg.out, seq.name), table)
    seal_output(cfg.out, seq.name)
    summary = tfp_summary(tfp, bg, on_motion)
    summary.update(motion_summary(tfp))
    summary.update(segmenter=name, segmenter_why=why)
    logger.info(f"pseudo {seq.name}: " + summary_line(summary))
    return path


def segmenter_line(cfg: PseudoConfig) -> str:
    """One line saying which segmenter(s) TFP uses and how to change that."""
    run = candidate_segmenters(cfg)
    if cfg.segmenter != "auto":
        return f"pseudo: segmenter {run[0]}"
    if len(run) == 1:
        return ("pseudo: segmenter grabcut (the pretrained blazepose needs LiteRT and its model file: "
                "pip install 'pstrack[pretrained]'; pstrack fetch-model blazepose)")
    return ("pseudo: segmenters grabcut and blazepose, per sequence the one whose masks agree better "
            "with their motion prior (--segmenter grabcut: the offline one only)")


def choose_table(tables: dict) -> tuple[str, str]:
    """Which of several TFP runs of one sequence to keep (no gt): the one whose second-pass
    masks agree best with their own per-track smoothed prior, the mean ``iou_prior`` of its
    rows (masks that follow the person from frame to frame agree with it; masks that jump
    between a person, a part of one and a group do not); within 0.005, the later candidate.

    Args:
        tables: ``{segmenter name: PseudoTable}`` in candidate order.

    Returns:
        ``(name, why)``: the chosen name and a line giving each candidate's agreement.
    """
    names = list(tables)
    if len(names) == 1:
        return names[0], "the only candidate"
    agree = {n: float(np.mean(t.iou_prior)) if len(t) else 0.0 for n, t in tables.items()}
    best = names[0]
    for n in names[1:]:
        if agree[n] >= agree[best] - 0.005:
            best = n
    return best, "agreement with the motion prior " + ", ".join(f"{n} {a:.3f}" for n, a in agree.items())


def run_tfp(cfg: PseudoConfig, seq, points, seg, progress=None):
    """One TFP run of a sequence with segmenter ``seg`` (GrabCut gets the background of the
    labelled frames when the config and the camera allow, and the motion threshold derived
    from its noise, :func:`~pstrack.pseudo.background.background_model`; kept in
    ``tfp.background``). Returns ``(table, tfp, background or None, share of clicks on motion)``."""
    bg, on_motion, model = None, float("nan"), None
    if hasattr(seg, "set_background"):
        threshold = None
        if cfg.motion != "off":
            # only the frames being labelled: never frames the user holds out (e.g. to score)
            model = background_model(seq, cfg.background_samples, cfg.motion_threshold,
                                     frames=np.unique(points.frame), noise_factor=cfg.motion_noise_factor)
            bg, threshold = (model.image if model.static else None), model.threshold
            if bg is None and cfg.motion == "on":
                warn(f"{seq.name}: the camera does not look static; GrabCut runs without motion cue")
            bg, on_motion = gate_background(cfg, seq.frame, points, bg, threshold)
        seg.set_background(bg, threshold)
    drawn = load_sequence_drawn_boxes(cfg.points, seq) if cfg.points else None
    tfp = (TFP(seg, tfp_config(cfg), load_template(cfg)) if drawn is None   # drawn boxes: <points>/drawn/
           else DrawnBoxTFP(seg, tfp_config(cfg), load_template(cfg), drawn=drawn))
    tfp.background = model
    table = tfp.run(seq.frame, points, seq.width, seq.height, progress)
    return table, tfp, bg, on_motion


def motion_summary(tfp: TFP) -> dict:
    """What a :func:`run_tfp` run took as moving (plain types; empty without a background
    model): the threshold and the background's noise level (grey levels), and whether the
    threshold was derived from the noise."""
    model = getattr(tfp, "background", None)
    if model is None:
        return {}
    return {"motion_threshold": round(model.threshold, 2), "motion_derived": bool(model.derived),
            "motion_factor": round(model.threshold / model.noise, 3) if model.derived and model.noise > 0 else None,
            "background_noise": None if not np.isfinite(model.noise) else round(model.noise, 3),
            "background_moving": None if not np.isfinite(model.moving) else round(model.moving, 3)}


def load_template(cfg: PseudoConfig):
    """The config's size template (:class:`~pstrack.pseudo.size_template.SizeTemplate`) or
    ``None``; a file that is not one stops with :class:`PstrackError` naming it."""
    if not cfg.size_template:
        return None
    from pstrack.pseudo.size_template import load_size_template

    try:
        return load_size_template(cfg.size_template)
    except ValueError as e:
        raise PstrackError(str(e), cfg.size_template) from None


def gate_background(cfg: PseudoConfig, frame, points, bg, threshold: float | None = None):
    """``(background or None, share of clicks on motion)``: with ``motion: auto`` a
    background on which fewer than ``motion_min_clicks`` of the clicks move is dropped
    (it still holds the people; see :func:`~pstrack.pseudo.background.clicks_on_motion`).
    ``threshold``: grey levels that count as moving (default: the config's, else derived from
    the noise of the clicked frames against ``bg``, :func:`~pstrack.pseudo.background.background_noise`)."""
    if bg is None:
        return None, float("nan")
    if threshold is None:
        threshold = cfg.motion_threshold
    if threshold is None:
        frames = np.unique(points.frame)
        pick = frames[np.unique(np.linspace(0, len(frames) - 1, min(10, len(frames))).round().astype(int))]
        threshold = motion_threshold_from_noise(background_noise([frame(int(k)) for k in pick], bg),
                                                cfg.motion_noise_factor)
    share = clicks_on_motion(frame, bg, points, threshold)
    if cfg.motion == "auto" and cfg.motion_min_clicks > 0 and not share >= cfg.motion_min_clicks:
        return None, share
    return bg, share


def summary_line(summary: dict) -> str:
    """One line of a :func:`tfp_summary` for the log."""
    sp = summary["scene_prior"]
    scene = ("off" if sp is None else
             f"{'used' if summary['scene_prior_used'] else 'not used'} (h = {sp['intercept']:.1f} + "
             f"{sp['slope']:.3f} row px, spread {sp['sigma']:.3f}, explains {sp['explained']:.2f}"
             + (f"; {sp['reason']}" if sp["reason"] else "") + ")")
    noise = summary["click_noise_px"]
    seg = (f"segmenter {summary['segmenter']} ({summary['segmenter_why']}); "
           if summary.get("segmenter") else "")
    hm = summary.get("height_model")
    if hm:
        seg += (f"person height {hm['intercept']:.1f} + {hm['slope']:.3f} row px "
                f"(from {hm['n']} clicks, spread {hm['sigma']:.3f}); ")
    return seg + (f"clicks every {summary['click_spacing']} frame(s), noise "
            f"{'not estimated' if noise is None else f'{noise:.1f} px'}, smoothed: {summary['clicks_smoothed']}; "
            f"background: {summary['background']}"
            + (f" ({summary['clicks_on_motion']:.2f} of the clicks on motion)"
               if summary.get("clicks_on_motion") is not None else "")
            + (f"; moving: over {summary['motion_threshold']:.1f} grey levels"
               + ((f" (the background's noise {summary['background_noise']:.2f} x "
                   f"{summary['motion_factor']:g})" if summary.get("motion_factor") is not None
                   else f" (the background's noise {summary['background_noise']:.2f}: at least 1)")
                  if summary.get("motion_derived") and summary.get("background_noise") is not None
                  else " (fixed)")
               if summary.get("motion_threshold") is not None else "")
            + "".join(f"; {label} {_scale_text(summary['scales'][key], unit)}"
                      for key, label, unit in (("tau_dist", "negatives within", "px"),
                                               ("min_box_area", "least mask box", "px^2"))
                      if summary.get("scales") and key in summary["scales"])
            + f"; scene prior {scene}"
            + (f"; box sizes from the {summary['size_source']}" if summary.get("size_source") else ""))


def _scale_text(scale, unit: str) -> str:
    """``("fixed", v)`` or ``(rule, {"median", "min", "max"})`` of :attr:`TFP.scales` as text."""
    how, v = scale
    if how == "fixed":
        return f"{v:g} {unit} (fixed)"
    if v is None:
        return how
    return f"{how} (median {v['median']:g}, {v['min']:g}-{v['max']:g} {unit})"


def tfp_summary(tfp: TFP, background=None, clicks_on_motion_share: float = float("nan")) -> dict:
    """What a :class:`~pstrack.pseudo.tfp.TFP` run decided from the data (plain types)."""
    def num(v):
        v = float(v)
        return None if math.isnan(v) else round(v, 4)

    return {"click_spacing": int(getattr(tfp, "click_spacing", 1)), "click_noise_px": num(tfp.click_noise),
            "clicks_smoothed": bool(tfp.denoised), "background": background is not None,
            "clicks_on_motion": num(clicks_on_motion_share),
            "scene_prior_used": bool(tfp.scene_used),
            "scene_prior": tfp.scene.to_dict() if tfp.scene is not None else None,
            "size_source": (getattr(tfp, "size_source_used", "mask")
                            if getattr(tfp, "size_template", None) is not None else None),
            "scales": getattr(tfp, "scales", None) or None,
            "height_model": (tfp.segmenter.height_model.to_dict()
                             if getattr(tfp.segmenter, "height_model", None) is not None else None)}


def _init_worker(parent: int) -> None:
    """In each worker: end with the parent (Linux: the kernel sends SIGTERM when the parent
    dies, SIGKILL included), and let SIGTERM unwind (temporary files are removed)."""
    signal.signal(signal.SIGTERM, _exit_on_signal)
    signal.signal(signal.SIGINT, signal.SIG_IGN)       # the parent handles Ctrl-C
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)    # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:                         # the parent died before prctl
        os._exit(1)


def _exit_on_signal(signum, frame):
    raise SystemExit(128 + signum)


def _worker(cfg_dict: dict, seq_path: str) -> str:
    cfg = PseudoConfig(**cfg_dict)
    seq = open_sequence(seq_path)
    process_sequence(cfg, seq)
    return seq.name


def pseudo_label(cfg: PseudoConfig, progress: bool = True, overwrite: bool = False,
                 select=None) -> dict[str, Path]:
    """Run TFP over every sequence of ``cfg.data`` that has a points file (``select``, if
    given, picks some of them: a function of that list returning a sub-list, e.g. one shard,
    :mod:`pstrack.pseudo.shards`).

    Returns ``{sequence name: pseudo-box file}`` for all sequences done (now or by an
    earlier run from the same settings and inputs). Raises :class:`PstrackError` when
    ``cfg.out`` holds pseudo boxes made from other settings or inputs (``overwrite``:
    redo those instead; matching ones are kept, they would come out the same), when it is the points or data folder, when another process
    writes it, or when no sequence has points.
    """
    _check(cfg)
    logger.info(segmenter_line(cfg))
    out = Path(cfg.out)
    refuse_input_as_output(out, {"points": cfg.points, "data": cfg.data})
    seqs = find_sequences(cfg.data)
    with_points = [s for s in seqs if points_path(cfg.points, s.name).is_file()]
    have = {s.name for s in with_points}
    for s in seqs:
        if s.name not in have:
            warn(f"{s.name}: no points file in {cfg.points}; sequence skipped")
    if not with_points:
        raise PstrackError("no sequence of the dataset has a points file here", cfg.points)
    if select is not None:
        with_points = select(with_points)
    with folder_lock(out):
        records = {s.name: sequence_record(cfg, s) for s in with_points}
        done, todo = {}, []
        for s in with_points:
            file = pseudo_path(out, s.name)
            found = read_record(record_path(out, s.name)) if file.is_file() else None
            if not file.is_file() or (overwrite and made_from(found or {}) != records[s.name]):
                todo.append(s)
                continue
            if found is None:
                raise PstrackError(f"{file.name} is already here but was not made by pstrack pseudo "
                                   f"(no {RECORDS}/{s.name}.json); rerun with --overwrite, or write "
                                   "to a new --out", file)
            check_record(made_from(found), records[s.name], file, f"{file.name}")
            try:
                kept = check_output(out, s.name, found)
            except PstrackError:
                if not overwrite:
                    raise
                kept = False
            if kept:
                done[s.name] = file
            else:
                todo.append(s)
        points = {s.name: load_sequence_points(cfg.points, s) for s in todo}    # bad input: before any write
        save_config(cfg, out / "config.yaml")
        for s in todo:                        # the record first: a file is never without its record
            pseudo_path(out, s.name).unlink(missing_ok=True)
            write_record(record_path(out, s.name), records[s.name])
        _label(cfg, todo, done, progress, sum(len(p) for p in points.values()))
    return dict(sorted(done.items()))


def _label(cfg: PseudoConfig, todo: list, done: dict, progress: bool, n_points: int) -> None:
    out = Path(cfg.out)
    if cfg.workers == 1 or len(todo) <= 1:
        passes = (2 + int(cfg.resegment)) if (cfg.mode == "offline" and cfg.prior) else 1
        names = candidate_segmenters(cfg)
        total = n_points * passes * len(names)
        seg = {n: make_segmenter(cfg, n) for n in names} if todo else None
        with progress_bar(total=total, unit="obj", disable=not progress, desc="pseudo") as bar:
            for s in todo:
                bar.set_postfix_str(s.name)
                done[s.name] = process_sequence(cfg, s, seg, bar.update)
        return
    cfg_dict = dataclasses.asdict(cfg)
    pool = mp.get_context("spawn").Pool(min(cfg.workers, len(todo)), initializer=_init_worker,
                                        initargs=(os.getpid(),), maxtasksperchild=1)
    try:
        with progress_bar(total=len(todo), unit="seq", disable=not progress, desc="pseudo") as bar:
            jobs = [(cfg_dict, str(s.path)) for s in todo]
            for name in pool.imap_unordered(_star_worker, jobs):
                done[name] = pseudo_path(out, name)
                bar.update(1)
        pool.close()
    except BaseException:
        pool.terminate()                      # Ctrl-C, SIGTERM or a failed sequence: stop them all
        raise
    finally:
        pool.join()


def _star_worker(job: tuple) -> str:
    return _worker(*job)
