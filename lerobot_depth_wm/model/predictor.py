"""LeWM's predictor: a causal transformer over time with per-step AdaLN-zero action conditioning.

One token per frame (the frame's latent), a learned positional embedding over the N history positions,
causal attention (position i sees frames <= i and predicts frame i+1), a final LayerNorm and its own
BatchNorm projector. Conditioning follows DiT's AdaLN-zero, except that DiT conditions on one vector per
sample (B, D) while LeWM conditions every token on its own step's action embedding (B, N, D).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from lerobot_depth_wm.model.layers import Attention, Mlp, init_transformer_weights_
from lerobot_depth_wm.model.projector import Projector
from lerobot_depth_wm.model.replinear import RepLinear


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale) + shift


class PredictorBlock(nn.Module):
    """AdaLN-zero block. As in LeWM's released code (which the paper's checkpoints used), the attention and
    MLP sub-blocks start with their own learnable LayerNorm after the modulation; that second norm partly
    undoes the shift/scale, but reproducing the reference model comes first.

    Args:
        dim: Token width (192).
        num_heads / head_dim: Attention heads and their width (16 x 64).
        mlp_dim: MLP width (2048); fc1 and fc2 are RepLinear layers with `rank` / `scale`.
        drop: Dropout (0.1).
    """

    def __init__(self, dim: int, num_heads: int, head_dim: int, mlp_dim: int, drop: float, rank: int, scale: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn_norm = nn.LayerNorm(dim)
        self.attn = Attention(dim, num_heads, head_dim, qkv_bias=False, causal=True, attn_drop=drop, proj_drop=drop)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp_norm = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, mlp_dim, drop=drop, linear=RepLinear, rank=rank, scale=scale)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))

    def forward(self, x: Tensor, c: Tensor) -> Tensor:
        # x, c: (B, N, dim); one conditioning vector per token / time step.
        shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp = self.adaLN_modulation(c).chunk(6, dim=-1)
        x = x + gate_msa * self.attn(self.attn_norm(modulate(self.norm1(x), shift_msa, scale_msa)))
        x = x + gate_mlp * self.mlp(self.mlp_norm(modulate(self.norm2(x), shift_mlp, scale_mlp)))
        return x


class Predictor(nn.Module):
    """(B, n, D) latents + (B, n, D) conditioning -> (B, n, D) predicted next latents, n <= max_len.

    Args:
        dim: Latent / token width D (192).
        depth: Blocks (6).
        num_heads, head_dim, mlp_dim, drop: Block shape (16, 64, 2048, 0.1).
        max_len: History size N (positional embedding length, 3).
        projector_hidden_dim: Hidden width of the output projector (2048).
        rank, scale: RepLinear branch on every MLP up/down projection (16, 1.0; rank 0 = none).
    """

    def __init__(
        self,
        dim: int,
        depth: int,
        num_heads: int,
        head_dim: int,
        mlp_dim: int,
        drop: float,
        max_len: int,
        projector_hidden_dim: int,
        rank: int = 0,
        scale: float = 1.0,
    ):
        super().__init__()
        self.max_len = max_len
        self.pos_embed = nn.Parameter(torch.zeros(1, max_len, dim))
        self.blocks = nn.ModuleList(
            PredictorBlock(dim, num_heads, head_dim, mlp_dim, drop, rank, scale) for _ in range(depth)
        )
        self.norm = nn.LayerNorm(dim)
        self.projector = Projector(dim, projector_hidden_dim, dim)
        self.init_weights()

    def init_weights(self) -> None:
        init_transformer_weights_(self, self.pos_embed)
        # AdaLN-zero (DiT): zero modulation, so gates are 0 and every block starts as the identity.
        for block in self.blocks:
            nn.init.zeros_(block.adaLN_modulation[-1].weight)
            nn.init.zeros_(block.adaLN_modulation[-1].bias)
        # RepLinear: A Kaiming, B = 0, so the branches start as the zero function.
        for m in self.modules():
            if isinstance(m, RepLinear):
                m.reset_branch()

    def forward(self, z: Tensor, c: Tensor, mask: Tensor | None = None) -> Tensor:
        """mask: (B, n) bool, positions whose output is trained (BatchNorm statistics from these only)."""
        n = z.shape[1]
        x = z + self.pos_embed[:, :n].to(z.dtype)  # (B, n, D)
        for block in self.blocks:
            x = block(x, c)
        return self.projector(self.norm(x), mask=mask)  # (B, n, D)
