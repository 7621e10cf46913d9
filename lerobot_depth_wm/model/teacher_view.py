"""The auxiliary teacher's input: which view of the frame the stop-gradient teacher latent is computed from.

The seed paper's teacher is the frame's depth map rendered as a 3-channel grayscale image (near = dark), fed
through the SAME encoder + projector with stop-gradient. Its open question is whether the gain comes from
geometry or from any extra view through the encoder. The control keeps everything (encoder, stop-gradient,
loss, weight, 3 identical channels in [0, 1]) and swaps the geometric view for a non-geometric one of the
same RGB frame:

    depth      the depth map (training needs it in the batch; the paper);
    grayscale  the frame's own luma, Y = 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601), repeated on 3 channels:
               an image in the depth view's format that holds nothing the RGB frame does not, and no 3-D cue.
"""

from __future__ import annotations

from torch import Tensor

AUX_TEACHERS = ("depth", "grayscale")
LUMA_WEIGHTS = (0.299, 0.587, 0.114)  # ITU-R BT.601 R, G, B


def grayscale_view(rgb: Tensor) -> Tensor:
    """(..., 3, H, W) RGB in [0, 1] -> (..., 3, H, W) its luma on all three channels (no gradient kept)."""
    r, g, b = rgb.detach().unbind(-3)  # each (..., H, W)
    luma = LUMA_WEIGHTS[0] * r + LUMA_WEIGHTS[1] * g + LUMA_WEIGHTS[2] * b  # (..., H, W)
    return luma.unsqueeze(-3).expand_as(rgb).contiguous()
