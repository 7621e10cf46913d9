"""`depth-wm export --onnx`: the RGB-only frame step under ONNX Runtime computes what the PyTorch policy does."""

import pytest
import torch

from lerobot_depth_wm import DepthLewmPolicy
from lerobot_depth_wm.cli import main as depth_wm

ort = pytest.importorskip("onnxruntime", reason="needs the onnx extra: pip install '.[onnx]' (part of '.[dev]')")


def test_onnx_frame_step_matches_the_merged_pytorch_policy(tiny_rgbd, policy_kit, tmp_path):
    kit = policy_kit(tiny_rgbd)
    checkpoint = tmp_path / "ckpt"
    policy = kit.save_trained_like(checkpoint)

    assert depth_wm(["export", str(checkpoint), str(tmp_path / "out"), "--onnx"]) == 0
    merged = DepthLewmPolicy.from_pretrained(tmp_path / "out").eval()
    session = ort.InferenceSession(str(tmp_path / "out" / "model.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["image", "past_latents", "action_blocks"]

    batch = kit.batch([0, 5, 20])  # real clips: (3, 4, 3, 32, 32) frames, (3, 3, 3) normalised actions
    frames, blocks = batch["observation.images.rgb"], policy.action_blocks(batch["action"])
    N = policy.config.history_size
    with torch.no_grad():
        z = merged.encode(frames[:, :N])  # (3, N, D): the newest frame is frames[:, N-1]
        prediction = merged.predict(z, blocks)[:, -1]  # (3, D)
        unmerged = policy.eval().predict(policy.encode(frames[:, :N]), blocks)[:, -1]
    latent_onnx, prediction_onnx = session.run(
        None,
        {"image": frames[:, N - 1].numpy(), "past_latents": z[:, : N - 1].numpy(), "action_blocks": blocks.numpy()},
    )
    assert latent_onnx.shape == (3, policy.config.embed_dim)
    assert (torch.from_numpy(latent_onnx) - z[:, -1]).abs().max() <= 1e-4
    assert (torch.from_numpy(prediction_onnx) - prediction).abs().max() <= 1e-4
    assert (torch.from_numpy(prediction_onnx) - unmerged).abs().max() <= 1e-4  # the merge is exact too
    assert prediction.abs().max() > 1e-2  # a real signal, not two zeros agreeing
