"""The seed paper's Table 1 as data: what it measured, on which domain, and which way depth moved it.

Each row names the metric in results.json (`path`, with `{model}` and `{dataset}` filled in), the domain it
was measured on ("in": the held-out in-domain validation split, Aigen-val; "out": the out-of-domain set,
TartanGround), whether higher is better, and the paper's vanilla / depth-regularized / frozen-DINOv2 values.
`paper_sign` is the sign of (depth-reg - vanilla) the paper reports: a compare run reproduces the paper's
direction on a row when its across-seed interval of that paired difference excludes 0 on the same side.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table 1 (values from shared/seed, Table `tab:main`)."""

    label: str
    path: tuple[str, ...]
    domain: str  # "in" | "out"
    higher_is_better: bool
    vanilla: float
    depth_reg: float
    dinov2: float

    @property
    def paper_sign(self) -> int:
        """+1 when the paper's depth-reg value is above vanilla's, -1 when below."""
        return 1 if self.depth_reg > self.vanilla else -1


def _rollout(kind: str, h: int) -> tuple[str, ...]:
    return ("rollout", "{model}", "{dataset}", f"h{h}", kind)


PAPER_TABLE1: tuple[PaperRow, ...] = (
    PaperRow("VO probe MSE", ("vo", "{model}", "{dataset}", "mse"), "in", False, 0.0022, 0.0015, 0.0029),
    PaperRow("Surprise separation", ("surprise", "{model}", "{dataset}", "overall", "separation"), "in", True,
             0.067, 0.120, 0.039),
    PaperRow("Surprise separation", ("surprise", "{model}", "{dataset}", "overall", "separation"), "out", True,
             0.035, 0.099, 0.030),
    PaperRow("Rollout goal sim. (h=10)", _rollout("goal", 10), "in", True, 0.903, 0.890, 0.951),
    PaperRow("Rollout traj. sim. (h=10)", _rollout("trajectory", 10), "in", True, 0.967, 0.956, 0.971),
    PaperRow("Rollout goal sim. (h=10)", _rollout("goal", 10), "out", True, 0.716, 0.745, 0.656),
    PaperRow("Rollout traj. sim. (h=10)", _rollout("trajectory", 10), "out", True, 0.861, 0.873, 0.812),
    PaperRow("Rollout goal sim. (h=20)", _rollout("goal", 20), "out", True, 0.458, 0.537, 0.533),
    PaperRow("Rollout traj. sim. (h=20)", _rollout("trajectory", 20), "out", True, 0.724, 0.767, 0.695),
)
