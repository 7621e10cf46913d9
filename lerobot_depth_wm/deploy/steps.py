"""The model steps that are deployed: each is one graph over a merged, eval-mode LeWorldModel, and is what ONNX
(onnx_export.py), torch.compile (compiled_step.py) and AOTInductor (aoti_export.py) turn into a deployable step.

    FrameStep     frame_step(image (B, 3, H, W), past_latents (B, N-1, D), action_blocks (B, N, fA))
                      -> latent (B, D), prediction (B, D) of the next frame's latent     (policy inference)
    SurpriseStep  surprise_step(image (B, 3, H, W), history (B, N, D), action_blocks (B, N, fA))
                      -> latent (B, D), prediction (B, D) of this frame's latent from the N before it
                                                                                      (monitor/online.py)
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class FrameStep(nn.Module):
    """The deployed step of a world model (eval mode): one new RGB frame in, its latent and the next one out."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model  # LeWorldModel

    def forward(self, image: Tensor, past_latents: Tensor, action_blocks: Tensor) -> tuple[Tensor, Tensor]:
        B = image.shape[0]
        h = self.model.encoder(image)  # (B, width)
        z = self.model.projector(h).view(B, -1)  # (B, D)
        history = torch.cat([past_latents, z[:, None]], dim=1)  # (B, N, D)
        pred = self.model.predictor(history, self.model.condition(action_blocks))  # (B, N, D)
        return z, pred[:, -1]

    @staticmethod
    def example_inputs(config, batch_size: int = 1) -> tuple[Tensor, Tensor, Tensor]:
        """Inputs of the configured shape: a frame, N-1 past latents and N action blocks."""
        S, N, D = config.image_size, config.history_size, config.embed_dim
        fA = config.frameskip * config.action_dim
        return torch.rand(batch_size, 3, S, S), torch.randn(batch_size, N - 1, D), torch.randn(batch_size, N, fA)


class SurpriseStep(nn.Module):
    """One model step of the monitor (eval mode): the new frame's latent and the prediction of it from the
    N latents before it (the same numbers as `policy.encode` and `policy.predict(...)[:, -1]`)."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model  # LeWorldModel

    def forward(self, image: Tensor, history: Tensor, action_blocks: Tensor) -> tuple[Tensor, Tensor]:
        B = image.shape[0]
        z = self.model.projector(self.model.encoder(image)).view(B, -1)  # (B, 3, S, S) -> (B, D)
        pred = self.model.predictor(history, self.model.condition(action_blocks))  # (B, N, D), (B, N, fA) -> (B, N, D)
        return z, pred[:, -1]  # the prediction of this frame's latent

    @staticmethod
    def example_inputs(config, batch_size: int = 1) -> tuple[Tensor, Tensor, Tensor]:
        """Inputs of the configured shape: a frame, N latents and N action blocks."""
        S, N, D = config.image_size, config.history_size, config.embed_dim
        fA = config.frameskip * config.action_dim
        return torch.rand(batch_size, 3, S, S), torch.randn(batch_size, N, D), torch.randn(batch_size, N, fA)
