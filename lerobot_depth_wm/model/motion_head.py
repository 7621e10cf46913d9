"""The supervised ceiling's head (`objective: motion`): two frames' latents -> the action block between them.

Not part of LeWM or the seed paper. It measures what the pixels allow: the same encoder + projector, trained on
the same clips for the same steps, but supervised to regress the motion between model frames i and i+1 (the
f z-scored actions of block i, which the converter derives from the poses: the relative pose of the pair, as
velocities) instead of predicting the next latent. Its latents are then probed by the same frozen-feature VO
probe as every self-supervised model, so the VO table's supervised row is the skill a latent of this size
reaches when ego-motion is the training target. Per pair: MLP([z_i, z_{i+1}]) = Linear(2D -> hidden) -> GELU
-> Linear(hidden -> f*A).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class MotionHead(nn.Module):
    """(B, N, D), (B, N, D) latents of frames i and i+1 -> (B, N, f*A) the action block between them.

    Args:
        dim: Latent width D.
        hidden_dim: Hidden width of the MLP (the config's action_mlp_dim).
        out_dim: f * A, frameskip x action dim.
    """

    def __init__(self, dim: int, hidden_dim: int, out_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(2 * dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, out_dim)

    def forward(self, z_from: Tensor, z_to: Tensor) -> Tensor:
        return self.fc2(self.act(self.fc1(torch.cat([z_from, z_to], dim=-1))))  # (B, N, f*A)
