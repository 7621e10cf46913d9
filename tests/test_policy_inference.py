"""Public inference API (encode, predict, rollout, surprise, action_blocks) and the processors."""

import pytest
import torch

from lerobot_depth_wm.common.errors import BatchError
from lerobot_depth_wm.processor_depth_lewm import depth_to_grayscale

RGB, DEPTH = "observation.images.rgb", "observation.images.depth"


def test_inference_api_shapes_and_consistency(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd)
    policy = kit.policy.eval()
    batch = kit.batch()
    with torch.no_grad():
        z = policy.encode(batch[RGB])
        assert z.shape == (4, 4, 32)
        blocks = policy.action_blocks(batch["action"])
        assert blocks.shape == (4, 3, 3)
        pred = policy.predict(z[:, :3], blocks)
        assert pred.shape == (4, 3, 32)
        roll = policy.rollout(z[:, :3], torch.cat([blocks, blocks[:, :1]], 1), horizon=2)
        assert roll.shape == (4, 2, 32)
        torch.testing.assert_close(roll[:, 0], pred[:, -1])  # the first rollout step is a prediction
        second = policy.predict(torch.cat([z[:, 1:3], roll[:, :1]], 1), torch.cat([blocks[:, 1:], blocks[:, :1]], 1))
        torch.testing.assert_close(roll[:, 1], second[:, -1])  # then the last N latents are the context
        s = policy.surprise(batch[RGB], blocks)
        assert s.shape == (4,)
        torch.testing.assert_close(s, (pred[:, -1] - z[:, -1]).pow(2).mean(-1))
        # each frame is encoded independently of its clip
        torch.testing.assert_close(policy.encode(batch[RGB][:, 1:2])[:, 0], z[:, 1], rtol=1e-5, atol=1e-5)
    with pytest.raises(BatchError, match="at most history_size=3"):
        policy.predict(torch.zeros(1, 4, 32), torch.zeros(1, 4, 3))
    with pytest.raises(BatchError, match=r"\(1, 1, 3, 20, 20\).*image_size=32"):
        policy.encode(torch.zeros(1, 1, 3, 20, 20))


def test_frameskip_blocks_concatenate_raw_actions():
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_depth_wm import DepthLewmConfig, DepthLewmPolicy

    from conftest import TINY_MODEL

    cfg = DepthLewmConfig(
        device="cpu", frameskip=2, depth_weight=0.0, **TINY_MODEL,
        input_features={RGB: PolicyFeature(FeatureType.VISUAL, (3, 32, 32))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (3,))},
    )
    policy = DepthLewmPolicy(cfg)
    actions = torch.arange(2 * 6 * 3, dtype=torch.float32).view(2, 6, 3)
    blocks = policy.action_blocks(actions)
    assert blocks.shape == (2, 3, 6)
    torch.testing.assert_close(blocks[:, 1], torch.cat([actions[:, 2], actions[:, 3]], -1))


def test_depth_to_grayscale_clips_marks_invalid_far_and_replicates():
    mm = torch.tensor([[[[0.0, 250.0], [1000.0, 4000.0]]]])  # (1, 1, 2, 2) millimetres
    gray = depth_to_grayscale(mm, cutoff_m=1.0, unit="mm")
    assert gray.shape == (1, 3, 2, 2)
    torch.testing.assert_close(gray[0, 0], torch.tensor([[1.0, 0.25], [1.0, 1.0]]))  # invalid 0 -> far
    torch.testing.assert_close(gray[0, 0], gray[0, 2])
    metres = torch.tensor([[[[float("nan"), 0.5], [float("inf"), 0.1]]]])
    torch.testing.assert_close(depth_to_grayscale(metres, 1.0, unit="m")[0, 0], torch.tensor([[1.0, 0.5], [1.0, 0.1]]))
    bright = depth_to_grayscale(metres, 1.0, unit="m", near_dark=False)[0, 0]
    torch.testing.assert_close(bright, torch.tensor([[0.0, 0.5], [0.0, 0.9]]))


def test_preprocessor_leaves_pixels_untouched_with_imagenet_stats(tiny_rgbd, policy_kit, tmp_path):
    from lerobot.datasets.factory import IMAGENET_STATS
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import PolicyProcessorPipeline

    kit = policy_kit(tiny_rgbd)
    meta = kit.dataset.meta
    stats = {k: dict(v) for k, v in meta.stats.items()}
    for key in (RGB, DEPTH):  # what --dataset.use_imagenet_stats (and eval_split) do to camera stats
        stats[key] = {name: torch.tensor(value, dtype=torch.float32) for name, value in IMAGENET_STATS.items()}
    pre, _ = make_pre_post_processors(kit.policy.config, dataset_stats=stats)
    raw = torch.utils.data.default_collate([kit.dataset[i] for i in (0, 1)])
    out = pre(dict(raw))
    torch.testing.assert_close(out[RGB], raw[RGB])  # VISUAL = IDENTITY: normalised inside the model
    torch.testing.assert_close(out[DEPTH], depth_to_grayscale(raw[DEPTH], 1.0, "mm"))
    assert not torch.allclose(out["action"], raw["action"])  # actions are z-scored
    pre.save_pretrained(tmp_path)
    again = PolicyProcessorPipeline.from_pretrained(tmp_path, config_filename="policy_preprocessor.json")
    torch.testing.assert_close(again(dict(raw))[DEPTH], out[DEPTH])
