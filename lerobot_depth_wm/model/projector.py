"""LeWM's projector: Linear -> BatchNorm1d -> GELU -> Linear, applied per frame.

BatchNorm is what lets SIGReg act: the ViT's final LayerNorm alone blocks it (LeWM, section 3).
With `global_stats` (sigreg_scope="global") its training statistics are those of the global batch of all
data-parallel ranks, as one process would compute them on that batch; otherwise each rank's own.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lerobot_depth_wm.common.distributed import all_reduce_sum, world_size


class Projector(nn.Module):
    """(..., in_dim) -> (..., out_dim); BatchNorm statistics over all leading dimensions (e.g. B*T frames).

    Args:
        in_dim: Input width (ViT 192, DINOv2 its hidden size).
        hidden_dim: Hidden width (2048).
        out_dim: Latent width D (192).
        global_stats: Under multi-process training, BatchNorm statistics over all ranks' rows.
    """

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int, global_stats: bool = False):
        super().__init__()
        self.global_stats = global_stats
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
        if self.training and self.global_stats and world_size() > 1:
            h = self._global_batch_norm(h, None if mask is None else mask.reshape(-1), update_stats)
        elif not self.training or (mask is None and update_stats):
            h = self.norm(h)
        else:
            h = self._masked_batch_norm(h, None if mask is None else mask.reshape(-1), update_stats)
        return self.fc2(self.act(h)).reshape(*lead, -1)

    def normalize(self, h: Tensor, mean: Tensor, var: Tensor) -> Tensor:
        """(n, hidden) -> (n, hidden) float32: BatchNorm's affine normalisation with the given statistics
        (mean, biased var), e.g. a training set's to encode held-out frames as the model's batches were."""
        bn = self.norm
        return (h.float() - mean) * torch.rsqrt(var + bn.eps) * bn.weight.float() + bn.bias.float()

    def _masked_batch_norm(self, h: Tensor, mask: Tensor | None, update_stats: bool) -> Tensor:
        bn = self.norm
        hf = h.float()
        rows = hf if mask is None else hf[mask]  # (n_valid, hidden)
        if rows.shape[0] < 2:
            rows = hf  # nothing to estimate from: fall back to all rows
        mean, var = rows.mean(0), rows.var(0, unbiased=False)
        out = self.normalize(hf, mean, var)
        if update_stats:
            with torch.no_grad():
                n = rows.shape[0]
                bn.running_mean.lerp_(mean.detach(), bn.momentum)
                bn.running_var.lerp_(var.detach() * n / max(n - 1, 1), bn.momentum)  # unbiased, as BatchNorm1d
                bn.num_batches_tracked += 1
        return out.to(h.dtype)

    def _global_batch_norm(self, h: Tensor, mask: Tensor | None, update_stats: bool) -> Tensor:
        """`_masked_batch_norm` with mean and variance over the real rows of every rank (two passes)."""
        bn = self.norm
        hf = h.float()
        w = hf.new_ones(hf.shape[0], 1) if mask is None else mask.to(hf.dtype)[:, None]  # (n, 1)
        count = w.sum().detach().clone()
        torch.distributed.all_reduce(count)
        if count < 2:  # nothing to estimate from: fall back to all rows
            w = hf.new_ones(hf.shape[0], 1)
            count = w.sum().clone()
            torch.distributed.all_reduce(count)
        mean = all_reduce_sum((w * hf).sum(0)) / count  # (hidden,)
        var = all_reduce_sum((w * (hf - mean).square()).sum(0)) / count  # (hidden,), biased
        out = self.normalize(hf, mean, var)
        if update_stats:
            with torch.no_grad():
                n = count.item()
                bn.running_mean.lerp_(mean.detach(), bn.momentum)
                bn.running_var.lerp_(var.detach() * n / max(n - 1, 1), bn.momentum)  # unbiased, as BatchNorm1d
                bn.num_batches_tracked += 1
        return out.to(h.dtype)
