"""LeWM's prediction loss: element-mean MSE between predicted and encoded next latents.

Targets are NOT detached: no stop-gradient, no EMA, no target encoder (SIGReg prevents collapse).
"""

from __future__ import annotations

from torch import Tensor


def prediction_loss(pred: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
    """mean((pred - target)^2) over valid positions and D.

    Args:
        pred: (B, N, D) predictions for frames 1..N.
        target: (B, N, D) encoded frames 1..N (gradient flows into the encoder).
        mask: (B, N) bool, True where the target frame and its action block are real (not padding).
    """
    err = (pred.float() - target.float()).pow(2)  # (B, N, D)
    if mask is None:
        return err.mean()
    m = mask.to(err.dtype).unsqueeze(-1)  # (B, N, 1)
    return (err * m).sum() / (m.sum() * err.shape[-1]).clamp_min(1.0)
