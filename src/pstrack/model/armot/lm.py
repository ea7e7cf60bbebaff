"""The language model of the AR-MOT arm: a causal decoder-only transformer over token
embeddings, swappable.

Interface (both kinds): ``lm(inputs (B, L, dim), allowed (B, L, L) bool, positions (B, L)
long) -> (B, L, dim)`` hidden states, where ``allowed[b, q, k]`` says that position ``q``
may attend to position ``k`` (the sequence's causal-and-time mask,
:mod:`pstrack.model.armot.sequence`) and ``positions`` are the position ids of RoPE / the
LM's own position encoding. The arm passes the sequence's ranks: 0 for every memory and
image token (sets, told apart by their gap and type embeddings), ``1, 2, ...`` along the
current frame's objects and IDs, so that a memory token's rotary phase relative to ``E_j``
does not depend on where the set happened to put it.

- :class:`ScratchLM` (default): pre-norm transformer blocks with rotary position embedding
  (RoPE) on queries and keys, GELU FFN, trained from scratch.
- :class:`HuggingFaceLM`: any causal LM of Hugging Face ``transformers`` from a **local**
  folder (``local_files_only=True``; nothing is downloaded), fed ``inputs_embeds`` and a 4-D
  additive mask, read off its last hidden state; linear bridges when its hidden size is not
  ``dim``; optionally LoRA adapters through ``peft`` (base weights frozen). Needs the
  ``armot-hf`` extra (``transformers``, ``peft``).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from pstrack.errors import PstrackError


def rope_tables(positions: torch.Tensor, head_dim: int, base: float, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``(cos, sin)`` ``(B, 1, L, head_dim)`` rotary tables of ``(B, L)`` position ids."""
    inv = 1.0 / (base ** (torch.arange(0, head_dim, 2, device=positions.device, dtype=torch.float32) / head_dim))
    ang = positions.float()[..., None] * inv
    ang = torch.cat([ang, ang], -1)[:, None]
    return ang.cos().to(dtype), ang.sin().to(dtype)


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate ``(B, H, L, D)`` by position (the half-split convention)."""
    half = x.shape[-1] // 2
    rotated = torch.cat([-x[..., half:], x[..., :half]], -1)
    return x * cos + rotated * sin


class Block(nn.Module):
    """``x + attn(norm(x))``, then ``x + ffn(norm(x))``; attention with RoPE and a bool mask."""

    def __init__(self, dim: int, heads: int, ffn_ratio: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.qkv, self.out = nn.Linear(dim, 3 * dim), nn.Linear(dim, dim)
        self.ffn = nn.Sequential(nn.Linear(dim, ffn_ratio * dim), nn.GELU(), nn.Linear(ffn_ratio * dim, dim))
        self.dropout = dropout

    def forward(self, x, allowed, cos, sin):
        b, length, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, length, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        q, k = apply_rope(q, cos, sin), apply_rope(k, cos, sin)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed[:, None],
                                           dropout_p=self.dropout if self.training else 0.0)
        x = x + self.out(a.transpose(1, 2).reshape(b, length, d))
        return x + F.dropout(self.ffn(self.norm2(x)), self.dropout, self.training)


class ScratchLM(nn.Module):
    """The default LM: ``layers`` blocks of width ``dim`` (module doc)."""

    def __init__(self, dim: int, layers: int, heads: int, ffn_ratio: int = 4, dropout: float = 0.0,
                 rope_base: float = 10000.0):
        super().__init__()
        self.heads, self.rope_base = heads, rope_base
        self.blocks = nn.ModuleList(Block(dim, heads, ffn_ratio, dropout) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)

    def forward(self, inputs: torch.Tensor, allowed: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        cos, sin = rope_tables(positions, inputs.shape[-1] // self.heads, self.rope_base, inputs.dtype)
        x = inputs
        for block in self.blocks:
            x = block(x, allowed, cos, sin)
        return self.norm(x)


class HuggingFaceLM(nn.Module):
    """A local Hugging Face causal LM as the AR-MOT language model (module doc)."""

    def __init__(self, path: str | Path, dim: int, lora_r: int = 0, lora_alpha: float = 16.0,
                 lora_dropout: float = 0.05, lora_targets: tuple[str, ...] = ("q_proj", "v_proj")):
        super().__init__()
        path = Path(path)
        if not path.is_dir():
            raise PstrackError("lm_path must be a local folder holding a Hugging Face causal LM "
                               "(nothing is downloaded)", path)
        try:
            from transformers import AutoModelForCausalLM
        except ImportError:
            raise PstrackError("lm_path needs the 'armot-hf' extra: pip install 'pstrack[armot-hf]'") from None
        try:
            model = AutoModelForCausalLM.from_pretrained(str(path), local_files_only=True,
                                                         torch_dtype=torch.float32)
        except (OSError, ValueError) as exc:
            raise PstrackError(f"cannot load a causal LM: {exc}".splitlines()[0], path) from None
        hidden = int(model.config.hidden_size)
        if lora_r:
            try:
                from peft import LoraConfig, get_peft_model
            except ImportError:
                raise PstrackError("lora_r needs peft (the 'armot-hf' extra)") from None
            model = get_peft_model(model, LoraConfig(r=lora_r, lora_alpha=lora_alpha,
                                                     lora_dropout=lora_dropout,
                                                     target_modules=list(lora_targets)))
        self.model = model
        self.bridge_in = nn.Identity() if hidden == dim else nn.Linear(dim, hidden)
        self.bridge_out = nn.Identity() if hidden == dim else nn.Linear(hidden, dim)

    def forward(self, inputs: torch.Tensor, allowed: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        x = self.bridge_in(inputs)
        mask = torch.zeros(allowed.shape, dtype=x.dtype, device=x.device)
        mask = mask.masked_fill(~allowed, torch.finfo(x.dtype).min)[:, None]
        out = self.model(inputs_embeds=x, attention_mask=mask, position_ids=positions,
                         output_hidden_states=True, use_cache=False)
        return self.bridge_out(out.hidden_states[-1])


def build_lm(cfg) -> nn.Module:
    """The LM an :class:`~pstrack.model.armot.config.ArmotConfig` asks for."""
    if cfg.lm_path is None:
        return ScratchLM(cfg.lm_dim, cfg.lm_layers, cfg.lm_heads, cfg.lm_ffn_ratio, cfg.lm_dropout,
                         cfg.rope_base)
    return HuggingFaceLM(cfg.lm_path, cfg.lm_dim, cfg.lora_r, cfg.lora_alpha, cfg.lora_dropout,
                         cfg.lora_targets)
