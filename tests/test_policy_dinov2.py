"""The frozen DINOv2 reference encoder (transformers Dinov2Model, CLS) trains one step with the real pipeline."""

import pytest
import torch

transformers = pytest.importorskip("transformers")

RGB = "observation.images.rgb"


@pytest.fixture
def dinov2_kit(tiny_rgbd, policy_kit, tmp_path):
    """A depth_lewm policy on a tiny randomly initialised DINOv2 (width 24) saved to tmp_path/dinov2."""
    config = transformers.Dinov2Config(
        hidden_size=24, num_hidden_layers=1, num_attention_heads=2, intermediate_size=48, patch_size=8, image_size=32
    )
    transformers.Dinov2Model(config).save_pretrained(tmp_path / "dinov2")
    return policy_kit(tiny_rgbd, encoder_type="dinov2", dinov2_path=str(tmp_path / "dinov2"))


def test_dinov2_encoder_is_frozen_and_projector_trains(dinov2_kit):
    kit = dinov2_kit
    policy = kit.policy.train()
    assert policy.model.projector.fc1.in_features == 24  # DINOv2 width -> projector -> embed_dim
    frozen = {n: p.detach().clone() for n, p in policy.model.encoder.named_parameters()}
    assert frozen and not any(p.requires_grad for p in policy.model.encoder.parameters())
    assert not policy.model.encoder.backbone.training
    params = policy.get_optim_params()
    assert all(p.requires_grad for p in params)
    projector_before = policy.model.projector.fc1.weight.detach().clone()
    opt = torch.optim.AdamW(params, lr=1e-3)
    loss, logs = policy.forward(kit.batch())
    loss.backward()
    opt.step()
    assert set(logs) >= {"pred_loss", "sigreg_loss", "depth_loss"}
    assert policy.encode(kit.batch()[RGB]).shape == (4, 4, 32)
    for name, p in policy.model.encoder.named_parameters():
        assert torch.equal(p, frozen[name]), name
    assert not torch.equal(policy.model.projector.fc1.weight, projector_before)


def test_saved_dinov2_policy_loads_without_the_original_dinov2_folder(dinov2_kit, tmp_path):
    import shutil

    from lerobot_depth_wm import DepthLewmPolicy

    kit = dinov2_kit
    policy = kit.policy.eval()
    policy.save_pretrained(tmp_path / "policy")
    shutil.rmtree(tmp_path / "dinov2")  # e.g. pulled from the Hub on another machine

    loaded = DepthLewmPolicy.from_pretrained(tmp_path / "policy")
    images = kit.batch()[RGB]
    assert loaded.config.dinov2_architecture["hidden_size"] == 24
    assert torch.equal(loaded.encode(images), policy.encode(images))
