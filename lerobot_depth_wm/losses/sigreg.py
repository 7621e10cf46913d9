"""SIGReg (LeWM, Balestriero & LeCun's LeJEPA): push latents toward an isotropic Gaussian.

For M random unit directions u, the projections h = z . u of a batch are compared with N(0, 1) through the
empirical characteristic function at K knots t in [0, t_max]:
    err(t) = (mean_b cos(t h) - exp(-t^2 / 2))^2 + (mean_b sin(t h))^2
    statistic = n * sum_k w_k err(t_k),  w = trapezoid weights on [0, t_max], doubled (even integrand),
                                          times the window exp(-t^2 / 2)
SIGReg = mean of the statistic over time steps and directions. Always float32.

Distributed form (`scope="global"`): the per-direction means are all-reduced (sums and counts, with
autograd) so every rank computes the statistic of the global batch, with n = the global batch; every rank
draws the same directions (seed + step). `scope="local"` is LeWM's released per-GPU SIGReg: each rank's
statistic of its own batch (n = the per-rank batch), which DDP's gradient averaging averages over ranks.
Because the statistic is n times the ECF error, a global SIGReg at a fixed per-rank batch pulls N times
harder on N ranks (above the ~1 finite-sample floor); a local one keeps the per-GPU strength.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import Tensor, nn

from lerobot_depth_wm.common.distributed import all_reduce_sum, world_size

SCOPES = ("global", "local")


class SIGReg(nn.Module):
    """SIGReg over latents (B, T, D), statistics per time step over the batch.

    Args:
        num_projections: M directions (1024), drawn fresh at every `step`.
        num_knots: K quadrature knots (17).
        t_max: Last knot (3.0).
        seed: Base seed; step k draws directions with seed + k (identical on every rank).
        scope: "global" (statistic of the batch of all ranks) or "local" (of each rank's own batch).
    """

    def __init__(
        self, num_projections: int = 1024, num_knots: int = 17, t_max: float = 3.0, seed: int = 0, scope: str = "global"
    ):
        super().__init__()
        if scope not in SCOPES:
            raise ValueError(f"SIGReg scope must be one of {SCOPES}; got {scope!r}.")
        self.num_projections = num_projections
        self.seed = seed
        self.scope = scope
        t = torch.linspace(0.0, t_max, num_knots)  # (K,)
        dt = t_max / (num_knots - 1)
        weights = torch.full((num_knots,), 2 * dt)
        weights[0] = weights[-1] = dt
        self.register_buffer("knots", t, persistent=False)
        self.register_buffer("target", torch.exp(-t.square() / 2), persistent=False)  # ECF of N(0, 1)
        self.register_buffer("weights", weights * torch.exp(-t.square() / 2), persistent=False)

    def gaussian_floor(self) -> float:
        """The statistic's expected value for i.i.d. N(0, I) latents: sum_k w_k (1 - exp(-t_k^2)), about 1.06.

        For n Gaussian samples E[n |ECF_n(t) - phi(t)|^2] = 1 - phi(t)^2 exactly, so the floor is the same at
        every batch size; what the batch size changes is how far above it a degenerate batch can sit
        (`collapsed_value`), i.e. how much the statistic can tell.
        """
        return float((self.weights * (1 - torch.exp(-self.knots.square()))).sum())

    def collapsed_value(self, n: float) -> float:
        """The statistic of a batch of n identical latents at 0: n sum_k w_k (1 - exp(-t_k^2 / 2))^2 (51.5 at n=128)."""
        return float(n * (self.weights * (1 - self.target).square()).sum())

    def directions(self, dim: int, step: int, device: torch.device) -> Tensor:
        """(D, M) unit columns from a generator seeded by (seed, step): the same on every rank."""
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + int(step))
        u = torch.randn(dim, self.num_projections, generator=gen)
        return (u / u.norm(dim=0, keepdim=True)).to(device)

    def forward(self, z: Tensor, mask: Tensor | None = None, step: int = 0, sync: bool | None = None) -> Tensor:
        """
        Args:
            z: (B, T, D) latents (any dtype; computed in float32 with autocast off).
            mask: (B, T) bool, True for real frames; padded frames do not enter the statistics.
            step: Seeds the directions (the training step).
            sync: All-reduce across ranks; default: with scope "global" when a process group with > 1 rank
                is initialised (False keeps a held-out evaluation free of collectives).
        Returns:
            Scalar SIGReg.
        """
        sync = (self.scope == "global" and world_size() > 1) if sync is None else sync
        with torch.autocast(device_type=z.device.type, enabled=False):
            z = z.float()
            B, T, D = z.shape
            u = self.directions(D, step, z.device)  # (D, M)
            th = (z @ u).unsqueeze(-1) * self.knots  # (B, T, M, K)
            m = torch.ones(B, T, device=z.device) if mask is None else mask.float()
            w = m[:, :, None, None]  # (B, T, 1, 1)
            sums = torch.stack([(w * th.cos()).sum(0), (w * th.sin()).sum(0)])  # (2, T, M, K)
            count = m.sum(0)  # (T,)
            if sync:
                sums = all_reduce_sum(sums)  # backward all-reduces the gradients too
                count = count.clone()
                dist.all_reduce(count)
            n = count.clamp_min(1.0)[:, None, None]  # (T, 1, 1)
            cos_mean, sin_mean = sums[0] / n, sums[1] / n  # (T, M, K)
            err = (cos_mean - self.target).square() + sin_mean.square()  # (T, M, K)
            statistic = count[:, None] * (err @ self.weights)  # (T, M)
            present = (count > 0).float()  # time steps with at least one real frame
            return (statistic.mean(-1) * present).sum() / present.sum().clamp_min(1.0)
