"""Global-batch statistics across data-parallel ranks (DDP under torchrun / accelerate).

Under DDP every rank sees its own part of the global batch and gradients are averaged over ranks. A
statistic of the batch (SIGReg's characteristic function, BatchNorm's mean and variance, a masked mean) is
made a statistic of the GLOBAL batch by all-reducing its sums and counts; `all_reduce_sum` keeps autograd,
so its backward all-reduces the gradients too. `sigreg_scope` (DepthLewmConfig) decides whether the
policy does this ("global") or keeps every statistic per rank ("local").
"""

from __future__ import annotations

import torch.distributed as dist
from torch import Tensor


def world_size() -> int:
    """Ranks in the default process group; 1 when none is initialised."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def all_reduce_sum(x: Tensor) -> Tensor:
    """Sum of `x` over ranks, differentiable: the backward pass sums the ranks' gradients."""
    from torch.distributed.nn.functional import all_reduce

    return all_reduce(x)


def global_share(local_count: Tensor) -> Tensor:
    """(k,) per-rank counts of k masked means -> (k,) factors world * local / global (no gradient).

    A rank's masked mean times its factor is its share of the global-batch mean scaled by the world size,
    so DDP's average over ranks of those shares IS the global mean (and its gradient), however unevenly
    the real (non-padded) items fall on the ranks.
    """
    total = local_count.detach().float().clone()
    dist.all_reduce(total)
    return (world_size() * local_count.detach().float() / total.clamp_min(1.0)).to(local_count.device)
