"""Temporal Memory Fusion: which past (object token, ID) pairs a frame problem sees, and
the training problems of a clip.

The memory of frame ``i`` holds, per ID (slot):

- its object tokens of frames ``i - T .. i - 1`` (``T = memory_frames``), each with its
  slot and gap ``i - t``;
- if it was last seen longer ago (``T < i - t_last <= miss_tolerance``), one **fused**
  token instead: the exponential moving average of all its past tokens
  (:func:`ema_update`, decay ``fuse_decay``), with gap ``i - t_last``.

No past image tokens enter the memory. :func:`clip_problems` builds the teacher-forced
problems of a training clip: slots drawn at random per clip and group (so they are slots,
not identities), objects dropped from the history over a random span with probability
``traj_occlusion_p``, history slots swapped between objects with probability
``traj_switch_p`` (the MOTIP arm's augmentation, :mod:`pstrack.model.motip.criterion`); the
target of an object is its slot when the memory holds that slot, else ``<new>`` (= K).
"""

from __future__ import annotations

import torch

from pstrack.errors import PstrackError
from pstrack.model.armot.sequence import FrameProblem
from pstrack.model.motip.criterion import occlusion_mask, switch_permutation


def ema_update(ema: torch.Tensor | None, token: torch.Tensor, decay: float) -> torch.Tensor:
    """The fused token after one more observation: ``token`` first, then
    ``decay * ema + (1 - decay) * token``."""
    return token if ema is None else decay * ema + (1.0 - decay) * token


def clip_problems(tokens: torch.Tensor, present: torch.Tensor, scores: torch.Tensor,
                  image_tokens: torch.Tensor, num_slots: int, memory_frames: int,
                  miss_tolerance: int, fuse_decay: float, groups: int = 1, drop_p: float = 0.0,
                  swap_p: float = 0.0, object_order: str = "score") -> list[FrameProblem]:
    """The frame problems of one clip (module doc), frames ``1 .. T-1``, ``groups`` random
    labellings each.

    Args:
        tokens: ``(T, N, d)`` object tokens of the clip's ``N`` objects (anything where absent).
        present: ``(T, N)`` bool, object ``n`` labelled and matched in frame ``t``.
        scores: ``(T, N)`` detector scores (the object order within a frame).
        image_tokens: ``(T, G, d)``.
        num_slots: K, ``N <= K``.
    """
    t_len, n = present.shape
    if n > num_slots:
        raise PstrackError(f"{n} objects in a clip but only {num_slots} ID slots")
    dev = tokens.device
    problems = []
    if n == 0:
        return problems
    rows = torch.arange(t_len)[:, None].expand(-1, n)
    for _ in range(groups):
        slots = torch.randperm(num_slots)[:n]
        seen = present & ~occlusion_mask(t_len, n, drop_p)
        perm = switch_permutation(t_len, n, swap_p)
        col_seen = torch.gather(seen, 1, perm)                              # (T, N) per slot column
        col_tok = tokens[rows.to(dev), perm.to(dev)]                        # (T, N, d)
        emas, last = [], []
        ema = [None] * n
        last_t = torch.full((n,), -10 ** 6, dtype=torch.long)
        for t in range(t_len):
            for j in torch.nonzero(col_seen[t]).flatten().tolist():
                ema[j] = ema_update(ema[j], col_tok[t, j], fuse_decay)
                last_t[j] = t
            emas.append(list(ema))
            last.append(last_t.clone())
        for i in range(1, t_len):
            cur = torch.nonzero(present[i]).flatten()
            if not len(cur):
                continue
            lo = max(0, i - memory_frames)
            win_t, win_j = torch.nonzero(col_seen[lo:i], as_tuple=True)
            win_t = win_t + lo
            gap_last = i - last[i - 1]                                      # (N,)
            fused = torch.nonzero((gap_last > memory_frames) & (gap_last <= miss_tolerance)).flatten()
            mem = [col_tok[win_t.to(dev), win_j.to(dev)]]
            mem += [emas[i - 1][j][None] for j in fused.tolist()]
            in_memory = torch.zeros(n, dtype=torch.bool)
            in_memory[win_j] = True
            in_memory[fused] = True
            if object_order == "random":
                cur = cur[torch.randperm(len(cur))]
            else:
                cur = cur[torch.argsort(scores[i, cur].cpu(), descending=True, stable=True)]
            target = torch.where(in_memory[cur], slots[cur], torch.full_like(cur, num_slots))
            problems.append(FrameProblem(
                memory=torch.cat(mem),
                memory_slots=torch.cat([slots[win_j], slots[fused]]),
                memory_gaps=torch.cat([i - win_t, gap_last[fused]]),
                memory_fused=torch.cat([torch.zeros(len(win_j), dtype=torch.bool),
                                        torch.ones(len(fused), dtype=torch.bool)]),
                image=image_tokens[i], objects=tokens[i, cur.to(dev)], id_inputs=target, targets=target))
    return problems
