"""MOTIP's identity part (Gao et al., "Multiple Object Tracking as ID Prediction", CVPR 2025),
written from its paper's design: tracking as in-context ID prediction.

A clip's objects get **ID words**: labels drawn at random from a vocabulary of ``K`` words
(word ``K`` is the extra *newborn* word). Each past detection of a trajectory is a token
``[adapter(embedding), word_embed(its label)]``; each current detection is a token
``[embedding, word_embed(newborn)]``. The ID decoder lets the current tokens

1. attend to each other within their frame (self-attention; from the second layer on),
2. attend to the trajectory tokens of **earlier** frames only (causal time mask), with a
   learned per-head bias on the attention logits for each time gap ``t_cur - t_traj``
   (relative temporal encoding),
3. pass an FFN,

and reads the ID word of each current token off the ID-word channels with a linear
classifier over the ``K + 1`` words: "this detection continues the trajectory labelled
``k``", or "it is new". Labels are arbitrary per clip (drawn again for every clip and
group), so the decoder learns to *match* rather than to *recognise* identities.

Every attention has an always-open zero key (value 0, logit 0), so a token with nothing
to look at (the first frame, or no history) gets a zero update instead of a NaN.

Shapes: batches of ``B`` independent problems; trajectory tokens ``(B, Lk)``, current
tokens ``(B, Lq)``; times are integer frame indices of a common clock (larger = later).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class GeluFFN(nn.Module):
    """``norm(x + W2 gelu(W1 x))``."""

    def __init__(self, dim: int, ratio: int):
        super().__init__()
        self.lin1, self.lin2 = nn.Linear(dim, dim * ratio), nn.Linear(dim * ratio, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x + self.lin2(F.gelu(self.lin1(x))))


class TrajectoryAdapter(nn.Module):
    """Trajectory modelling: two residual GELU FFN blocks that adapt the detector's output
    embeddings ``(..., dim)`` into trajectory features ``(..., dim)``."""

    def __init__(self, dim: int, ratio: int = 2):
        super().__init__()
        self.block1, self.block2 = GeluFFN(dim, ratio), GeluFFN(dim, ratio)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block2(self.block1(x))


class BiasedAttention(nn.Module):
    """Multi-head attention with an additive logit bias ``(B, H, Lq, Lk)`` (``-inf`` closes a
    pair) and an always-open zero key / value."""

    def __init__(self, dim: int, n_heads: int):
        super().__init__()
        self.n_heads = n_heads
        self.q, self.k, self.v, self.o = (nn.Linear(dim, dim) for _ in range(4))

    def forward(self, query: torch.Tensor, key: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        b, lq, d = query.shape
        lk = key.shape[1]
        h = self.n_heads
        q = self.q(query).view(b, lq, h, d // h).transpose(1, 2)
        k = self.k(key).view(b, lk, h, d // h).transpose(1, 2)
        v = self.v(key).view(b, lk, h, d // h).transpose(1, 2)
        k = torch.cat([k, k.new_zeros(b, h, 1, d // h)], dim=2)
        v = torch.cat([v, v.new_zeros(b, h, 1, d // h)], dim=2)
        bias = torch.cat([bias.to(q.dtype), bias.new_zeros(b, h, lq, 1).to(q.dtype)], dim=3)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        return self.o(out.transpose(1, 2).reshape(b, lq, d))


class IDDecoder(nn.Module):
    """The ID decoder (module doc).

    Args:
        feature_dim: channels of the detection embeddings.
        id_dim: channels of the ID words.
        num_layers: decoder layers (each predicts ID logits; the first has no self-attention).
        head_dim: channels per attention head (heads = (feature_dim + id_dim) / head_dim).
        ffn_ratio: FFN width over the token width.
        num_words: K, the ID vocabulary (the newborn word is index K).
        rel_pe_length: time gaps ``0..rel_pe_length-1`` get their own bias (larger gaps
            share the last one).
    """

    def __init__(self, feature_dim: int, id_dim: int, num_layers: int, head_dim: int,
                 ffn_ratio: int, num_words: int, rel_pe_length: int):
        super().__init__()
        dim = feature_dim + id_dim
        self.feature_dim, self.id_dim, self.num_words = feature_dim, id_dim, num_words
        self.n_heads = dim // head_dim
        self.rel_pe_length = rel_pe_length
        self.adapter = TrajectoryAdapter(feature_dim, ffn_ratio)
        self.word_embed = nn.Embedding(num_words + 1, id_dim)
        self.classifier = nn.Linear(id_dim, num_words + 1, bias=False)
        self.rel_bias = nn.Parameter(torch.zeros(num_layers, rel_pe_length, self.n_heads))
        self.self_attn = nn.ModuleList(BiasedAttention(dim, self.n_heads) for _ in range(num_layers - 1))
        self.self_norm = nn.ModuleList(nn.LayerNorm(dim) for _ in range(num_layers - 1))
        self.cross_attn = nn.ModuleList(BiasedAttention(dim, self.n_heads) for _ in range(num_layers))
        self.cross_norm = nn.ModuleList(nn.LayerNorm(dim) for _ in range(num_layers))
        self.ffn = nn.ModuleList(GeluFFN(dim, ffn_ratio) for _ in range(num_layers))
        for name, p in self.named_parameters():
            if p.dim() > 1 and name != "rel_bias":
                nn.init.xavier_uniform_(p)

    @property
    def newborn(self) -> int:
        """Index of the newborn word (= K)."""
        return self.num_words

    def forward(self, traj_feat: torch.Tensor, traj_labels: torch.Tensor, traj_times: torch.Tensor,
                traj_valid: torch.Tensor, cur_feat: torch.Tensor, cur_times: torch.Tensor,
                cur_valid: torch.Tensor) -> list[torch.Tensor]:
        """ID logits of the current tokens, one ``(B, Lq, K + 1)`` tensor per layer (last =
        final).

        Args:
            traj_feat: ``(B, Lk, feature_dim)`` raw detection embeddings of the history
                (the adapter is applied here).
            traj_labels: ``(B, Lk)`` long ID words in ``[0, K)``.
            traj_times, cur_times: ``(B, Lk)`` / ``(B, Lq)`` long frame indices.
            traj_valid, cur_valid: bool, False for padding (and occluded history tokens).
            cur_feat: ``(B, Lq, feature_dim)`` embeddings of the detections to identify.
        """
        b, lq = cur_feat.shape[:2]
        traj = torch.cat([self.adapter(traj_feat),
                          self.word_embed(traj_labels.clamp(0, self.num_words))], dim=-1)
        newborn = torch.full((b, lq), self.num_words, dtype=torch.long, device=cur_feat.device)
        x = torch.cat([cur_feat, self.word_embed(newborn).to(cur_feat.dtype)], dim=-1)
        neg = float("-inf")
        same = (cur_times[:, :, None] == cur_times[:, None, :]) & cur_valid[:, None, :]
        self_bias = torch.zeros(same.shape, dtype=x.dtype, device=x.device).masked_fill(~same, neg)
        self_bias = self_bias[:, None].expand(-1, self.n_heads, -1, -1)
        gap = cur_times[:, :, None] - traj_times[:, None, :]                  # (B, Lq, Lk)
        open_ = (gap > 0) & traj_valid[:, None, :]
        gap_idx = gap.clamp(0, self.rel_pe_length - 1)
        closed = torch.zeros(open_.shape, dtype=x.dtype, device=x.device).masked_fill(~open_, neg)
        logits = []
        for i in range(len(self.cross_attn)):
            if i > 0:
                x = self.self_norm[i - 1](x + self.self_attn[i - 1](x, x, self_bias))
            rel = self.rel_bias[i].to(x.dtype)[gap_idx].permute(0, 3, 1, 2)    # (B, H, Lq, Lk)
            x = self.cross_norm[i](x + self.cross_attn[i](x, traj, rel + closed[:, None]))
            x = self.ffn[i](x)
            logits.append(self.classifier(x[..., self.feature_dim:]))
        return logits
