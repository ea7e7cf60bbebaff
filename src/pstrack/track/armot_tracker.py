"""Online tracking with a trained AR-MOT model: constrained autoregressive decoding.

Per frame (:meth:`ArmotTracker.update`):

1. Keep detections with score > ``det_thresh`` (0.3), ordered by score, best first.
2. End tracks unseen for more than ``miss_tolerance`` frames (their slot is free again).
3. Build the memory (Temporal Memory Fusion, :mod:`pstrack.model.armot.memory`): each live
   track's object tokens of the last ``memory_frames`` frames, or its fused (EMA) token
   when it was last seen longer ago.
4. Decode greedily, one object after the other (:func:`constrained_choice`): the LM reads
   the memory, the frame's image tokens and the objects and ID tokens emitted so far, and
   gives the next object's distribution over the K slots and ``<new>``, restricted to the
   slots of live tracks not yet emitted in this frame plus ``<new>`` (**an ID token is
   used at most once per frame**). The best slot continues its track when its probability
   is at least ``id_thresh`` (0.2); otherwise (``<new>`` wins or the best probability is
   low) the detection opens a track only if its score is at least ``newborn_thresh``
   (0.6), else it is dropped. The token fed back at the ID position is the emitted slot,
   or ``<new>``.
5. Newborns take the lowest free slot; with none free, the slot of the live track unseen
   the longest (not continued in this frame) is taken back and that track ends; beyond
   that newborns are dropped. Track ids are 1, 2, ... per sequence.

Fed the detections of :class:`~pstrack.model.armot.inference.ArmotInference` (object tokens
as embeddings, image tokens as ``frame_tokens``) by the one per-sequence loop, like BYTE
and the MOTIP arm's tracker.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from pstrack.errors import PstrackError
from pstrack.model.armot.memory import ema_update
from pstrack.model.armot.sequence import FrameProblem
from pstrack.track.base import Detections, Tracker, Tracks

CONTINUE, NEWBORN, DROPPED = "continue", "newborn", "dropped"


def constrained_choice(logits: torch.Tensor, allowed_slots, id_thresh: float, score: float,
                       newborn_thresh: float) -> tuple[str, int]:
    """The decision for one object from its ``(K + 1,)`` logits (last = ``<new>``):
    ``(CONTINUE, slot)``, ``(NEWBORN, -1)`` or ``(DROPPED, -1)`` (module doc, step 4). The
    softmax runs over ``allowed_slots`` and ``<new>`` only."""
    k = logits.shape[-1] - 1
    mask = torch.full_like(logits, float("-inf"))
    allowed = [s for s in allowed_slots if 0 <= s < k]
    mask[allowed + [k]] = 0.0
    probs = (logits.float() + mask).softmax(-1)
    best = int(probs.argmax())
    if best != k and float(probs[best]) >= id_thresh:
        return CONTINUE, best
    return (NEWBORN, -1) if score >= newborn_thresh else (DROPPED, -1)


def greedy_decode(logits_of, scores, live_slots, id_thresh: float, newborn_thresh: float,
                  new_token: int, parallel: bool = True) -> tuple[list[tuple[str, int]], int]:
    """Greedy constrained decoding of one frame's objects (module doc, step 4); returns the
    decisions (:func:`constrained_choice`, object by object) and the number of LM passes.

    ``logits_of(id_inputs (N,) long) -> (N, K + 1)`` runs the LM once over all N objects with
    those tokens at the ID positions; by the causal mask the logits of object ``j`` depend on
    ``id_inputs[:j]`` only. ``parallel=False`` calls it once per object (the plain loop).
    ``parallel=True`` (Jacobi decoding) gives exactly the same decisions in fewer passes:
    each pass confirms the objects up to and including the first whose emitted token
    differs from the token guessed for it, and re-guesses the later ones from the same
    logits; a pass that changes nothing confirms them all (usually 2 passes a frame)."""
    n = len(scores)
    inputs = torch.full((n,), new_token, dtype=torch.long)
    final: list[tuple[str, int]] = []
    passes = 0
    while len(final) < n:
        logits = logits_of(inputs)
        passes += 1
        used = {slot for kind, slot in final if kind == CONTINUE}
        confirmed = True
        for j in range(len(final), n):
            choice = constrained_choice(logits[j], [s for s in live_slots if s not in used], id_thresh,
                                        float(scores[j]), newborn_thresh)
            token = choice[1] if choice[0] == CONTINUE else new_token
            if choice[0] == CONTINUE:
                used.add(choice[1])
            if confirmed:
                final.append(choice)
                confirmed = token == int(inputs[j])
            inputs[j] = token
            if not parallel:
                break
    return final, passes


@dataclass
class _Track:
    track_id: int
    slot: int
    last_seen: int
    window: list[tuple[int, torch.Tensor]] = field(default_factory=list)   # (frame, token)
    ema: torch.Tensor | None = None


class ArmotTracker(Tracker):
    """AR-MOT inference over one sequence at a time (module doc).

    Args:
        model: an :class:`~pstrack.model.armot.ARMOT` (put in eval mode here).
        det_thresh, newborn_thresh, id_thresh, miss_tolerance: default to the model config's
            values (MOTIP's 0.3 / 0.6 / 0.2 / 30, the notes' defaults).
        parallel: decode a frame in few LM passes with the same result as one pass per
            object (:func:`greedy_decode`).
    """

    def __init__(self, model, det_thresh: float | None = None, newborn_thresh: float | None = None,
                 id_thresh: float | None = None, miss_tolerance: int | None = None,
                 parallel: bool = True):
        cfg = model.cfg
        self.model = model.eval()
        self.det_thresh = cfg.det_thresh if det_thresh is None else float(det_thresh)
        self.newborn_thresh = cfg.newborn_thresh if newborn_thresh is None else float(newborn_thresh)
        self.id_thresh = cfg.id_thresh if id_thresh is None else float(id_thresh)
        self.miss_tolerance = cfg.miss_tolerance if miss_tolerance is None else int(miss_tolerance)
        if self.miss_tolerance < 1:
            raise PstrackError(f"miss_tolerance must be >= 1 frame, got {self.miss_tolerance}")
        self.memory_frames = min(cfg.memory_frames, self.miss_tolerance)
        self.num_slots = cfg.num_id_vocabulary
        self.new_token = cfg.num_id_vocabulary
        self.decay = cfg.fuse_decay
        self.parallel = parallel
        self.last_passes = 0                 # LM passes of the last frame
        self.reset()

    def reset(self) -> None:
        """Forget all tracks; track ids start again at 1."""
        self.frame_index = 0
        self.tracks: list[_Track] = []
        self.next_track_id = 1

    # ------------------------------------------------------------------ one frame
    @torch.no_grad()
    def update(self, detections: Detections) -> Tracks:
        """Track one frame (class doc); needs the object tokens (``embeddings``) and the
        frame's image tokens (``frame_tokens``)."""
        if detections.embeddings is None or getattr(detections, "frame_tokens", None) is None:
            raise PstrackError("AR-MOT tracking needs the detections' object tokens and the frame's "
                               "image tokens (ArmotInference)")
        keep = np.flatnonzero(detections.scores > self.det_thresh)
        keep = keep[np.argsort(-detections.scores[keep], kind="stable")]
        device = next(self.model.parameters()).device
        return self.step(torch.from_numpy(detections.xyxy[keep]), torch.from_numpy(detections.scores[keep]),
                         torch.from_numpy(detections.embeddings[keep]).to(device),
                         torch.from_numpy(np.asarray(detections.frame_tokens, np.float32)).to(device))

    def memory(self, now: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(tokens (M, d), slots, gaps, fused)`` of the live tracks at frame ``now``."""
        toks, slots, gaps, fused = [], [], [], []
        for tr in self.tracks:
            if now - tr.last_seen > self.memory_frames:
                toks.append(tr.ema)
                slots.append(tr.slot)
                gaps.append(now - tr.last_seen)
                fused.append(True)
                continue
            for t, tok in tr.window:
                if now - t <= self.memory_frames:
                    toks.append(tok)
                    slots.append(tr.slot)
                    gaps.append(now - t)
                    fused.append(False)
        d = self.model.cfg.lm_dim
        dev = self.model.id_head.weight.device
        return (torch.stack(toks) if toks else torch.zeros(0, d, device=dev),
                torch.tensor(slots, dtype=torch.long), torch.tensor(gaps, dtype=torch.long),
                torch.tensor(fused, dtype=torch.bool))

    @torch.no_grad()
    def step(self, boxes: torch.Tensor, scores: torch.Tensor, tokens: torch.Tensor,
             image_tokens: torch.Tensor) -> Tracks:
        """Associate one frame's detections (``(N, 4)`` xyxy pixels, ``(N,)`` scores, best
        first and above the detection threshold, ``(N, d)`` object tokens) given the frame's
        ``(G, d)`` image tokens; returns the frame's tracks and advances the clock."""
        now = self.frame_index
        self.frame_index += 1
        self.tracks = [tr for tr in self.tracks if now - tr.last_seen <= self.miss_tolerance]
        n = len(scores)
        sc = scores.float().cpu().numpy()
        by_slot = {tr.slot: tr for tr in self.tracks}
        if n and self.tracks:
            mem, mem_slots, mem_gaps, mem_fused = self.memory(now)

            def logits_of(id_inputs: torch.Tensor) -> torch.Tensor:
                problem = FrameProblem(mem, mem_slots, mem_gaps, mem_fused, image_tokens, tokens, id_inputs)
                return self.model.id_logits([problem])[0][0]
            decisions, self.last_passes = greedy_decode(
                logits_of, sc, list(by_slot), self.id_thresh, self.newborn_thresh, self.new_token,
                self.parallel)
        else:
            decisions = [(NEWBORN, -1) if float(s) >= self.newborn_thresh else (DROPPED, -1) for s in sc]
            self.last_passes = 0
        out_idx, out_ids = [], []
        continued = {slot for kind, slot in decisions if kind == CONTINUE}
        for j, (kind, slot) in enumerate(decisions):
            if kind == CONTINUE:
                tr = by_slot[slot]
            elif kind == NEWBORN:
                tr = self._open_track(continued, now)
                if tr is None:
                    continue
            else:
                continue
            self._observe(tr, now, tokens[j])
            out_idx.append(j)
            out_ids.append(tr.track_id)
        if not out_idx:
            return Tracks.empty()
        idx = torch.as_tensor(out_idx)
        return Tracks(boxes[idx].float().cpu().numpy(), np.asarray(out_ids, np.int64), sc[out_idx].astype(np.float32))

    def _observe(self, tr: _Track, now: int, token: torch.Tensor) -> None:
        tr.last_seen = now
        tr.window = [(t, x) for t, x in tr.window if now - t < self.memory_frames] + [(now, token)]
        tr.ema = ema_update(tr.ema, token, self.decay)

    def _open_track(self, continued: set, now: int) -> _Track | None:
        """A new track on the lowest free slot; with none free, the slot of the live track
        unseen longest (not continued now, not born now) is taken back; ``None`` when none."""
        taken = {tr.slot for tr in self.tracks}
        free = [s for s in range(self.num_slots) if s not in taken]
        if free:
            slot = free[0]
        else:
            old = [tr for tr in self.tracks if tr.slot not in continued and tr.last_seen < now]
            if not old:
                return None
            victim = min(old, key=lambda tr: (tr.last_seen, tr.slot))
            self.tracks.remove(victim)
            slot = victim.slot
        tr = _Track(self.next_track_id, slot, now)
        self.next_track_id += 1
        self.tracks.append(tr)
        return tr
