"""Action encoder: one action block per model step -> one conditioning vector per step (LeWM).

A block is the f raw (z-scored) actions between two model frames, concatenated: (B, N, f*A). Per step:
Linear(f*A -> 10) -> Linear(10 -> 768) -> SiLU -> Linear(768 -> 192).
"""

from __future__ import annotations

from torch import Tensor, nn


class ActionEncoder(nn.Module):
    """(B, N, in_dim) -> (B, N, out_dim), applied to each step independently.

    Args:
        in_dim: f * A (frameskip x action dim), or the state dim for the optional state encoder.
        embed_dim: Width of the first linear (10).
        mlp_dim: Hidden width of the MLP (768).
        out_dim: Conditioning width = predictor width (192).
    """

    def __init__(self, in_dim: int, embed_dim: int, mlp_dim: int, out_dim: int):
        super().__init__()
        self.embed = nn.Linear(in_dim, embed_dim)
        self.fc1 = nn.Linear(embed_dim, mlp_dim)
        self.act = nn.SiLU()
        self.fc2 = nn.Linear(mlp_dim, out_dim)

    def forward(self, actions: Tensor) -> Tensor:
        return self.fc2(self.act(self.fc1(self.embed(actions))))
