"""Transformer parts shared by the ViT encoder and the predictor: fused multi-head attention and an MLP."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class Attention(nn.Module):
    """Multi-head self-attention through `F.scaled_dot_product_attention` (flash / memory-efficient kernels).

    Args:
        dim: Token width.
        num_heads: Attention heads.
        head_dim: Width per head; the inner width `num_heads * head_dim` may differ from `dim`.
        qkv_bias: Bias on the fused q, k, v projection (ViT: yes; LeWM predictor: no).
        causal: Token i attends to tokens <= i only (the predictor runs over time).
        attn_drop: Dropout on the attention weights (training only).
        proj_drop: Dropout after the output projection.
    """

    def __init__(
        self,
        dim: int,
        num_heads: int,
        head_dim: int,
        qkv_bias: bool = True,
        causal: bool = False,
        attn_drop: float = 0.0,
        proj_drop: float = 0.0,
    ):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = head_dim
        self.causal = causal
        self.attn_drop = attn_drop
        inner = num_heads * head_dim
        self.qkv = nn.Linear(dim, 3 * inner, bias=qkv_bias)
        self.proj = nn.Linear(inner, dim)
        self.proj_drop = nn.Dropout(proj_drop)

    def forward(self, x: Tensor) -> Tensor:
        B, L, _ = x.shape
        qkv = self.qkv(x).view(B, L, 3, self.num_heads, self.head_dim)  # (B, L, 3, h, hd)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # each (B, h, L, hd)
        x = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.attn_drop if self.training else 0.0, is_causal=self.causal
        )  # (B, h, L, hd)
        x = x.transpose(1, 2).reshape(B, L, self.num_heads * self.head_dim)  # (B, L, inner)
        return self.proj_drop(self.proj(x))

    def reference_forward(self, x: Tensor) -> Tensor:
        """The same attention written out (softmax(q k^T / sqrt(d)) v), to test the fused path against."""
        B, L, _ = x.shape
        q, k, v = self.qkv(x).view(B, L, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        scores = q @ k.transpose(-2, -1) / self.head_dim**0.5  # (B, h, L, L)
        if self.causal:
            future = torch.ones(L, L, dtype=torch.bool, device=x.device).triu(1)
            scores = scores.masked_fill(future, float("-inf"))
        x = (scores.softmax(-1) @ v).transpose(1, 2).reshape(B, L, -1)
        return self.proj(x)


class Mlp(nn.Module):
    """fc1 -> GELU -> dropout -> fc2 -> dropout; `linear` builds fc1/fc2 (the predictor passes RepLinear)."""

    def __init__(self, dim: int, hidden_dim: int, drop: float = 0.0, linear: type[nn.Linear] | None = None, **linear_kwargs):
        super().__init__()
        linear = linear or nn.Linear
        self.fc1 = linear(dim, hidden_dim, **linear_kwargs)
        self.act = nn.GELU()
        self.drop1 = nn.Dropout(drop)
        self.fc2 = linear(hidden_dim, dim, **linear_kwargs)
        self.drop2 = nn.Dropout(drop)

    def forward(self, x: Tensor) -> Tensor:
        return self.drop2(self.fc2(self.drop1(self.act(self.fc1(x)))))


def init_transformer_weights_(module: nn.Module, *embeddings: nn.Parameter, std: float = 0.02) -> None:
    """The general init rule (ViT / timm): truncated normal `std` for every linear weight and the given
    embeddings, zero biases. Callers apply their named exceptions (zero-init, low-rank branches) after it."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    for embedding in embeddings:
        nn.init.trunc_normal_(embedding, std=std)
