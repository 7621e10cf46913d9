"""RepLinear: a training-only low-rank branch beside a linear layer, folded into it after training.

y = W x + b + s * B (A x), rank r, A Kaiming-initialised, B = 0 (training starts from the base function).
Nothing non-linear sits between A and B, so W' = W + s * B @ A gives the same function with the plain
linear's shape: the merged model is exactly the vanilla architecture (seed paper, section 2).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

BRANCH_SUFFIXES = (".branch_a", ".branch_b")


class RepLinear(nn.Linear):
    """`nn.Linear` plus a rank-`rank` branch (`branch_a` (r, in), `branch_b` (out, r)); rank 0 = plain linear.

    State-dict keys are `weight`, `bias` (+ `branch_a`, `branch_b`), so a merged or vanilla model has the
    same keys as the base layer.
    """

    def __init__(self, in_features: int, out_features: int, bias: bool = True, rank: int = 0, scale: float = 1.0):
        self.rank = rank
        self.scale = scale
        super().__init__(in_features, out_features, bias=bias)  # calls reset_parameters
        if rank > 0:
            self.branch_a = nn.Parameter(torch.empty(rank, in_features))
            self.branch_b = nn.Parameter(torch.empty(out_features, rank))
            self.reset_branch()

    def reset_branch(self) -> None:
        """A ~ Kaiming-uniform (as nn.Linear), B = 0. Kept separate so a parent's init pass cannot touch it."""
        if self.rank > 0:
            nn.init.kaiming_uniform_(self.branch_a, a=math.sqrt(5))
            nn.init.zeros_(self.branch_b)

    def forward(self, x: Tensor) -> Tensor:
        y = F.linear(x, self.weight, self.bias)
        if self.rank > 0:
            y = y + self.scale * F.linear(F.linear(x, self.branch_a), self.branch_b)  # (.., in) -> (.., r) -> (.., out)
        return y

    def merged_weight(self) -> Tensor:
        """W + s * B @ A in float32 (the base weight alone when rank is 0)."""
        weight = self.weight.detach().float()
        if self.rank == 0:
            return weight.clone()
        return weight + self.scale * (self.branch_b.detach().float() @ self.branch_a.detach().float())

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, rank={self.rank}, scale={self.scale}"


def merged_state_dict(module: nn.Module) -> dict[str, Tensor]:
    """`module.state_dict()` with every RepLinear branch folded into its weight and the branch keys removed.

    Floating tensors come back as float32 copies.
    """
    state = {k: (v.detach().float().clone() if v.is_floating_point() else v.detach().clone()) for k, v in module.state_dict().items()}
    for name, sub in module.named_modules():
        if isinstance(sub, RepLinear) and sub.rank > 0:
            prefix = f"{name}." if name else ""
            state[f"{prefix}weight"] = sub.merged_weight()
            del state[f"{prefix}branch_a"], state[f"{prefix}branch_b"]
    return state


def is_branch_key(key: str) -> bool:
    return key.endswith(BRANCH_SUFFIXES)
