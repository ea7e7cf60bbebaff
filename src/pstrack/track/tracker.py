"""Model + association -> tracks: run a trained detector over a sequence and link its
detections with an association method (BYTE by default).

Python: :func:`track_sequence` (one sequence) and :func:`track_dataset` (a root, a video,
or an image folder). Output boxes are top-left xywh pixels of the original frames, in the
MOT tracker format ``frame,id,x,y,w,h,score,-1,-1,-1``.

A run of the query-based arm (``arch: motip``) identifies objects with its own ID decoder
instead of BYTE: :func:`track_run_sequence` picks the way a run's config says
(:func:`pstrack.track.motip_tracker.track_sequence_motip` for MOTIP, with the inference
thresholds of :data:`MOTIP_THRESHOLDS`, defaulting to the run's config).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pstrack.boxes import xyxy_to_xywh
from pstrack.data.motio import write_mot
from pstrack.devices import resolve_device
from pstrack.errors import PstrackError

# MOTIP inference settings a caller may override (MotipTracker arguments; paper appendix A:
# 0.3 / 0.6 / 0.2 / 30 frames)
MOTIP_THRESHOLDS = ("det_thresh", "newborn_thresh", "id_thresh", "miss_tolerance")


@dataclass
class TrackResult:
    """Tracks of one sequence plus timings.

    Attributes:
        frame, ids, scores: ``(N,)`` arrays, one row per track box.
        xyxy: ``(N, 4)`` float32 boxes, pixels of the original frame.
        detector_seconds / association_seconds: wall time of each stage.
        frames: number of frames processed.
    """

    frame: np.ndarray
    ids: np.ndarray
    xyxy: np.ndarray
    scores: np.ndarray
    detector_seconds: float = 0.0
    association_seconds: float = 0.0
    frames: int = 0
    detections: dict = field(default_factory=dict, repr=False)

    @property
    def detector_fps(self) -> float:
        return self.frames / max(self.detector_seconds, 1e-9)

    @property
    def association_fps(self) -> float:
        return self.frames / max(self.association_seconds, 1e-9)

    @property
    def fps(self) -> float:
        """End-to-end frames per second (detector + association, frame decoding excluded)."""
        return self.frames / max(self.detector_seconds + self.association_seconds, 1e-9)

    def write(self, path: str | Path) -> Path:
        """Write the MOT tracker file (top-left xywh pixels)."""
        return write_mot(path, self.frame, self.ids, xyxy_to_xywh(self.xyxy), self.scores)


class _DenseMaps(torch.nn.Module):
    """The detector's dense part as a module returning a tuple (traceable)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, images):
        out = self.model.forward_dense(images)
        return out["heatmap"], out["ltrb"], out["embedding"]


class OptimizedDetector:
    """A dense detector in eval mode with its dense part traced and optimised for CPU
    inference (TorchScript freezing: oneDNN fuses convolution, batch-norm and ReLU); about
    1.35x the frames per second of eager mode here, outputs equal to float rounding
    (tested). Called like the model: images ``(B, 3, H, W)`` in [0, 1] -> detections."""

    def __init__(self, model, input_size: tuple[int, int], batch_size: int = 8):
        import warnings

        self.model = model.eval()
        example = torch.zeros(batch_size, 3, *input_size)
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")
            traced = torch.jit.trace(_DenseMaps(self.model), example)
            self.maps = torch.jit.optimize_for_inference(traced)

    def eval(self):
        return self

    def __call__(self, images: torch.Tensor) -> list[dict]:
        heatmap, ltrb, embedding = self.maps(images)
        out = {"heatmap": heatmap, "ltrb": ltrb, "embedding": embedding}
        return self.model.decode(out, tuple(images.shape[-2:]))


def inference_detector(model, input_size: tuple[int, int], device: str = "cpu", optimize: bool = True,
                       batch_size: int = 8):
    """What the tracker calls for detections: on the CPU, with ``optimize``, an
    :class:`OptimizedDetector` of a dense model; otherwise the model itself (eval mode)."""
    model.eval()
    if optimize and device == "cpu" and hasattr(model, "forward_dense"):
        try:
            return OptimizedDetector(model, input_size, batch_size)
        except Exception as exc:          # tracing is an optimisation: fall back to eager
            from pstrack.errors import warn

            warn(f"could not optimise the detector for CPU inference ({exc}); using eager mode")
    return model


# BYTE's score thresholds for the dense detector. ByteTrack's own (0.5 high, 0.6 new track)
# suit YOLOX scores; a CenterNet-style heat-map peaks lower on unseen frames (on PETS09-S2L1
# frames 398-795 only 41 % of true boxes scored >= 0.5, 58 % >= 0.4), so, as FairMOT does,
# detections >= 0.4 go to the first pass and >= 0.5 may start a track.
DETECTOR_BYTE_DEFAULTS = {"high_score_threshold": 0.4, "new_track_threshold": 0.5}


def make_association(name: str = "byte", frame_rate: float = 30.0, **params):
    """An association method by name (``byte``), with its parameters; BYTE's score
    thresholds default to :data:`DETECTOR_BYTE_DEFAULTS`."""
    if name == "byte":
        from pstrack.track.byte import ByteTracker

        return ByteTracker(frame_rate=frame_rate, **{**DETECTOR_BYTE_DEFAULTS, **params})
    raise ValueError(f"unknown association method {name!r} (known: byte)")


@torch.no_grad()
def detect_frames(model, frames: list[np.ndarray], input_size: tuple[int, int], device: str = "cpu",
                  bf16: bool = False) -> list[dict]:
    """Run the detector on RGB uint8 frames; boxes come back as xyxy pixels of each frame.

    Returns per frame ``{'boxes' (N,4) float32, 'scores' (N,), 'embeddings' (N,D)}``.
    """
    from pstrack.data.clips import boxes_to_frame, prepare_image

    tensors, metas = [], []
    for rgb in frames:
        t, scale, pad = prepare_image(rgb, input_size)
        tensors.append(t)
        metas.append((scale, pad))
    batch = torch.stack(tensors).to(device)
    use_bf16 = bf16 and device == "cpu"
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=use_bf16):
        outputs = model(batch)
    result = []
    for out, (scale, pad), rgb in zip(outputs, metas, frames):
        boxes = boxes_to_frame(out["boxes"].float().cpu().numpy(), scale, pad)
        h, w = rgb.shape[:2]
        boxes[:, 0::2] = np.clip(boxes[:, 0::2], 0, w)
        boxes[:, 1::2] = np.clip(boxes[:, 1::2], 0, h)
        emb = out.get("embeddings")
        result.append({"boxes": boxes.astype(np.float32), "scores": out["scores"].float().cpu().numpy(),
                       "embeddings": None if emb is None else emb.float().cpu().numpy()})
    return result


def track_sequence(model, seq, input_size: tuple[int, int], association=None,
                   frames: tuple[int, int] | None = None, device: str = "cpu", batch_size: int = 8,
                   bf16: bool = False, use_embeddings: bool = False, keep_detections: bool = False,
                   optimize: bool = True) -> TrackResult:
    """Track one :class:`~pstrack.data.sequence.Sequence` (optionally only frames
    ``first..last``, 1-based inclusive). ``association`` is a fresh tracker (see
    :func:`make_association`); by default BYTE at the sequence's frame rate. ``model`` may
    be a trained model or what :func:`inference_detector` made of one (``optimize`` makes
    one here on the CPU)."""
    from pstrack.track.base import Detections

    tracker = association if association is not None else make_association("byte", seq.fps)
    tracker.reset()
    numbers = seq.frame_numbers
    if frames is not None:
        numbers = [k for k in numbers if frames[0] <= k <= frames[1]]
    if not isinstance(model, OptimizedDetector):
        model = inference_detector(model, input_size, device, optimize, batch_size)
    rows_f, rows_id, rows_box, rows_s = [], [], [], []
    t_det = t_assoc = 0.0
    kept = {}
    for start in range(0, len(numbers), batch_size):
        chunk = numbers[start:start + batch_size]
        images = [seq.frame(k) for k in chunk]
        t0 = time.perf_counter()
        dets = detect_frames(model, images, input_size, device, bf16)
        t_det += time.perf_counter() - t0
        for k, d in zip(chunk, dets):
            if keep_detections:
                kept[k] = d
            t0 = time.perf_counter()
            tracks = tracker.update(Detections(d["boxes"], d["scores"],
                                               d["embeddings"] if use_embeddings else None))
            t_assoc += time.perf_counter() - t0
            n = len(tracks.ids)
            if n:
                rows_f.append(np.full(n, k))
                rows_id.append(np.asarray(tracks.ids))
                rows_box.append(np.asarray(tracks.xyxy, np.float32))
                rows_s.append(np.asarray(tracks.scores, np.float32))
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    return TrackResult(cat(rows_f, (0,)).astype(np.int64), cat(rows_id, (0,)).astype(np.int64),
                       cat(rows_box, (0, 4)).astype(np.float32), cat(rows_s, (0,)).astype(np.float32),
                       t_det, t_assoc, len(numbers), kept)


def track_run_sequence(model, run_cfg: dict, seq, association=None,
                       frames: tuple[int, int] | None = None, device: str = "cpu", batch_size: int = 8,
                       use_embeddings: bool = False, motip_thresholds: dict | None = None) -> TrackResult:
    """Track one sequence with a model from :func:`pstrack.train.load_model` the way its run
    config ``run_cfg`` says: a dense run through :func:`track_sequence` with ``association``
    (default BYTE), ``batch_size`` and ``use_embeddings``; a MOTIP run (``arch: motip``)
    through :func:`~pstrack.track.motip_tracker.track_sequence_motip` (one frame at a time,
    AMP on CUDA) with the ``motip_thresholds`` given (keys :data:`MOTIP_THRESHOLDS`;
    ``None`` values and missing keys take the run's config). Boxes of the result: xyxy
    pixels of the original frames. Options that do not apply to the run's arch raise
    :class:`PstrackError`."""
    from pstrack.train.trainer import amp_dtype, run_arch

    input_size = tuple(run_cfg["input_size"])
    thresholds = {k: v for k, v in (motip_thresholds or {}).items() if v is not None}
    unknown = sorted(set(thresholds) - set(MOTIP_THRESHOLDS))
    if unknown:
        raise PstrackError(f"unknown MOTIP thresholds: {', '.join(unknown)} "
                           f"(known: {', '.join(MOTIP_THRESHOLDS)})")
    if run_arch(run_cfg) == "motip":
        from pstrack.track.motip_tracker import track_sequence_motip

        if use_embeddings or association is not None:
            raise PstrackError("a MOTIP run identifies objects with its ID decoder: BYTE association "
                               "options (embeddings, association parameters) do not apply")
        autocast = amp_dtype("auto", device) if str(device).startswith("cuda") else None
        return track_sequence_motip(model, seq, input_size, frames, device, autocast, **thresholds)
    if thresholds:
        raise PstrackError(f"{', '.join(sorted(thresholds))}: MOTIP settings, but the run is a "
                           "dense-detector run (its association is BYTE)")
    return track_sequence(model, seq, input_size, association, frames, device, batch_size,
                          bf16=False, use_embeddings=use_embeddings)


def track_dataset(run_dir: str | Path, data: str | Path, out: str | Path, device: str = "auto",
                  split: str | None = None, frames: tuple[int, int] | None = None,
                  render: bool = False, association_params: dict | None = None,
                  use_embeddings: bool = False, batch_size: int = 8, progress: bool = True,
                  motip_thresholds: dict | None = None, sequences=None) -> dict[str, TrackResult]:
    """Track every sequence of ``data`` (a dataset root, a video file or an image folder),
    or the given ``sequences`` (:class:`~pstrack.data.sequence.Sequence` objects), with the
    model in ``run_dir``; write ``<out>/<seq>.txt`` (MOT tracker format) and, with
    ``render``, ``<out>/<seq>.mp4``. Returns the results by sequence name.

    Dense runs link detections with BYTE (``association_params``, ``use_embeddings``);
    MOTIP runs (``arch: motip``) with their ID decoder, ``motip_thresholds`` as in
    :func:`track_run_sequence`."""
    from tqdm import tqdm

    from pstrack.data.sequence import find_sequences
    from pstrack.train import load_model
    from pstrack.train.trainer import run_arch

    device = resolve_device(device)
    model, cfg = load_model(run_dir, device=device)
    input_size = tuple(cfg["input_size"])
    motip = run_arch(cfg) == "motip"
    if motip and (association_params or use_embeddings):
        raise PstrackError("a MOTIP run identifies objects with its ID decoder: BYTE association "
                           "options (--embeddings, association parameters) do not apply", run_dir)
    if not motip:
        model = inference_detector(model, input_size, device, batch_size=batch_size)
    out = Path(out)
    results = {}
    seqs = list(sequences) if sequences is not None else find_sequences(data, split=split)
    for seq in tqdm(seqs, desc="track", unit="seq", disable=not progress or len(seqs) < 2):
        assoc = None
        if not motip:
            params = dict(association_params or {})
            if use_embeddings:
                params.setdefault("embedding_weight", 0.5)
            assoc = make_association("byte", seq.fps, **params)
        res = track_run_sequence(model, cfg, seq, assoc, frames, device, batch_size,
                                 use_embeddings=use_embeddings, motip_thresholds=motip_thresholds)
        res.write(out / f"{seq.name}.txt")
        if render:
            from pstrack.viz.tracks import render_tracks

            render_tracks(seq, res, out / f"{seq.name}.mp4", frames=frames)
        results[seq.name] = res
    return results
