"""Trained models for tracking: frames in pixels, detections in frame pixels.

Both arms hold the letterbox (:class:`~pstrack.model.transform.Letterbox`) the way
torchvision's detection models hold their transform: :meth:`detect_frames` takes RGB uint8
frames of any size and returns, per frame, ``{'boxes' (N, 4) float32 xyxy frame pixels
(clipped to the frame), 'scores' (N,) float32, 'embeddings' (N, D) float32 or None}``.

- :class:`DenseInference`: the dense detector; on the CPU its dense part is traced and
  frozen (TorchScript: oneDNN fuses convolution, batch-norm and ReLU), about 1.35x the frames
  per second of eager mode here, outputs equal to float rounding (tested). With ``bf16`` the
  traced copy holds bf16 weights in channels-last layout, so that oneDNN runs its
  convolutions on the CPU's bf16 units (AMX / AVX512-BF16 where present: ~2.8x the frames per
  second of float32 here); the outputs are then no longer those of float32 (``bench/
  track_speed.py`` measures how far the detections move). The commands choose it with
  ``precision`` (:func:`~pstrack.devices.inference_bf16`: by default where the CPU has bf16
  units); the class itself defaults to float32. With
  ``flip_test`` each frame also goes through the network mirrored and the two outputs are
  fused before decoding (:func:`~pstrack.model.decode.merge_mirrored`): twice the network
  time, an opt-in too. With ``embeddings=False`` the embedding head is not run (an
  associator without appearance: the tracking commands' default) and the detections carry
  no embeddings. With ``nms_iou`` a greedy box NMS drops a detection overlapping a
  better one by more than that IoU (:func:`~pstrack.model.decode.suppress_overlaps`).
- :class:`MotipInference`: the query-based arm's detector; every query comes back (score
  floor 0) with its decoder embedding, for the ID decoder
  (:class:`~pstrack.track.motip_tracker.MotipTracker`) to threshold and identify.
"""

from __future__ import annotations

import contextlib
import copy
import inspect
import warnings

import numpy as np
import torch

from pstrack.errors import PstrackError, warn
from pstrack.model.decode import check_nms_iou, merge_mirrored, suppress_overlaps
from pstrack.model.transform import Letterbox


def _dense_outputs(model, images: torch.Tensor, embedding: bool) -> dict:
    """``model.forward_dense(images)``; with ``embedding`` False the embedding head is
    skipped where ``forward_dense`` takes ``embedding`` (a :class:`PointDetector` does) and
    ``'embedding'`` is None in any case."""
    if embedding:
        return model.forward_dense(images)
    if "embedding" in inspect.signature(model.forward_dense).parameters:
        return model.forward_dense(images, embedding=False)
    return {**model.forward_dense(images), "embedding": None}


class _DenseMaps(torch.nn.Module):
    """The detector's dense part as a module returning a tuple (traceable): heat-map and
    side distances, then the embedding map if ``embedding``."""

    def __init__(self, model, embedding: bool = True):
        super().__init__()
        self.model = model
        self.embedding = embedding

    def forward(self, images):
        out = _dense_outputs(self.model, images, self.embedding)
        if self.embedding:
            return out["heatmap"], out["ltrb"], out["embedding"]
        return out["heatmap"], out["ltrb"]


def _bf16_copy(model: torch.nn.Module) -> torch.nn.Module:
    """A bf16, channels-last copy of ``model`` (oneDNN's preferred layout for bf16)."""
    return copy.deepcopy(model).to(torch.bfloat16).to(memory_format=torch.channels_last)


@contextlib.contextmanager
def _own_compilation_unit():
    """TorchScript work inside this block goes into a fresh compilation unit that lives as
    long as the modules made in it. By default torch registers every traced and frozen
    module's graphs, with the frozen weights as constants, in one process-wide compilation
    unit that never lets them go (pytorch/pytorch#96726): each :class:`DenseInference`
    would keep its traced network (~60 MB for the ResNet-18 detector) to the end of the
    process, one per validation and tracked sequence. Not thread-safe (swaps a global)."""
    import torch.jit._state as jit_state

    if not hasattr(jit_state, "_python_cu"):          # another torch layout: the default unit
        yield
        return
    shared = jit_state._python_cu
    jit_state._python_cu = torch._C.CompilationUnit()
    try:
        yield
    finally:
        jit_state._python_cu = shared


def _numpy_detections(out: dict, meta) -> dict:
    emb = out.get("embeddings")
    return {"boxes": Letterbox.boxes_to_frame(out["boxes"].float().cpu().numpy(), meta),
            "scores": out["scores"].float().cpu().numpy().astype(np.float32),
            "embeddings": None if emb is None else emb.float().cpu().numpy()}


def _keep(dets: dict, index: torch.Tensor) -> dict:
    """The detections of one image at ``index`` (every value indexed alike; None stays)."""
    return {k: None if v is None else v[index] for k, v in dets.items()}


class DenseInference:
    """A dense detector (eval mode) ready for tracking.

    Args:
        model: a :class:`~pstrack.model.detector.PointDetector` (or any module mapping
            ``(B, 3, H, W)`` input images in [0, 1] to per-image ``boxes`` in input pixels,
            ``scores`` and ``embeddings``).
        input_size: ``(H, W)`` network input, pixels.
        device: torch device of the model.
        optimize: on the CPU, trace and freeze the dense part (falls back to eager mode
            with a warning when tracing fails, and is skipped for modules without
            ``forward_dense``).
        batch_size: the batch the trace is made with (other batch sizes work too).
        bf16: on the CPU, bf16 weights and activations (the traced copy in bf16 and
            channels-last; bf16 autocast in eager mode). Not equal to float32 outputs.
        flip_test: fuse each frame's outputs with those of its mirror image (module doc);
            needs a model with ``forward_dense`` and ``decode``.
        nms_iou: greedy box NMS at this IoU after decoding (0: none, every peak is kept).
        embeddings: run the embedding head; False when the associator uses no appearance
            (the detections' ``'embeddings'`` are then None): ~4 % of the network's time
            on a CPU at 288x384 (``bench/track_speed.py``).

    :meth:`detect_frames` is :meth:`prepare_frames` (the letterbox, CPU work a tracking
    loop may run on another thread while the network runs) then :meth:`detect_prepared`.
    """

    def __init__(self, model, input_size, device: str = "cpu", optimize: bool = True,
                 batch_size: int = 8, bf16: bool = False, flip_test: bool = False, nms_iou: float = 0.0,
                 embeddings: bool = True):
        try:
            self.nms_iou = check_nms_iou(nms_iou)
        except ValueError as exc:
            raise PstrackError(str(exc)) from None
        if flip_test and not (hasattr(model, "forward_dense") and hasattr(model, "decode")):
            raise PstrackError("the flip test needs a dense detector (forward_dense and decode)")
        self.model = model.eval()
        self.flip_test = bool(flip_test)
        self.embeddings = bool(embeddings)
        self.letterbox = Letterbox(input_size)
        self.device = device
        self.bf16 = bf16 and device == "cpu"
        self.maps = None
        if optimize and device == "cpu" and hasattr(model, "forward_dense"):
            try:
                net = _DenseMaps(_bf16_copy(self.model) if self.bf16 else self.model, self.embeddings)
                example = self._network_input(torch.zeros(batch_size, 3, *self.letterbox.input_size))
                with warnings.catch_warnings(), torch.no_grad(), _own_compilation_unit():
                    warnings.simplefilter("ignore")
                    # no check_trace (a second trace, compared: ~2/3 of the tracing time);
                    # the tests compare the traced outputs with eager mode
                    traced = torch.jit.trace(net.eval(), example, check_trace=False)
                    self.maps = torch.jit.optimize_for_inference(traced)
            except Exception as exc:  # noqa: BLE001  (tracing is an optimisation: fall back to eager)
                warn(f"could not optimise the detector for CPU inference ({exc}); using eager mode")

    @property
    def optimized(self) -> bool:
        """Whether the traced, frozen dense part is used."""
        return self.maps is not None

    def _network_input(self, images: torch.Tensor) -> torch.Tensor:
        """``images`` as the traced network takes them (bf16 channels-last with ``bf16``)."""
        if self.bf16:
            return images.to(torch.bfloat16).contiguous(memory_format=torch.channels_last)
        return images

    def _dense(self, images: torch.Tensor) -> dict[str, torch.Tensor | None]:
        """The dense outputs (``heatmap``, ``ltrb``, ``embedding`` or None) of input images."""
        if self.maps is None:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                return _dense_outputs(self.model, images, self.embeddings)
        heatmap, ltrb, *embedding = self.maps(self._network_input(images))
        return {"heatmap": heatmap, "ltrb": ltrb, "embedding": embedding[0] if embedding else None}

    @torch.no_grad()
    def __call__(self, images: torch.Tensor) -> list[dict]:
        """Detections of input images ``(B, 3, H, W)`` in [0, 1]; boxes in input pixels."""
        if not hasattr(self.model, "forward_dense"):          # any module mapping images to detections
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                dets = self.model(images)
            return dets if self.embeddings else [{**d, "embeddings": None} for d in dets]
        out = self._dense(images)
        if self.flip_test:
            out = merge_mirrored(out, self._dense(images.flip(-1)))
        dets = self.model.decode(out, tuple(images.shape[-2:]))
        if self.nms_iou:
            dets = [_keep(d, suppress_overlaps(d["boxes"], d["scores"], self.nms_iou)) for d in dets]
        return dets

    def prepare_frames(self, frames: list[np.ndarray]) -> tuple[torch.Tensor, list]:
        """The letterboxed batch ``(B, 3, H, W)`` of RGB uint8 frames and their
        :class:`~pstrack.model.transform.FrameMeta` (CPU work, no network)."""
        return self.letterbox.images(frames)

    def detect_prepared(self, prepared: tuple[torch.Tensor, list]) -> list[dict]:
        """Detections (module doc) of a :meth:`prepare_frames` result."""
        batch, metas = prepared
        outputs = self(batch.to(self.device))
        return [_numpy_detections(out, meta) for out, meta in zip(outputs, metas)]

    def detect_frames(self, frames: list[np.ndarray]) -> list[dict]:
        """Detections of RGB uint8 frames, boxes in frame pixels (module doc)."""
        return self.detect_prepared(self.prepare_frames(frames))


class MotipInference:
    """A MOTIP model's detector ready for tracking: every query with its score and decoder
    embedding (boxes in frame pixels); ``autocast`` is the dtype of ``torch.autocast`` on the
    model's device (``None``: float32)."""

    def __init__(self, model, input_size, device: str = "cpu", autocast: torch.dtype | None = None):
        self.model = model.to(device).eval()
        self.letterbox = Letterbox(input_size)
        self.device = torch.device(device)
        self.autocast = autocast

    def prepare_frames(self, frames: list[np.ndarray]) -> tuple[torch.Tensor, list]:
        """The letterboxed batch of RGB uint8 frames and their metas (no network)."""
        return self.letterbox.images(frames)

    @torch.no_grad()
    def detect_prepared(self, prepared: tuple[torch.Tensor, list]) -> list[dict]:
        """Detections (module doc) of a :meth:`prepare_frames` result."""
        batch, metas = prepared
        with torch.autocast(self.device.type, dtype=self.autocast or torch.float32,
                            enabled=self.autocast is not None):
            outputs = self.model.detect(batch.to(self.device), score_threshold=0.0)
        return [_numpy_detections(out, meta) for out, meta in zip(outputs, metas)]

    def detect_frames(self, frames: list[np.ndarray]) -> list[dict]:
        """Detections of RGB uint8 frames, boxes in frame pixels (module doc)."""
        return self.detect_prepared(self.prepare_frames(frames))
