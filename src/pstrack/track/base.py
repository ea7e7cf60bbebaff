"""The one interface of an association method: per-frame detections in, tracks out.

A :class:`Tracker` is fed one :class:`Detections` per frame, in frame order (frames
without detections too: pass :meth:`Detections.empty`), and answers the confirmed tracks
present in that frame as :class:`Tracks`. Boxes are xyxy pixels of the frame.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from pstrack.errors import PstrackError


@dataclass
class Detections:
    """One frame's detector output.

    Attributes:
        xyxy: ``(N, 4)`` float32 boxes, xyxy pixels.
        scores: ``(N,)`` float32 confidences in [0, 1].
        embeddings: ``(N, D)`` float32 identity embeddings (any scale; trackers that
            use them compare directions), or ``None``.
        frame_tokens: ``(G, D)`` float32 tokens of the whole frame (the AR-MOT arm's image
            tokens), or ``None``.

    Arrays are converted on construction; wrong shapes or non-finite boxes raise
    :class:`~pstrack.errors.PstrackError`.
    """

    xyxy: np.ndarray
    scores: np.ndarray
    embeddings: np.ndarray | None = None
    frame_tokens: np.ndarray | None = None

    def __post_init__(self):
        self.xyxy = np.asarray(self.xyxy, dtype=np.float32)
        if self.xyxy.size == 0:
            self.xyxy = self.xyxy.reshape(0, 4)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        n = len(self.xyxy)
        if self.xyxy.ndim != 2 or self.xyxy.shape[1] != 4:
            raise PstrackError(f"detections: boxes must be (N, 4) xyxy, got shape {self.xyxy.shape}")
        if len(self.scores) != n:
            raise PstrackError(f"detections: {n} boxes but {len(self.scores)} scores")
        if not np.isfinite(self.xyxy).all() or not np.isfinite(self.scores).all():
            raise PstrackError("detections: non-finite box coordinate or score")
        if self.embeddings is not None:
            e = np.asarray(self.embeddings, dtype=np.float32)
            if n == 0 and e.size == 0:
                e = e.reshape(0, e.shape[-1] if e.ndim == 2 else 0)
            if e.ndim != 2 or len(e) != n:
                raise PstrackError(f"detections: embeddings must be (N, D) with N = {n}, "
                                   f"got shape {e.shape}")
            self.embeddings = e
        if self.frame_tokens is not None:
            f = np.asarray(self.frame_tokens, dtype=np.float32)
            if f.ndim != 2:
                raise PstrackError(f"detections: frame tokens must be (G, D), got shape {f.shape}")
            self.frame_tokens = f

    def __len__(self) -> int:
        return len(self.xyxy)

    @staticmethod
    def empty(embedding_dim: int | None = None) -> "Detections":
        """No detections (with an empty ``(0, D)`` embedding array if ``embedding_dim``)."""
        emb = None if embedding_dim is None else np.zeros((0, embedding_dim), np.float32)
        return Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), emb)


@dataclass
class Tracks:
    """The confirmed tracks present in one frame.

    Attributes:
        xyxy: ``(M, 4)`` float32 boxes, xyxy pixels (the tracker's estimate).
        ids: ``(M,)`` int64 track ids, >= 1, unique within a sequence.
        scores: ``(M,)`` float32, the score of the detection each track matched.
    """

    xyxy: np.ndarray
    ids: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @staticmethod
    def empty() -> "Tracks":
        return Tracks(np.zeros((0, 4), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32))


class Tracker(ABC):
    """An online association method: call :meth:`update` once per frame, in order."""

    @abstractmethod
    def update(self, detections: Detections) -> Tracks:
        """Advance one frame with that frame's detections; return the confirmed tracks
        present in it (xyxy pixels)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget every track before a new sequence; ids start again at 1."""
