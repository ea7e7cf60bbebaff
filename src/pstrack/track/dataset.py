"""Tracking with a trained run: the run's detector and association method over a dataset.

:func:`track_dataset` loads a run folder (:func:`pstrack.runs.load_model`), builds the
detector (:func:`run_detector`) and, per sequence, the association method the run's arch
calls for (:func:`run_association`: BYTE, or SORT / OC-SORT with ``associator``, for a
dense run; the ID decoder for ``arch:
motip``, the LM's constrained decoding for ``arch: armot``), and runs the one loop
(:func:`~pstrack.track.sequence.track_sequence`).
"""

from __future__ import annotations

import inspect
from pathlib import Path

from pstrack.progress import progress_bar

from pstrack.data.sequence import find_sequences
from pstrack.devices import amp_dtype, inference_bf16, resolve_device
from pstrack.errors import PstrackError
from pstrack.model.armot.inference import ArmotInference
from pstrack.model.decode import DEFAULT_NMS_IOU
from pstrack.model.inference import DenseInference, MotipInference
from pstrack.runs import load_model, run_arch
from pstrack.track.armot_tracker import ArmotTracker
from pstrack.track.base import Tracker
from pstrack.track.byte import ByteTracker
from pstrack.track.motip_tracker import MotipTracker
from pstrack.track.roboflow import OcSortTracker, SortTracker, import_trackers
from pstrack.track.sequence import TrackResult, track_sequence
from pstrack.viz.tracks import render_tracks

# MOTIP inference settings a caller may override (MotipTracker arguments; paper appendix A:
# 0.3 / 0.6 / 0.2 / 30 frames)
MOTIP_THRESHOLDS = ("det_thresh", "newborn_thresh", "id_thresh", "miss_tolerance")

# BYTE's score thresholds for the dense detector. ByteTrack's own (0.5 high, 0.6 new track)
# suit YOLOX scores; a CenterNet-style heat-map peaks lower on unseen frames (on PETS09-S2L1
# frames 398-795 only 41 % of true boxes scored >= 0.5, 58 % >= 0.4), so, as FairMOT does,
# detections >= 0.4 go to the first pass and >= 0.5 may start a track.
DETECTOR_BYTE_DEFAULTS = {"high_score_threshold": 0.4, "new_track_threshold": 0.5}


# SORT's and OC-SORT's score cut for the dense detector: BYTE's first-pass and new-track
# thresholds above, so the three associators start from one operating point of the heat-map
# (the package defaults, SORT 0.25 / 0.25 and OC-SORT 0.6, were set for YOLOX-style scores);
# a run's own values are chosen on validation frames (pstrack.eval.validation.association_grid)
DETECTOR_SORT_DEFAULTS = {"score_threshold": 0.4, "new_track_threshold": 0.5}
DETECTOR_OCSORT_DEFAULTS = {"score_threshold": 0.4}

# --associator NAME -> (class, the dense detector's defaults); all sit behind Tracker
ASSOCIATORS = {"byte": (ByteTracker, DETECTOR_BYTE_DEFAULTS),
               "sort": (SortTracker, DETECTOR_SORT_DEFAULTS),
               "ocsort": (OcSortTracker, DETECTOR_OCSORT_DEFAULTS)}


def association_parameters(name: str) -> tuple[str, ...]:
    """The parameters association method ``name`` accepts (its constructor's arguments
    but ``frame_rate``, which comes from the sequence)."""
    if name not in ASSOCIATORS:
        raise PstrackError(f"unknown association method {name!r} (known: {', '.join(ASSOCIATORS)})")
    sig = inspect.signature(ASSOCIATORS[name][0].__init__)
    return tuple(p for p in sig.parameters if p not in ("self", "frame_rate", "kalman"))


def check_association(name: str, params: dict | None = None) -> None:
    """Raise the :class:`PstrackError` :func:`make_association` would for an unknown name,
    an unknown parameter or a missing optional package, without building a tracker."""
    known = association_parameters(name)
    unknown = sorted(set(params or {}) - set(known))
    if unknown:
        raise PstrackError(f"{name}: unknown association parameter(s) {', '.join(unknown)} "
                           f"(known: {', '.join(known)})")
    if name in ("sort", "ocsort"):
        import_trackers()


def make_association(name: str = "byte", frame_rate: float = 30.0, **params) -> Tracker:
    """An association method by name (``byte``: :class:`~pstrack.track.byte.ByteTracker`;
    ``sort`` / ``ocsort``: :class:`~pstrack.track.roboflow.SortTracker` /
    :class:`~pstrack.track.roboflow.OcSortTracker`, from the optional ``trackers`` package)
    with its parameters over the dense detector's defaults (:data:`DETECTOR_BYTE_DEFAULTS`,
    :data:`DETECTOR_SORT_DEFAULTS`, :data:`DETECTOR_OCSORT_DEFAULTS`); an unknown name or
    parameter raises :class:`PstrackError`."""
    check_association(name, params)
    cls, defaults = ASSOCIATORS[name]
    return cls(frame_rate=frame_rate, **{**defaults, **params})


def run_detector(model, run_cfg: dict, device: str = "cpu", batch_size: int = 8, precision: str = "auto",
                 flip_test: bool = False, nms_iou: float = DEFAULT_NMS_IOU, embeddings: bool = True):
    """The detector of a loaded run (:func:`pstrack.runs.load_model`) for tracking:
    :class:`~pstrack.model.inference.MotipInference` for ``arch: motip`` and
    :class:`~pstrack.model.armot.inference.ArmotInference` for ``armot`` (AMP on CUDA),
    else :class:`~pstrack.model.inference.DenseInference` (traced on the CPU; ``precision``
    ``auto``: its bf16 copy on a CPU with bf16 units, float32 elsewhere; ``bf16`` / ``fp32``
    force one, :func:`~pstrack.devices.inference_bf16` — bf16 scores differ from float32's
    by ~0.002; ``flip_test``: each frame's dense outputs fused with its mirror image's, twice
    the network time — opt-in, dense runs only; ``nms_iou``: a greedy box NMS at that IoU
    after decoding, 0: none; ``embeddings`` False: the dense detector skips its embedding
    head, the detections carry none)."""
    input_size = tuple(run_cfg["input_size"])
    if flip_test and run_arch(run_cfg) != "dense":
        raise PstrackError("--flip-test is for dense-detector runs (a MOTIP or AR-MOT run decodes queries)")
    if nms_iou and run_arch(run_cfg) != "dense":
        raise PstrackError("--nms-iou is for dense-detector runs (a MOTIP or AR-MOT run decodes queries)")
    if run_arch(run_cfg) in ("motip", "armot"):
        if precision == "bf16":
            raise PstrackError("--precision bf16 is for dense-detector runs (MOTIP and AR-MOT runs use AMP on CUDA)")
        autocast = amp_dtype("auto", device) if str(device).startswith("cuda") else None
        wrapper = ArmotInference if run_arch(run_cfg) == "armot" else MotipInference
        return wrapper(model, input_size, device, autocast)
    return DenseInference(model, input_size, device, batch_size=batch_size,
                          bf16=inference_bf16(precision, device), flip_test=flip_test,
                          nms_iou=nms_iou, embeddings=embeddings)


def uses_appearance(associator: str, association_params: dict | None, use_embeddings: bool) -> bool:
    """Whether a dense run's association reads the detections' embeddings: BYTE with
    ``use_embeddings`` or an ``embedding_weight`` > 0 (SORT and OC-SORT never do)."""
    weight = float((association_params or {}).get("embedding_weight", 0.0))
    return associator == "byte" and (use_embeddings or weight > 0.0)


def run_association(model, run_cfg: dict, frame_rate: float, association_params: dict | None = None,
                    use_embeddings: bool = False, motip_thresholds: dict | None = None,
                    associator: str = "byte") -> Tracker:
    """A fresh association method for one sequence of a loaded run: BYTE at ``frame_rate``
    with ``association_params`` (``use_embeddings``: appearance weight 0.5 unless given) for
    a dense run (or ``associator`` ``sort`` / ``ocsort``, :func:`make_association`, with
    ``association_params`` theirs); the ID decoder (:class:`~pstrack.track.motip_tracker.MotipTracker`), or for
    ``arch: armot`` the LM's decoding (:class:`~pstrack.track.armot_tracker.ArmotTracker`), with
    ``motip_thresholds`` (keys :data:`MOTIP_THRESHOLDS`; ``None`` values and missing keys
    take the run's config) for a MOTIP run. Options that do not apply to the run's arch
    raise :class:`PstrackError`."""
    thresholds = {k: v for k, v in (motip_thresholds or {}).items() if v is not None}
    unknown = sorted(set(thresholds) - set(MOTIP_THRESHOLDS))
    if unknown:
        raise PstrackError(f"unknown MOTIP thresholds: {', '.join(unknown)} "
                           f"(known: {', '.join(MOTIP_THRESHOLDS)})")
    if run_arch(run_cfg) in ("motip", "armot"):
        if associator != "byte":
            raise PstrackError(f"--associator {associator}: a MOTIP or AR-MOT run links objects with its "
                               "own ID decoder (or LM); the associator is for dense-detector runs")
        if use_embeddings or association_params:
            raise PstrackError("a MOTIP or AR-MOT run identifies objects with its ID decoder (or LM): "
                               "BYTE association options (embeddings, association parameters) do not apply")
        tracker = ArmotTracker if run_arch(run_cfg) == "armot" else MotipTracker
        return tracker(model, **thresholds)
    if thresholds:
        raise PstrackError(f"{', '.join(sorted(thresholds))}: MOTIP settings, but the run is a "
                           "dense-detector run (its association is BYTE)")
    params = dict(association_params or {})
    if use_embeddings:
        if associator != "byte":
            raise PstrackError(f"--embeddings: appearance is fused by BYTE only, not by {associator}")
        params.setdefault("embedding_weight", 0.5)
    return make_association(associator, frame_rate, **params)


def track_dataset(run_dir: str | Path, data: str | Path, out: str | Path, device: str = "auto",
                  split: str | None = None, frames: tuple[int, int] | None = None,
                  render: bool = False, association_params: dict | None = None,
                  use_embeddings: bool = False, batch_size: int = 8, progress: bool = True,
                  motip_thresholds: dict | None = None, sequences=None, weights: str | Path | None = None,
                  keep_detections: bool = False, precision: str = "auto",
                  associator: str = "byte", fill_gaps: int = 0, smooth_seconds: float = 0.0,
                  flip_test: bool = False, nms_iou: float = DEFAULT_NMS_IOU) -> dict[str, TrackResult]:
    """Track every sequence of ``data`` (a dataset root, a video file or an image folder),
    or the given ``sequences`` (:class:`~pstrack.data.sequence.Sequence` objects), with the
    model in ``run_dir``; write ``<out>/<seq>.txt`` (MOT tracker format) and, with
    ``render``, ``<out>/<seq>.mp4``. Returns the results by sequence name.

    Dense runs link detections with BYTE (``association_params``, ``use_embeddings``), or
    with ``associator`` ``sort`` / ``ocsort`` (:func:`make_association`; ``association_params``
    are then theirs);
    MOTIP runs (``arch: motip``) with their ID decoder and AR-MOT runs (``arch: armot``)
    with constrained decoding (:class:`~pstrack.track.armot_tracker.ArmotTracker`),
    ``motip_thresholds`` as in :func:`run_association` (one frame at a time). ``weights``: a
    state dict in place of the run's ``model.pt`` (e.g. the checkpoint chosen on validation
    frames); ``keep_detections`` keeps each frame's detections in ``TrackResult.detections``
    (with embeddings only where the association uses them, :func:`uses_appearance`: the
    dense detector runs its embedding head only then);
    ``precision`` (``auto``, ``bf16``, ``fp32``): the dense detector's arithmetic, ``flip_test``:
    its outputs fused with the mirror image's, ``nms_iou``: box NMS after decoding
    (:func:`run_detector`);
    ``fill_gaps``: fill gaps of at most that many frames inside each track by linear
    interpolation (:meth:`TrackResult.with_gaps_filled`, offline; 0: none);
    ``smooth_seconds``: then smooth each track's boxes over time, a Gaussian of that standard
    deviation in seconds (:meth:`TrackResult.with_boxes_smoothed`, offline; 0: none)."""
    device = resolve_device(device)
    model, cfg = load_model(run_dir, device=device, weights=weights)
    motip = run_arch(cfg) in ("motip", "armot")
    if motip and (association_params or use_embeddings):
        raise PstrackError("a MOTIP run identifies objects with its ID decoder: BYTE association "
                           "options (--embeddings, association parameters) do not apply", run_dir)
    if not motip:
        check_association(associator, association_params)   # a bad name, parameter or extra: now
    detector = run_detector(model, cfg, device, batch_size, precision=precision, flip_test=flip_test,
                            nms_iou=nms_iou, embeddings=uses_appearance(associator, association_params,
                                                                        use_embeddings))
    out = Path(out)
    results = {}
    seqs = list(sequences) if sequences is not None else find_sequences(data, split=split)
    for seq in progress_bar(seqs, desc="track", unit="seq", disable=not progress or len(seqs) < 2):
        tracker = run_association(model, cfg, seq.fps, association_params, use_embeddings, motip_thresholds,
                                  associator)
        res = track_sequence(detector, tracker, seq, frames, batch_size=1 if motip else batch_size,
                             keep_detections=keep_detections).with_gaps_filled(fill_gaps)
        res = res.with_boxes_smoothed(smooth_seconds * seq.fps)
        res.write(out / f"{seq.name}.txt")
        if render:
            render_tracks(seq, res, out / f"{seq.name}.mp4", frames=frames)
        results[seq.name] = res
    return results
