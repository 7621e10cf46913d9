"""RGB-only deployment graph as ONNX: encode the newest frame and predict the next latent, in one call.

    frame_step(image (B, 3, H, W), past_latents (B, N-1, D), action_blocks (B, N, fA))
        -> latent (B, D)       the newest frame's latent (keep it as history for the next call)
           prediction (B, D)   the predicted latent of the frame after it

`depth-wm export CHECKPOINT OUT --onnx` writes it as OUT/model.onnx next to the merged pretrained folder,
from the merged (vanilla-architecture) weights in eval mode. ONNX Runtime runs it with
`onnxruntime.InferenceSession(OUT / "model.onnx")`; its outputs match the PyTorch policy's to float32
rounding (tests/test_onnx_export.py). Needs the `onnx` extra: pip install 'lerobot_policy_depth_wm[onnx]'.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.deploy.steps import FrameStep

ONNX_NAME = "model.onnx"
INPUT_NAMES = ("image", "past_latents", "action_blocks")
OUTPUT_NAMES = ("latent", "prediction")
OPSET = 18


def export_onnx(policy, path: Path) -> Path:
    """Write `policy` (merged, eval mode, float32, CPU) as an ONNX frame step with a dynamic batch size."""
    try:
        import onnx  # noqa: F401  (the exporter serialises through it)
        import onnxscript  # noqa: F401
    except ImportError as err:
        raise ConfigError(
            "`--onnx` needs the onnx extra (onnx, onnxscript, onnxruntime): pip install 'lerobot_policy_depth_wm[onnx]'."
        ) from err
    if policy.config.encoder_type != "vit" or policy.model.state_encoder is not None:
        raise ConfigError(
            "`--onnx` exports the RGB-only ViT world model; this policy has "
            f"encoder_type={policy.config.encoder_type!r}, use_state={policy.config.use_state}. Export without --onnx."
        )
    step = FrameStep(policy.model).eval()
    batch = torch.export.Dim("batch", min=1, max=4096)
    dynamic = {name: {0: batch} for name in INPUT_NAMES}
    path = Path(path)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", (FutureWarning, UserWarning))  # exporter-internal notices, not ours
        program = torch.onnx.export(
            step, FrameStep.example_inputs(policy.config, 2), input_names=list(INPUT_NAMES), output_names=list(OUTPUT_NAMES),
            dynamic_shapes=dynamic, opset_version=OPSET, dynamo=True, verbose=False,
        )
    program.save(str(path))
    return path
