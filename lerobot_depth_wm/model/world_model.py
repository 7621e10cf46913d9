"""The world model as tensors in, tensors out: encode frames, predict next latents, roll out, surprise.

Shapes (docs/architecture.md): images (B, T, 3, H, W) float RGB in [0, 1]; latents (B, N, D); action blocks
(B, N, f*A) of z-scored actions (block i moves frame i to frame i+1).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from lerobot_depth_wm.common.errors import BatchError
from lerobot_depth_wm.model.action_encoder import ActionEncoder
from lerobot_depth_wm.model.encoder import Dinov2Encoder, ViTEncoder
from lerobot_depth_wm.model.motion_head import MotionHead
from lerobot_depth_wm.model.predictor import Predictor
from lerobot_depth_wm.model.projector import Projector

PredictFn = Callable[[Tensor, Tensor], Tensor]


def autoregressive_rollout(predict: PredictFn, latents: Tensor, action_blocks: Tensor, horizon: int, max_context: int) -> Tensor:
    """Unroll `predict` for `horizon` steps, feeding predictions back and keeping the last n latents.

    Args:
        predict: (B, n, D), (B, n, fA) -> (B, n, D), position i predicting latent i+1.
        latents: (B, n, D) encoded history, n <= max_context.
        action_blocks: (B, n + horizon - 1, fA): the blocks after each history frame, then the future ones.
        horizon: Steps to predict.
        max_context: The longest history the predictor accepts (its positional embedding length).
    Returns:
        (B, horizon, D) predicted latents of frames n .. n + horizon - 1.
    """
    B, n, _ = latents.shape
    if n > max_context:
        raise BatchError(f"rollout got a history of {n} latents; the predictor accepts at most {max_context} (history_size).")
    if action_blocks.shape[1] != n + horizon - 1:
        raise BatchError(
            f"rollout over {horizon} steps from {n} latents needs {n + horizon - 1} action blocks "
            f"(n + horizon - 1); got {action_blocks.shape[1]}."
        )
    sequence = latents
    predictions = []
    for k in range(horizon):  # inference only: training is teacher-forced in one call
        context = sequence[:, -n:]  # (B, n, D): latents k .. k+n-1
        actions = action_blocks[:, k : k + n]  # (B, n, fA): the blocks leaving those frames
        nxt = predict(context, actions)[:, -1:]  # (B, 1, D): latent k+n
        predictions.append(nxt)
        sequence = torch.cat([sequence, nxt], dim=1)
    return torch.cat(predictions, dim=1)


class LeWorldModel(nn.Module):
    """Encoder + projector, action encoder and predictor of LeWM (config: DepthLewmConfig)."""

    def __init__(self, config):
        super().__init__()
        self.image_size = config.image_size
        self.history_size = config.history_size
        self.frameskip = config.frameskip
        self.action_dim = config.action_dim
        D = config.embed_dim
        if config.encoder_type == "dinov2":
            self.encoder = Dinov2Encoder(config.dinov2_path, config.image_size, config.dinov2_architecture)
            config.dinov2_architecture = self.encoder.backbone.config.to_diff_dict()  # saved with the policy
        else:
            self.encoder = ViTEncoder(
                config.image_size, config.patch_size, D, config.encoder_depth, config.encoder_heads, config.encoder_mlp_dim
            )
        self.projector = Projector(self.encoder.out_dim, config.projector_hidden_dim, D)
        self.action_encoder = ActionEncoder(
            config.frameskip * config.action_dim, config.action_embed_dim, config.action_mlp_dim, D
        )
        state_dim = config.state_dim
        self.state_encoder = (
            ActionEncoder(state_dim, config.action_embed_dim, config.action_mlp_dim, D) if state_dim else None
        )
        self.predictor = Predictor(
            dim=D,
            depth=config.predictor_depth,
            num_heads=config.predictor_heads,
            head_dim=config.predictor_head_dim,
            mlp_dim=config.predictor_mlp_dim,
            drop=config.predictor_dropout,
            max_len=config.history_size,
            projector_hidden_dim=config.projector_hidden_dim,
            rank=config.replinear_rank,
            scale=config.replinear_scale,
        )
        # objective "motion" (the supervised ceiling): a head regressing the action block between two frames
        self.motion_head = (
            MotionHead(D, config.action_mlp_dim, config.frameskip * config.action_dim)
            if config.objective == "motion" else None
        )
        for projector in (self.projector, self.predictor.projector):  # BatchNorm follows SIGReg's batch
            projector.global_stats = config.sigreg_scope == "global"

    # ---------------------------------------------------------------------------------------------------
    def check_images(self, images: Tensor, name: str = "images") -> None:
        S = self.image_size
        if images.ndim != 5 or tuple(images.shape[-3:]) != (3, S, S):
            raise BatchError(
                f"`{name}` has shape {tuple(images.shape)}; expected (B, T, 3, {S}, {S}) float RGB in [0, 1] "
                f"(image_size={S}). Frames are not resized: convert the data at {S} px or train with "
                f"--policy.image_size={images.shape[-1]}."
            )
        if not images.is_floating_point():
            raise BatchError(f"`{name}` has dtype {images.dtype}; expected float RGB in [0, 1] (divide uint8 by 255).")

    def encode(self, images: Tensor, update_stats: bool = True, mask: Tensor | None = None) -> Tensor:
        """(B, T, 3, H, W) -> (B, T, D): every frame through encoder + projector in one batched call.

        `mask` (B, T) marks real frames (projector BatchNorm statistics); see Projector.forward.
        """
        self.check_images(images)
        B, T = images.shape[:2]
        h = self.encoder(images.flatten(0, 1))  # (B*T, width)
        return self.projector(h, update_stats=update_stats, mask=mask).view(B, T, -1)  # (B, T, D)

    def condition(self, action_blocks: Tensor, states: Tensor | None = None) -> Tensor:
        """(B, n, fA) [+ (B, n, S)] -> (B, n, D) per-step conditioning."""
        fA = self.frameskip * self.action_dim
        if action_blocks.shape[-1] != fA:
            raise BatchError(
                f"action blocks have {action_blocks.shape[-1]} values per step; expected frameskip x action_dim = "
                f"{self.frameskip} x {self.action_dim} = {fA}. Check the dataset's `action` dimension."
            )
        c = self.action_encoder(action_blocks)
        if self.state_encoder is not None:
            if states is None:
                raise BatchError("use_state=True: pass `states` (B, n, state_dim) with the action blocks.")
            c = c + self.state_encoder(states)
        return c

    def predict(
        self, latents: Tensor, action_blocks: Tensor, states: Tensor | None = None, mask: Tensor | None = None
    ) -> Tensor:
        """(B, n, D), (B, n, fA) -> (B, n, D): position i predicts latent i+1 (causal, teacher-forced).

        `mask` (B, n) marks the positions that are trained on (BatchNorm statistics in training)."""
        n = latents.shape[1]
        if n > self.history_size:
            raise BatchError(f"predict got {n} latents; the predictor accepts at most history_size={self.history_size}.")
        if action_blocks.shape[:2] != latents.shape[:2]:
            raise BatchError(
                f"predict needs one action block per latent: latents {tuple(latents.shape)}, action blocks "
                f"{tuple(action_blocks.shape)}."
            )
        return self.predictor(latents, self.condition(action_blocks, states), mask=mask)

    def rollout(self, latents: Tensor, action_blocks: Tensor, horizon: int) -> Tensor:
        """(B, n, D), (B, n + h - 1, fA) -> (B, h, D), autoregressive, keeping the last n latents as context."""
        if self.state_encoder is not None:
            raise BatchError("rollout needs future states when use_state=True; use a policy trained with use_state=false.")
        return autoregressive_rollout(self.predict, latents, action_blocks, horizon, self.history_size)

    def surprise(self, images: Tensor, action_blocks: Tensor) -> Tensor:
        """(B, n+1, 3, H, W), (B, n, fA) -> (B,): mean over D of (predicted - encoded last latent)^2."""
        z = self.encode(images)  # (B, n+1, D)
        pred = self.predict(z[:, :-1], action_blocks)[:, -1]  # (B, D)
        return (pred.float() - z[:, -1].float()).pow(2).mean(-1)

    def action_blocks(self, actions: Tensor) -> Tensor:
        """(B, n*f, A) z-scored raw actions -> (B, n, f*A) blocks."""
        B, L, A = actions.shape
        f = self.frameskip
        if A != self.action_dim:
            raise BatchError(
                f"`action` has dimension {A}; the policy was built for action_dim={self.action_dim} "
                "(from the training dataset). Use a dataset with the same action layout."
            )
        if L % f != 0:
            raise BatchError(f"{L} actions do not split into blocks of frameskip={f}.")
        return actions.reshape(B, L // f, f * A)
