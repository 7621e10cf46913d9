"""LeWM's projector: Linear -> BatchNorm1d -> GELU -> Linear, applied per frame.

BatchNorm is what lets SIGReg act: the ViT's final LayerNorm alone blocks it (LeWM, section 3).
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn


class Projector(nn.Module):
    """(..., in_dim) -> (..., out_dim); BatchNorm statistics over all leading dimensions (e.g. B*T frames).

    Args:
        in_dim: Input width (ViT 192, DINOv2 its hidden size).
        hidden_dim: Hidden width (2048).
        out_dim: Latent width D (192).
    """

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden_dim)
        self.norm = nn.BatchNorm1d(hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, out_dim)

    def forward(self, x: Tensor, update_stats: bool = True) -> Tensor:
        """`update_stats=False` normalises a training batch with its own statistics without moving the
        running averages (used for the stop-gradient depth branch)."""
        lead = x.shape[:-1]
        h = self.fc1(x.reshape(-1, x.shape[-1]))  # (n, hidden)
        if self.training and not update_stats:
            h = F.batch_norm(h, None, None, self.norm.weight, self.norm.bias, training=True, eps=self.norm.eps)
        else:
            h = self.norm(h)
        return self.fc2(self.act(h)).reshape(*lead, -1)
