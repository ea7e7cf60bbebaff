"""Online tracking with a trained MOTIP model (paper appendix A; MOTIP's inference).

Per frame (:meth:`MotipTracker.update`):

1. Detect; keep detections with score > ``det_thresh`` (0.3).
2. With no trajectory history, every detection is a newborn candidate. Otherwise the ID
   decoder reads the detections against the history (the last ``history_length`` frames
   of identified detections, each with its ID word) and gives each detection a
   probability over the ``K`` ID words plus the newborn word (softmax).
3. :func:`assign_ids` turns the probabilities into words: a detection continues the
   trajectory of word ``k`` when ``k`` is a word of the history, its probability is at
   least ``id_thresh`` (0.2) and no other detection claims ``k`` more strongly
   (``'object-max'``; ``'hungarian'`` solves a one-to-one assignment instead); anything
   else is newborn. Newborns are kept only with score > ``newborn_thresh`` (0.6).
4. Newborns take free words, least recently used first; when the vocabulary runs out, the
   word of the track unseen the longest is taken back (that track ends); newborns beyond
   the free words are dropped. Each newborn starts a track with a new id (1, 2, ... per
   sequence).
5. The frame's identified detections join the history; frames older than
   ``history_length`` (``miss_tolerance`` = 30, capped by the relative temporal encoding)
   fall out, so a track unseen that long ends.

The tracker is an association method behind the one :class:`~pstrack.track.base.Tracker`
interface: it is fed the detections (with their decoder embeddings) of
:class:`~pstrack.model.inference.MotipInference`, and the one per-sequence loop
(:func:`pstrack.track.sequence.track_sequence`) runs it like BYTE.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from pstrack.errors import PstrackError
from pstrack.track.base import Detections, Tracker, Tracks

NEWBORN = -2          # :func:`assign_ids` marker of a newborn detection
DROPPED = -1          # ... of a detection that is neither continued nor born


def assign_ids(probs: np.ndarray, scores: np.ndarray, history_words, id_thresh: float = 0.2,
               newborn_thresh: float = 0.6, protocol: str = "object-max") -> np.ndarray:
    """ID words of a frame's detections from the ID decoder's probabilities.

    Args:
        probs: ``(N, K + 1)`` probabilities over the K words and the newborn word (last).
        scores: ``(N,)`` detection scores.
        history_words: the words of the trajectories in the history (others cannot be
            continued).
        id_thresh: least probability to continue a trajectory.
        newborn_thresh: a newborn needs a score above this.
        protocol: ``'object-max'`` (each detection its most probable word; a word claimed
            by several detections goes to the most probable one, the others are newborn)
            or ``'hungarian'`` (one-to-one assignment maximising the summed probability,
            with one newborn column per detection).

    Returns:
        ``(N,)`` int64: a word in ``[0, K)``, :data:`NEWBORN` or :data:`DROPPED`.
    """
    probs = np.asarray(probs, dtype=np.float64)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    n = len(scores)
    if probs.shape[0] != n or (n and probs.ndim != 2):
        raise PstrackError(f"assign_ids: {probs.shape} probabilities for {n} detections")
    k = probs.shape[1] - 1 if n else 0
    known = {int(w) for w in history_words if 0 <= int(w) < max(k, 1)}
    out = np.full(n, NEWBORN, np.int64)
    if n and known:
        if protocol == "object-max":
            best = probs.argmax(axis=1)
            conf = probs[np.arange(n), best]
            claimed: dict[int, int] = {}
            for i in np.argsort(-conf, kind="stable"):
                w = int(best[i])
                if w in known and conf[i] >= id_thresh and w not in claimed:
                    claimed[w] = int(i)
            for w, i in claimed.items():
                out[i] = w
        elif protocol == "hungarian":
            words = np.array(sorted(known), np.int64)
            gain = np.concatenate([probs[:, words], np.repeat(probs[:, k:k + 1], n, axis=1)], axis=1)
            rows, cols = linear_sum_assignment(-gain)
            for i, c in zip(rows, cols):
                if c < len(words) and probs[i, words[c]] >= id_thresh:
                    out[i] = words[c]
        else:
            raise PstrackError(f"unknown ID assignment protocol {protocol!r} "
                               "(known: object-max, hungarian)")
    out[(out == NEWBORN) & ~(scores > newborn_thresh)] = DROPPED
    return out


class MotipTracker(Tracker):
    """MOTIP inference over one sequence at a time (module doc).

    Args:
        model: a :class:`~pstrack.model.motip.MOTIP` (put in eval mode here).
        det_thresh, newborn_thresh, id_thresh, miss_tolerance, assignment: default to the
            model config's values (the paper's 0.3 / 0.6 / 0.2 / 30 / object-max).

    ``update(detections)`` takes one frame's :class:`~pstrack.track.base.Detections` with
    their decoder embeddings (all queries: :class:`~pstrack.model.inference.MotipInference`)
    and returns the frame's :class:`~pstrack.track.base.Tracks` (the detections' boxes, xyxy
    pixels). ``reset()`` forgets everything before a new sequence.
    """

    def __init__(self, model, det_thresh: float | None = None, newborn_thresh: float | None = None,
                 id_thresh: float | None = None, miss_tolerance: int | None = None,
                 assignment: str | None = None):
        cfg = model.cfg
        self.model = model.eval()
        self.det_thresh = cfg.det_thresh if det_thresh is None else float(det_thresh)
        self.newborn_thresh = cfg.newborn_thresh if newborn_thresh is None else float(newborn_thresh)
        self.id_thresh = cfg.id_thresh if id_thresh is None else float(id_thresh)
        tolerance = cfg.miss_tolerance if miss_tolerance is None else int(miss_tolerance)
        if tolerance < 1:
            raise PstrackError(f"miss_tolerance must be >= 1 frame, got {tolerance}")
        self.history_length = min(tolerance, cfg.rel_pe_length - 1)
        self.assignment = cfg.assignment if assignment is None else assignment
        self.num_words = cfg.num_id_vocabulary
        self.reset()

    def reset(self) -> None:
        """Forget all tracks and history; track ids start again at 1."""
        self.frame_index = 0
        self.history: list[tuple[int, torch.Tensor, torch.Tensor]] = []   # (time, words, feats)
        self.word_track: dict[int, int] = {}         # word -> track id
        self.last_used = np.full(self.num_words, -1, np.int64)   # frame a word was last given
        self.next_track_id = 1

    # ------------------------------------------------------------------ one frame
    @torch.no_grad()
    def update(self, detections: Detections) -> Tracks:
        """Track one frame (class doc): keep the detections above ``det_thresh`` and identify
        them; returns the frame's tracks (xyxy pixels of the detections)."""
        if detections.embeddings is None:
            raise PstrackError("MOTIP tracking needs the detections' decoder embeddings")
        keep = detections.scores > self.det_thresh
        device = next(self.model.parameters()).device
        return self.step(torch.from_numpy(detections.xyxy[keep]), torch.from_numpy(detections.scores[keep]),
                         torch.from_numpy(detections.embeddings[keep]).to(device))

    @torch.no_grad()
    def step(self, boxes: torch.Tensor, scores: torch.Tensor, embeddings: torch.Tensor) -> Tracks:
        """Associate one frame's detections (``(N, 4)`` xyxy pixels, ``(N,)`` scores above the
        detection threshold, ``(N, d)`` embeddings) with the history; returns the frame's
        tracks and advances the clock."""
        now = self.frame_index
        self.frame_index += 1
        self.history = [h for h in self.history if now - h[0] <= self.history_length]
        alive = set()
        for _, words, _ in self.history:
            alive.update(words.tolist())
        self.word_track = {w: tid for w, tid in self.word_track.items() if w in alive}
        n = len(scores)
        sc = scores.float().cpu().numpy()
        if n and alive:
            probs = self.id_probabilities(embeddings, now).cpu().numpy()
        else:
            probs = np.zeros((n, self.num_words + 1))
        words = assign_ids(probs, sc, alive, self.id_thresh, self.newborn_thresh, self.assignment)
        words = self._give_newborn_words(words, alive, now)
        kept = np.flatnonzero(words >= 0)
        if len(kept):
            idx = torch.as_tensor(kept, device=embeddings.device)
            self.history.append((now, torch.as_tensor(words[kept], device=embeddings.device),
                                 embeddings[idx].detach()))
            self.last_used[words[kept]] = now
        if not len(kept):
            return Tracks.empty()
        ids = np.array([self.word_track[int(w)] for w in words[kept]], np.int64)
        return Tracks(boxes[torch.as_tensor(kept, device=boxes.device)].float().cpu().numpy(),
                      ids, sc[kept].astype(np.float32))

    def id_probabilities(self, embeddings: torch.Tensor, now: int) -> torch.Tensor:
        """``(N, K + 1)`` softmax of the ID decoder for the current detections against the
        whole history (one problem, final layer)."""
        dec = self.model.id_decoder
        feats = torch.cat([h[2] for h in self.history])[None]
        words = torch.cat([h[1] for h in self.history])[None]
        times = torch.cat([torch.full((len(h[1]),), h[0], dtype=torch.long, device=feats.device)
                           for h in self.history])[None]
        valid = torch.ones_like(words, dtype=torch.bool)
        n = embeddings.shape[0]
        cur_t = torch.full((1, n), now, dtype=torch.long, device=feats.device)
        cur_v = torch.ones(1, n, dtype=torch.bool, device=feats.device)
        logits = dec(feats, words, times, valid, embeddings[None].to(feats.dtype), cur_t, cur_v)[-1]
        return logits[0].float().softmax(-1)

    def _give_newborn_words(self, words: np.ndarray, alive: set, now: int) -> np.ndarray:
        """Replace :data:`NEWBORN` entries by free words (least recently used first; words
        of the history whose track was not continued in this frame are taken back last)
        and start their tracks; newborns left without a word become :data:`DROPPED`."""
        words = words.copy()
        born = np.flatnonzero(words == NEWBORN)
        if not len(born):
            return words
        continued = {int(w) for w in words if w >= 0}
        free = [w for w in range(self.num_words) if w not in continued]
        # never-used / long-unused words first; words still in the history after the free ones
        free.sort(key=lambda w: (w in alive, self.last_used[w], w))
        for i, w in zip(born, free):
            if w in alive:                      # recycle: that old track ends here
                self.history = [(t, ws, fs) if not bool((ws == w).any()) else
                                (t, ws[ws != w], fs[ws != w]) for t, ws, fs in self.history]
                self.history = [h for h in self.history if len(h[1])]
            words[i] = w
            self.word_track[w] = self.next_track_id
            self.next_track_id += 1
        words[born[len(free):]] = DROPPED
        return words
