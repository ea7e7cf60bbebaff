"""The token sequence of one AR-MOT frame problem and its attention mask.

For frame ``i`` the sequence is (AR-MOT's ``F_{i-T} .. F_{i-1} | IMG_i | (E_1, ID_1) ..
(E_{j-1}, ID_{j-1}) | E_j -> ID_j``)::

    [memory: one token per (object token, ID) pair of frames i-T..i-1, and one fused
     token per ID unseen for longer]  [image tokens of frame i]
    [E_1] [ID_1] [E_2] [ID_2] ... [E_N] [ID_N]

A memory token is ``object token + id_embed(slot) + gap_embed(i - t) + type``; an ID
position holds ``id_embed(ID) + type`` (teacher-forced in training: the target itself;
the emitted token at inference). The LM's output at ``E_j`` gives ``ID_j``.

**Mask** (:func:`attention_mask`): every token has a time ``tau`` (``-gap`` for memory
tokens, ``0`` for the current frame) and a rank ``r`` (0 for memory and image tokens,
``1, 2, ...`` along the current frame's ``E_1, ID_1, E_2 ...``). Position ``q`` may attend
to ``k`` iff ``k`` is real and ``tau_k < tau_q`` or (``tau_k == tau_q`` and ``r_k <=
r_q``): a memory token never sees a later frame (the time mask), image tokens see the
memory and each other, and ``E_j`` sees the memory, the image and only the objects and IDs
before it (no ID position attends to a later object).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

KIND_MEMORY, KIND_FUSED, KIND_IMAGE, KIND_OBJECT, KIND_ID = range(5)
NUM_KINDS = 5


@dataclass
class FrameProblem:
    """The inputs of one frame problem (module doc); ``d`` = ``lm_dim``.

    Attributes:
        memory: ``(M, d)`` object tokens of the memory; ``memory_slots`` ``(M,)`` long
            slots in ``[0, K)``; ``memory_gaps`` ``(M,)`` long frames back (>= 1);
            ``memory_fused`` ``(M,)`` bool (a fused token of a long-unseen ID).
        image: ``(G, d)`` image tokens of the frame.
        objects: ``(N, d)`` object tokens, in sequence order.
        id_inputs: ``(N,)`` long tokens at the ID positions (slot or ``<new>`` = K).
        targets: ``(N,)`` long tokens to predict at the object positions (-1: none), or None.
    """

    memory: torch.Tensor
    memory_slots: torch.Tensor
    memory_gaps: torch.Tensor
    memory_fused: torch.Tensor
    image: torch.Tensor
    objects: torch.Tensor
    id_inputs: torch.Tensor
    targets: torch.Tensor | None = None

    @property
    def length(self) -> int:
        return len(self.memory) + len(self.image) + 2 * len(self.objects)


@dataclass
class Batch:
    """Padded problems: ``kinds``, ``slots`` (ID token or slot per position, 0 elsewhere),
    ``gaps``, ``times`` (tau), ``ranks``, ``valid`` ``(B, L)``; ``features`` ``(B, L, d)``
    (token features before the slot / gap / type embeddings); ``object_pos`` ``(B, Nmax)``
    long positions of ``E_j`` (-1: padding); ``targets`` ``(B, Nmax)`` (-1: none)."""

    kinds: torch.Tensor
    slots: torch.Tensor
    gaps: torch.Tensor
    times: torch.Tensor
    ranks: torch.Tensor
    valid: torch.Tensor
    features: torch.Tensor
    object_pos: torch.Tensor
    targets: torch.Tensor


def attention_mask(times: torch.Tensor, ranks: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``(B, L, L)`` bool, True where query ``q`` may attend to key ``k`` (module doc);
    every position may attend to itself (padding included, so no row is empty)."""
    tq, tk = times[:, :, None], times[:, None, :]
    rq, rk = ranks[:, :, None], ranks[:, None, :]
    allowed = ((tk < tq) | ((tk == tq) & (rk <= rq))) & valid[:, None, :]
    eye = torch.eye(times.shape[1], dtype=torch.bool, device=times.device)[None]
    return allowed | eye


def assemble(problems: list[FrameProblem], dim: int, device, dtype) -> Batch:
    """Stack frame problems into one padded :class:`Batch` (module doc for the layout)."""
    b = len(problems)
    length = max((p.length for p in problems), default=0)
    nmax = max((len(p.objects) for p in problems), default=0)
    kinds = torch.zeros(b, length, dtype=torch.long, device=device)
    slots = torch.zeros(b, length, dtype=torch.long, device=device)
    gaps = torch.zeros(b, length, dtype=torch.long, device=device)
    times = torch.zeros(b, length, dtype=torch.long, device=device)
    ranks = torch.zeros(b, length, dtype=torch.long, device=device)
    valid = torch.zeros(b, length, dtype=torch.bool, device=device)
    features = torch.zeros(b, length, dim, dtype=dtype, device=device)
    object_pos = torch.full((b, nmax), -1, dtype=torch.long, device=device)
    targets = torch.full((b, nmax), -1, dtype=torch.long, device=device)
    for i, p in enumerate(problems):
        m, g, n = len(p.memory), len(p.image), len(p.objects)
        if m:
            kinds[i, :m] = torch.where(p.memory_fused.to(device), KIND_FUSED, KIND_MEMORY)
            slots[i, :m] = p.memory_slots.to(device)
            gaps[i, :m] = p.memory_gaps.to(device)
            times[i, :m] = -p.memory_gaps.to(device)
            features[i, :m] = p.memory.to(device, dtype)
        kinds[i, m:m + g] = KIND_IMAGE
        features[i, m:m + g] = p.image.to(device, dtype)
        cur = m + g + torch.arange(2 * n, device=device)
        kinds[i, cur] = torch.tensor([KIND_OBJECT, KIND_ID], device=device).repeat(n)
        ranks[i, cur] = torch.arange(1, 2 * n + 1, device=device)
        features[i, cur[0::2]] = p.objects.to(device, dtype)
        slots[i, cur[1::2]] = p.id_inputs.to(device)
        valid[i, :m + g + 2 * n] = True
        object_pos[i, :n] = cur[0::2]
        if p.targets is not None:
            targets[i, :n] = p.targets.to(device)
    return Batch(kinds, slots, gaps, times, ranks, valid, features, object_pos, targets)
