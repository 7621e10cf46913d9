"""Cross-entropy-method planning in latent space (LeWM's planner: 300 samples, 30 elites, horizon 5).

The planner is a function of a `predict`-like callable, (B, n, D), (B, n, fA) -> (B, n, D), so it runs on
the real predictor or on any model with known dynamics. Cost: the terminal latent's squared distance to
the goal latent, averaged over D.
"""

from __future__ import annotations

import torch
from torch import Tensor

from lerobot_depth_wm.model.world_model import PredictFn, autoregressive_rollout


@torch.no_grad()
def cem_plan(
    predict: PredictFn,
    latents: Tensor,
    past_blocks: Tensor,
    goal: Tensor,
    *,
    horizon: int,
    num_samples: int,
    num_elites: int,
    num_iterations: int,
    init_std: float,
    max_context: int,
    action_range: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Plan `horizon` action blocks from the current history toward `goal`.

    Args:
        predict: Next-latent predictor.
        latents: (B, n, D) encoded history; the last one is the current frame.
        past_blocks: (B, n - 1, fA) action blocks executed between the history frames.
        goal: (B, D) goal latent.
        horizon, num_samples, num_elites, num_iterations: CEM shape (5, 300, 30, 30 by default).
        init_std: Initial sampling std around the zero (mean) action, in normalised units.
        max_context: History length the predictor accepts.
        action_range: Optional (2, fA) low / high bounds of every sampled block (normalised units); samples
            are clipped to it, so the plan (a mean of clipped samples) stays inside too.
        generator: Optional RNG for reproducible plans (on the latents' device).
    Returns:
        (B, horizon, fA) the final mean of the sampling Gaussian (the plan).
    """
    B, n, D = latents.shape
    fA = past_blocks.shape[-1]  # known even when n = 1 (past_blocks is then (B, 0, fA))
    S = num_samples
    mean = latents.new_zeros(B, horizon, fA)
    std = latents.new_full((B, horizon, fA), init_std)
    ctx = latents.repeat_interleave(S, dim=0)  # (B*S, n, D)
    past = past_blocks.repeat_interleave(S, dim=0)  # (B*S, n-1, fA)
    for _ in range(num_iterations):
        noise = torch.randn(B, S, horizon, fA, device=latents.device, dtype=latents.dtype, generator=generator)
        samples = mean[:, None] + std[:, None] * noise  # (B, S, h, fA)
        if action_range is not None:
            samples = samples.clamp(action_range[0], action_range[1])
        blocks = torch.cat([past, samples.reshape(B * S, horizon, fA)], dim=1)  # (B*S, n-1+h, fA)
        final = autoregressive_rollout(predict, ctx, blocks, horizon, max_context)[:, -1]  # (B*S, D)
        cost = (final.float() - goal.float().repeat_interleave(S, dim=0)).pow(2).mean(-1).view(B, S)  # terminal cost
        elite_idx = cost.topk(num_elites, dim=1, largest=False).indices  # (B, E)
        elites = samples.gather(1, elite_idx[:, :, None, None].expand(-1, -1, horizon, fA))  # (B, E, h, fA)
        mean, std = elites.mean(1), elites.std(1, unbiased=False)
    return mean
