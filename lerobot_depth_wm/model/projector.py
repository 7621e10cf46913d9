"""LeWM's projector: Linear -> BatchNorm1d -> GELU -> Linear, applied per frame.

BatchNorm is what lets SIGReg act: the ViT's final LayerNorm alone blocks it (LeWM, section 3).
"""

from __future__ import annotations

import torch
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

    def forward(self, x: Tensor, update_stats: bool = True, mask: Tensor | None = None) -> Tensor:
        """
        Args:
            x: (..., in_dim).
            update_stats: In training, move BatchNorm's running averages (False for the stop-gradient
                depth branch: it is normalised with its own batch statistics, the averages stay RGB's).
            mask: (...) bool, True for real rows; in training the batch statistics come from these rows
                only, so padded frames cannot leak into the other frames' latents.
        """
        lead = x.shape[:-1]
        h = self.fc1(x.reshape(-1, x.shape[-1]))  # (n, hidden)
        if not self.training or (mask is None and update_stats):
            h = self.norm(h)
        else:
            h = self._masked_batch_norm(h, None if mask is None else mask.reshape(-1), update_stats)
        return self.fc2(self.act(h)).reshape(*lead, -1)

    def _masked_batch_norm(self, h: Tensor, mask: Tensor | None, update_stats: bool) -> Tensor:
        bn = self.norm
        hf = h.float()
        rows = hf if mask is None else hf[mask]  # (n_valid, hidden)
        if rows.shape[0] < 2:
            rows = hf  # nothing to estimate from: fall back to all rows
        mean, var = rows.mean(0), rows.var(0, unbiased=False)
        out = (hf - mean) * torch.rsqrt(var + bn.eps) * bn.weight.float() + bn.bias.float()
        if update_stats:
            with torch.no_grad():
                n = rows.shape[0]
                bn.running_mean.lerp_(mean.detach(), bn.momentum)
                bn.running_var.lerp_(var.detach() * n / max(n - 1, 1), bn.momentum)  # unbiased, as BatchNorm1d
                bn.num_batches_tracked += 1
        return out.to(h.dtype)
