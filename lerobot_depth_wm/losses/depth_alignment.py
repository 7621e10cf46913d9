"""Depth alignment (seed paper): pull each RGB latent toward the stop-gradient latent of its depth map.

L_depth = 1 - cos(f(x_rgb), sg[f(x_depth)]) with f the SAME encoder + projector; the depth branch is a
teacher, so only the RGB path receives gradient. The same loss serves the non-geometric control teacher
(`aux_teacher="grayscale"`, model/teacher_view.py), whose view replaces the depth map.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor


def depth_alignment_loss(z_rgb: Tensor, z_depth: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean of 1 - cos over valid frames.

    Args:
        z_rgb: (B, T, D) RGB latents.
        z_depth: (B, T, D) depth latents (detached here, whatever the caller did).
        mask: (B, T) bool, True for real (non-padded) frames.
    """
    dist = 1.0 - F.cosine_similarity(z_rgb.float(), z_depth.detach().float(), dim=-1)  # (B, T)
    if mask is None:
        return dist.mean()
    m = mask.to(dist.dtype)
    return (dist * m).sum() / m.sum().clamp_min(1.0)
