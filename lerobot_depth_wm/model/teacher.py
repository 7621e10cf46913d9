"""The stop-gradient teacher pass: teacher images through the same encoder + projector, as cheaply as possible.

The teacher latents enter the loss only as detached targets, so their forward pass needs no autograd graph
and no float32: it runs under `torch.inference_mode` and, where the hardware has fast bfloat16 matmuls
(CUDA; CPUs with AMX or AVX512-BF16), on a bfloat16 copy of the encoder's weights (cast once per pass, ~11 MB for
ViT-Tiny; cheaper than autocast, which casts at every op and keeps float32 elementwise work). In float32 the
teacher costs about a third of the student's forward + backward; inference mode + bf16 make it 2-4x cheaper
(benchmarks/RESULTS.md).
The result is cast to the student's dtype and leaves inference mode, so the loss can use it.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.func import functional_call

from lerobot_depth_wm.common.precision import has_fast_bf16


def teacher_pass_dtype(setting: str, device: torch.device) -> torch.dtype | None:
    """The dtype of the teacher's encoder pass for `teacher_dtype` = setting on `device` (None = float32).

    "auto" picks bfloat16 where the device has fast bf16 matmuls (CUDA; CPUs with AMX or AVX512-BF16,
    common/precision.py) and float32 elsewhere, where bf16 is emulated and slower.
    """
    if setting == "float32":
        return None
    if setting == "bfloat16":
        return torch.bfloat16
    return torch.bfloat16 if has_fast_bf16(device) else None


def encode_teacher(
    model: nn.Module, images: Tensor, mask: Tensor | None, dtype: torch.dtype | None, out_dtype: torch.dtype
) -> Tensor:
    """(B, T, 3, H, W) teacher images -> (B, T, D) detached latents in `out_dtype`.

    The encoder (nearly all of the FLOPs) runs in `dtype`, weights and activations; the projector gets its
    output in float32, as the student's does: its BatchNorm centres the batch, and centring bf16 activations
    would cost precision.

    Args:
        model: The LeWorldModel whose encoder and projector the student uses (the SAME weights).
        images: Teacher images (the depth map as grayscale RGB, or any other teacher view), float in [0, 1].
        mask: (B, T) real frames (BatchNorm batch statistics); running statistics stay the student's.
        dtype: dtype of the encoder pass (`teacher_pass_dtype`), None for float32.
        out_dtype: dtype of the returned latents (the student's).
    """
    model.check_images(images)
    B, T = images.shape[:2]
    frames = images.flatten(0, 1)  # (B*T, 3, H, W)
    with torch.inference_mode():
        with torch.autocast(images.device.type, enabled=False):  # the encoder's precision is `dtype`, not the caller's
            if dtype is None:
                h = model.encoder(frames)  # (B*T, width)
            else:
                weights = {name: p.to(dtype) for name, p in model.encoder.named_parameters()}
                h = functional_call(model.encoder, weights, (frames.to(dtype),))  # (B*T, width) in dtype
        z = model.projector(h.to(out_dtype), update_stats=False, mask=mask).view(B, T, -1)  # (B, T, D), inference tensor
    return z.to(out_dtype).clone()  # clone outside inference mode: a normal tensor the loss may save
