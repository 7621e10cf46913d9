"""Transformer parts shared by the ViT encoder and the predictor: multi-head attention and an MLP."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class Attention(nn.Module):
    """Multi-head self-attention, softmax(q k^T / sqrt(hd)) v.

    It runs through `F.scaled_dot_product_attention` (flash / memory-efficient kernels), except when a CPU
    pass needs gradients: there the explicit product is faster, because PyTorch's CPU flash kernel takes 1.5x
    (fp32) to 5x (bf16) as long for forward + backward as two batched matmuls and a softmax (measured at
    ViT-Tiny's shapes, benchmarks/RESULTS.md), and at these lengths (257 tokens at most) the (L, L) score
    matrix is small. Without gradients (evaluation, the depth teacher) the flash kernel is the faster one.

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

    def forward(self, x: Tensor, num_queries: int | None = None) -> Tensor:
        """(B, L, dim) -> (B, Lq, dim), Lq = num_queries or L.

        `num_queries` computes the output of the first Lq tokens only (every token still serves as key and
        value): the encoder reads nothing but the CLS token of its last block. Non-causal only.
        """
        B, L, _ = x.shape
        h, hd = self.num_heads, self.head_dim
        q, k, v = self.qkv(x).view(B, L, 3, h, hd).permute(2, 0, 3, 1, 4).unbind(0)  # each (B, h, L, hd)
        if num_queries is not None:
            # Queries of the first Lq tokens only. The projection still runs over all L tokens: slicing the weight
            # instead (w[inner:] for k, v) saves 0.6 % of the encoder's FLOPs, but inductor's C++ GEMM template
            # computes a linear whose weight is such an offset view wrongly on AVX2 CPUs (torch 2.11,
            # max_autotune + freezing: the compiled frame step was off by 0.04, a lone linear by 3.4).
            assert not self.causal, "num_queries is for the encoder's last block (non-causal)"
            q = q[:, :, :num_queries]  # (B, h, Lq, hd)
        drop = self.attn_drop if self.training else 0.0
        if x.device.type == "cuda" or not torch.is_grad_enabled():
            out = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=self.causal)  # (B, h, Lq, hd)
        else:
            out = self._explicit(q, k, v, drop)  # (B, h, Lq, hd)
        out = out.transpose(1, 2).reshape(B, q.shape[2], h * hd)  # (B, Lq, inner)
        return self.proj_drop(self.proj(out))

    def _explicit(self, q: Tensor, k: Tensor, v: Tensor, drop: float) -> Tensor:
        """softmax(q k^T / sqrt(hd)) v as two batched matmuls: (B, h, Lq, hd), (B, h, L, hd) x 2 -> (B, h, Lq, hd)."""
        scores = (q * self.head_dim**-0.5) @ k.transpose(-2, -1)  # (B, h, Lq, L)
        if self.causal:
            L = k.shape[2]
            future = torch.ones(L, L, dtype=torch.bool, device=q.device).triu(1)
            scores = scores.masked_fill(future, float("-inf"))
        weights = scores.softmax(-1)
        if drop:
            weights = F.dropout(weights, drop)
        return weights.to(v.dtype) @ v

    def reference_forward(self, x: Tensor) -> Tensor:
        """The library's fused kernel (`F.scaled_dot_product_attention`) on any device, to test against."""
        B, L, _ = x.shape
        q, k, v = self.qkv(x).view(B, L, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4).unbind(0)
        x = F.scaled_dot_product_attention(q, k, v, is_causal=self.causal).transpose(1, 2).reshape(B, L, -1)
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
