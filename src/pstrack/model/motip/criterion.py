"""Training losses of the MOTIP arm: detection (L_cls, L_reg) per frame after Hungarian
matching, and identity (L_id) over clips with trajectory augmentation.

**Detection** (per decoder layer, summed over layers when ``aux_loss``): sigmoid focal loss
on every query (target 1 for matched queries, 0 otherwise), summed and divided by the
number of objects = ``L_cls``; ``L_reg`` = ``box_loss`` (``ugl`` / ``giou``, see :mod:`pstrack.model.losses`; boxes
converted to xyxy pixels of the input, S_joint from ``box_scores``; ``l1`` is Deformable
DETR's L1 on image-normalised cxcywh, :func:`detr_l1_loss`) over matched objects that have a box, plus ``lambda_giou`` times the GIoU
loss, each box's term weighted by its S_joint (1 for gt boxes). Objects whose pseudo box failed (score <= 0) are matched by their point and count as
positives for L_cls, with no box regression.

**Identity** (MOTIP): for each clip, the labelled objects (``ids >= 0``) get ID words drawn
at random from the K-word vocabulary, ``id_groups`` times (independent labellings of the
same detections). Each object's matched query embedding in each frame is a trajectory token
(with its word) and a current token (to identify). Augmentation per group:

- *occlusion*: with probability ``traj_occlusion_p`` an object disappears for a random
  span of frames ``[begin, end)`` (its tokens are dropped from history and targets);
- *identity switch*: in each frame, objects picked with probability ``traj_switch_p``
  (at least two) swap their history tokens, so the history carries wrong words there.

A current token in frame ``t >= 1`` must predict its object's word if the history before
``t`` holds a token with that word, else the newborn word K. L_id = cross-entropy,
averaged over supervised tokens (and over ID-decoder layers when ``id_aux_loss``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torchvision.ops import box_convert, sigmoid_focal_loss

from pstrack.errors import PstrackError
from pstrack.model.losses import box_loss, giou_box_loss
from pstrack.model.motip.config import MotipConfig
from pstrack.model.motip.matcher import MatchCosts, hungarian_match, normalise_targets


def detr_l1_loss(pred: torch.Tensor, target: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """Deformable DETR's (and MOTIP's) box L1: ``mean_i sum_k |b_ik - B_ik|`` over ``(N, 4)``
    boxes given as xyxy pixels, compared as cxcywh normalised by the image size ``scale =
    (W, H, W, H)``; float32 scalar (0, still connected to the graph, when N == 0).

    Not :func:`pstrack.model.losses.l1_box_loss`, which divides by the target box's own size
    (the dense detector's convention): for a 20 x 35 pixel box in a 160 x 128 input that term
    is 5-8 times this one, and under ``lambda_reg = 5`` it drowned the classification
    gradient of the box-supervised baseline (scores stayed below the newborn threshold)."""
    if pred.shape[0] == 0:
        return pred.float().sum() * 0.0
    p = box_convert(pred.float(), "xyxy", "cxcywh") / scale
    t = box_convert(target.float(), "xyxy", "cxcywh") / scale
    return (p - t).abs().sum(dim=1).mean()


def match_costs(cfg: MotipConfig) -> MatchCosts:
    """The matcher weights of ``cfg``."""
    return MatchCosts(cfg.match_cost_class, cfg.match_cost_bbox, cfg.match_cost_giou,
                      cfg.match_cost_point, cfg.focal_alpha, cfg.focal_gamma)


def match_layer(logits: torch.Tensor, boxes: torch.Tensor, norm_targets: list[dict],
                costs: MatchCosts) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Hungarian matches of one layer's outputs (``(B, Q, 1)`` logits, ``(B, Q, 4)``
    normalised cxcywh boxes) to ``B`` frames' normalised targets."""
    return [hungarian_match(logits[i, :, 0], boxes[i], norm_targets[i], costs)
            for i in range(len(norm_targets))]


def detection_losses(logits: torch.Tensor, boxes: torch.Tensor, targets: list[dict],
                     norm_targets: list[dict], matches: list[tuple[torch.Tensor, torch.Tensor]],
                     image_size: tuple[int, int], cfg: MotipConfig
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(L_cls, L_reg)`` float32 scalars of one decoder layer over ``B`` frames.

    Args:
        logits, boxes: ``(B, Q, 1)`` and ``(B, Q, 4)`` (normalised cxcywh) outputs.
        targets: per frame the raw dicts (``boxes`` xyxy pixels, ``box_scores``).
        norm_targets: :func:`~pstrack.model.motip.matcher.normalise_targets` of each frame.
        matches: per frame ``(query idx, object idx)``.
        image_size: ``(H, W)`` of the input tensor in pixels.
    """
    b, q, _ = logits.shape
    dev = logits.device
    h, w = image_size
    cls_target = torch.zeros(b, q, dtype=torch.float32, device=dev)
    pred, tgt, scores = [], [], []
    n_obj = 0
    for i, (qi, tj) in enumerate(matches):
        cls_target[i, qi] = 1.0
        n_obj += int(norm_targets[i]["points"].shape[0])
        keep = norm_targets[i]["has_box"][tj]
        if bool(keep.any()):
            pred.append(boxes[i, qi[keep]])
            raw = targets[i]
            tgt.append(torch.as_tensor(raw["boxes"], dtype=torch.float32, device=dev).reshape(-1, 4)[tj[keep]])
            scores.append(torch.as_tensor(raw["box_scores"], dtype=torch.float32, device=dev).reshape(-1)[tj[keep]])
    loss_cls = sigmoid_focal_loss(logits[..., 0].float(), cls_target, cfg.focal_alpha,
                                  cfg.focal_gamma, reduction="sum") / max(n_obj, 1)
    scale = torch.tensor([w, h, w, h], dtype=torch.float32, device=dev)
    if pred:
        pb = box_convert(torch.cat(pred).float(), "cxcywh", "xyxy") * scale
        tb, sc = torch.cat(tgt), torch.cat(scores)
    else:
        pb = boxes.reshape(-1, 4)[:0].float()
        tb, sc = pb.detach(), pb.detach()[:, 0]
    if cfg.box_loss == "l1":
        loss_reg = detr_l1_loss(pb, tb, scale)
    else:
        loss_reg = box_loss(cfg.box_loss, pb, tb, sc, cfg.ugl_eps)
    if cfg.lambda_giou > 0:
        loss_reg = loss_reg + cfg.lambda_giou * giou_box_loss(pb, tb, sc)
    return loss_cls, loss_reg


@dataclass
class IdTokens:
    """Padded ID-decoder problems, one row per (clip, group): see
    :meth:`pstrack.model.motip.id_decoder.IDDecoder.forward` for the inputs; ``targets``
    ``(R, L)`` long ID words to predict (-1: not supervised)."""

    traj_feat: torch.Tensor
    traj_labels: torch.Tensor
    traj_times: torch.Tensor
    traj_valid: torch.Tensor
    cur_feat: torch.Tensor
    cur_times: torch.Tensor
    cur_valid: torch.Tensor
    targets: torch.Tensor


def clip_objects(clip_targets: list[dict], matches: list[tuple[torch.Tensor, torch.Tensor]],
                 max_objects: int) -> tuple[torch.Tensor, list[int]]:
    """Query index ``(T, N)`` (-1 where absent) of each labelled object of one clip in each
    frame, and the objects' ids. Objects are the distinct ``ids >= 0`` of the clip; with more
    than ``max_objects`` a random subset is kept. Raises :class:`PstrackError` when one frame
    holds an id twice."""
    per_frame = []
    ids: set[int] = set()
    for t, (target, (qi, tj)) in enumerate(zip(clip_targets, matches)):
        frame_ids = torch.as_tensor(target.get("ids", torch.full((len(target["points"]),), -1)),
                                    dtype=torch.long).reshape(-1).cpu()
        labelled = frame_ids[frame_ids >= 0]
        if labelled.numel() != labelled.unique().numel():
            raise PstrackError(f"clip frame {t}: an identity appears twice in one frame")
        lookup = {int(frame_ids[j]): int(q) for q, j in zip(qi.tolist(), tj.tolist())
                  if int(frame_ids[j]) >= 0}
        per_frame.append(lookup)
        ids.update(lookup)
    order = sorted(ids)
    if len(order) > max_objects:
        pick = torch.randperm(len(order))[:max_objects].tolist()
        order = [order[i] for i in sorted(pick)]
    index = torch.full((len(clip_targets), len(order)), -1, dtype=torch.long)
    for t, lookup in enumerate(per_frame):
        for n, i in enumerate(order):
            index[t, n] = lookup.get(i, -1)
    return index, order


def occlusion_mask(t: int, n: int, p: float) -> torch.Tensor:
    """``(T, N)`` bool, True where an object is hidden: each object, with probability ``p``,
    over ``[begin, begin + ceil((T - 1 - begin) * u))`` with ``begin`` uniform in
    ``0..T-1`` and ``u`` uniform in [0, 1)."""
    hide = torch.zeros(t, n, dtype=torch.bool)
    for j in torch.nonzero(torch.rand(n) < p).flatten().tolist():
        begin = int(torch.randint(0, t, ()))
        end = begin + math.ceil((t - 1 - begin) * float(torch.rand(())))
        hide[begin:end, j] = True
    return hide


def switch_permutation(t: int, n: int, p: float) -> torch.Tensor:
    """``(T, N)`` long: in frame ``t`` history slot ``j`` takes object ``perm[t, j]``'s
    token; objects picked with probability ``p`` (when at least two) are shuffled among
    themselves, the others keep their own token."""
    perm = torch.arange(n).repeat(t, 1)
    if p <= 0 or n < 2:
        return perm
    for k in range(t):
        picked = torch.nonzero(torch.rand(n) < p).flatten()
        if picked.numel() > 1:
            perm[k, picked] = picked[torch.randperm(picked.numel())]
    return perm


def build_id_tokens(embeddings: torch.Tensor, index: torch.Tensor, num_words: int,
                    groups: int = 1, occlusion_p: float = 0.0, switch_p: float = 0.0
                    ) -> list[dict[str, torch.Tensor]]:
    """The ``groups`` ID problems of one clip (module doc), unpadded.

    Args:
        embeddings: ``(T, Q, d)`` decoder output embeddings of the clip's frames.
        index: ``(T, N)`` query index of each object in each frame (-1: absent),
            ``N <= num_words``.
        num_words: K, the ID vocabulary.
        groups: independent random labellings (each with its own augmentation draw).
        occlusion_p, switch_p: trajectory augmentation probabilities (module doc).

    Returns:
        per group a dict with ``traj_*`` / ``cur_*`` / ``targets`` tensors of length ``T*N``
        (frame-major).
    """
    t_len, n = index.shape
    dev = embeddings.device
    k = num_words
    if n > k:
        raise PstrackError(f"{n} objects in a clip but only {k} ID words")
    present = index >= 0
    feat = embeddings.new_zeros(t_len, n, embeddings.shape[-1])
    if bool(present.any()):
        tt, nn_ = (x.to(dev) for x in torch.nonzero(present, as_tuple=True))
        feat[tt, nn_] = embeddings[tt, index.to(dev)[tt, nn_]]
    times = torch.arange(t_len).repeat_interleave(n)
    problems = []
    for _ in range(groups):
        labels = torch.randperm(k)[:n]
        seen = present & ~occlusion_mask(t_len, n, occlusion_p)
        perm = switch_permutation(t_len, n, switch_p)
        traj_seen = torch.gather(seen, 1, perm)
        rows = torch.arange(t_len)[:, None].expand(-1, n)
        traj_feat = feat[rows.to(dev), perm.to(dev)]
        before = torch.cumsum(traj_seen.long(), 0) - traj_seen.long()       # tokens before t
        born = before > 0
        target = torch.where(born, labels[None, :].expand(t_len, -1), torch.full_like(perm, k))
        supervised = seen.clone()
        supervised[0] = False
        target = torch.where(supervised, target, torch.full_like(target, -1))
        problems.append({
            "traj_feat": traj_feat.reshape(t_len * n, -1),
            "traj_labels": labels.repeat(t_len).to(dev),
            "traj_times": times.to(dev),
            "traj_valid": traj_seen.reshape(-1).to(dev),
            "cur_feat": feat.reshape(t_len * n, -1),
            "cur_times": times.to(dev),
            "cur_valid": seen.reshape(-1).to(dev),
            "targets": target.reshape(-1).to(dev),
        })
    return problems


def pad_problems(problems: list[dict[str, torch.Tensor]], feature_dim: int,
                 device: torch.device, dtype: torch.dtype) -> IdTokens:
    """Stack ID problems of different lengths into an :class:`IdTokens` batch (padding is
    invalid and unsupervised)."""
    r = len(problems)
    length = max((p["cur_times"].shape[0] for p in problems), default=0)
    out = IdTokens(
        traj_feat=torch.zeros(r, length, feature_dim, device=device, dtype=dtype),
        traj_labels=torch.zeros(r, length, dtype=torch.long, device=device),
        traj_times=torch.zeros(r, length, dtype=torch.long, device=device),
        traj_valid=torch.zeros(r, length, dtype=torch.bool, device=device),
        cur_feat=torch.zeros(r, length, feature_dim, device=device, dtype=dtype),
        cur_times=torch.full((r, length), -1, dtype=torch.long, device=device),
        cur_valid=torch.zeros(r, length, dtype=torch.bool, device=device),
        targets=torch.full((r, length), -1, dtype=torch.long, device=device))
    for i, p in enumerate(problems):
        m = p["cur_times"].shape[0]
        for name in ("traj_feat", "traj_labels", "traj_times", "traj_valid", "cur_feat",
                     "cur_times", "cur_valid", "targets"):
            getattr(out, name)[i, :m] = p[name].to(getattr(out, name).dtype)
    return out


def id_cross_entropy(logits: list[torch.Tensor], targets: torch.Tensor, aux: bool) -> torch.Tensor:
    """Mean cross-entropy of the ID logits (per layer ``(R, L, K + 1)``) against ``targets``
    ``(R, L)`` (-1 ignored), averaged over layers when ``aux`` else the last layer only;
    float32 scalar (0, still connected to the graph, when nothing is supervised)."""
    used = logits if aux else logits[-1:]
    keep = targets >= 0
    if not bool(keep.any()):
        return sum(x.float().sum() * 0.0 for x in used)
    losses = [torch.nn.functional.cross_entropy(x[keep].float(), targets[keep]) for x in used]
    return sum(losses) / len(losses)


def frame_targets(targets: list[dict], image_size: tuple[int, int], device) -> list[dict]:
    """:func:`~pstrack.model.motip.matcher.normalise_targets` of each frame."""
    return [normalise_targets(t, image_size, device) for t in targets]
