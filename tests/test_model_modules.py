"""Model parts: attention against the fused kernel, the ViT encoder, causality, AdaLN-zero identity at init, RepLinear merge, projector BN."""

import pytest
import torch

from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_depth_wm import DepthLewmConfig, DepthLewmPolicy
from lerobot_depth_wm.model.layers import Attention
from lerobot_depth_wm.model.predictor import Predictor
from lerobot_depth_wm.model.projector import Projector
from lerobot_depth_wm.model.replinear import RepLinear, merged_state_dict


def paper_policy(**overrides) -> DepthLewmPolicy:
    cfg = DepthLewmConfig(
        device="cpu",
        input_features={
            "observation.images.rgb": PolicyFeature(FeatureType.VISUAL, (3, 224, 224)),
            "observation.images.depth": PolicyFeature(FeatureType.VISUAL, (1, 224, 224)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (3,))},
        **overrides,
    )
    return DepthLewmPolicy(cfg)


def n_params(module, branches=True):
    return sum(p.numel() for name, p in module.named_parameters() if branches or "branch_" not in name)


def test_default_config_has_paper_parameter_count():
    policy = paper_policy()
    vanilla = paper_policy(replinear_rank=0, depth_weight=0.0)
    deployed = n_params(policy, branches=False)
    assert 17.5e6 <= deployed <= 18.5e6, deployed  # the paper's "18M"
    assert 17.5e6 <= n_params(policy) <= 18.5e6  # with the training-only branches
    assert n_params(vanilla) == deployed
    assert 5.4e6 <= n_params(policy.model.encoder) <= 5.6e6  # ViT-Tiny/14
    assert 10.7e6 <= n_params(vanilla.model.predictor) - n_params(vanilla.model.predictor.projector) <= 10.9e6
    # 6 blocks x (fc1 + fc2) x rank 16 x (in + out)
    assert n_params(policy) - deployed == 6 * 2 * 16 * (192 + 2048)


@pytest.mark.parametrize("causal", [False, True])
def test_attention_matches_the_fused_kernel_with_and_without_gradients(causal):
    torch.manual_seed(0)
    attn = Attention(32, num_heads=4, head_dim=16, qkv_bias=not causal, causal=causal).eval()
    x = torch.randn(3, 7, 32, requires_grad=True)
    out = attn(x)  # CPU with gradients: the explicit product
    ref = attn.reference_forward(x)  # F.scaled_dot_product_attention
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)
    g = torch.randn_like(out)
    grads = torch.autograd.grad(out, [x, attn.qkv.weight], g)
    ref_grads = torch.autograd.grad(ref, [x, attn.qkv.weight], g)
    for a, b in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    with torch.no_grad():  # the fused kernel's own path
        torch.testing.assert_close(attn(x), ref, rtol=1e-5, atol=1e-5)


def test_attention_for_the_first_queries_only_equals_the_full_outputs_first_rows():
    torch.manual_seed(0)
    attn = Attention(32, num_heads=4, head_dim=16, qkv_bias=True).eval()
    x = torch.randn(3, 7, 32)
    full = attn.reference_forward(x)
    torch.testing.assert_close(attn(x, num_queries=1), full[:, :1], rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        torch.testing.assert_close(attn(x, num_queries=2), full[:, :2], rtol=1e-5, atol=1e-5)


def test_vit_encoder_equals_the_textbook_vit_it_shortcuts():
    """Patch matmul instead of the convolution, and only the CLS row in the last block: same function."""
    from lerobot_depth_wm.model.encoder import ViTEncoder

    torch.manual_seed(0)
    enc = ViTEncoder(image_size=28, patch_size=7, dim=32, depth=3, num_heads=2, mlp_dim=64).double()
    for p in enc.parameters():  # non-trivial biases and embeddings
        torch.nn.init.normal_(p, std=0.1) if p.ndim == 1 else None
    images = torch.rand(2, 3, 28, 28, dtype=torch.double)
    x = enc.patch_embed(enc.pixel_norm(images)).flatten(2).transpose(1, 2)  # the convolution
    torch.testing.assert_close(enc.embed_patches(enc.pixel_norm(images)), x)
    x = torch.cat([enc.cls_token.expand(2, -1, -1), x], dim=1) + enc.pos_embed
    for block in enc.blocks:  # every token through every block
        x = x + block.attn.reference_forward(block.norm1(x))
        x = x + block.mlp(block.norm2(x))
    torch.testing.assert_close(enc(images), enc.norm(x[:, 0]))


def _predictor(rank=0):
    torch.manual_seed(0)
    return Predictor(dim=32, depth=2, num_heads=2, head_dim=16, mlp_dim=64, drop=0.0, max_len=3,
                     projector_hidden_dim=64, rank=rank).eval()


def test_predictor_is_causal():
    pred = _predictor()
    for p in pred.parameters():  # leave the zero-init so that attention matters
        p.data.add_(0.05 * torch.randn_like(p))
    z, c = torch.randn(2, 3, 32), torch.randn(2, 3, 32)
    out = pred(z, c)
    z2, c2 = z.clone(), c.clone()
    z2[:, 2] += 1.0
    c2[:, 2] -= 1.0
    out2 = pred(z2, c2)
    torch.testing.assert_close(out[:, :2], out2[:, :2])  # the past does not see the future
    assert not torch.allclose(out[:, 2], out2[:, 2])


def test_adaln_zero_blocks_start_as_identity():
    pred = _predictor(rank=4)
    x, c = torch.randn(2, 3, 32), torch.randn(2, 3, 32)
    for block in pred.blocks:
        torch.testing.assert_close(block(x, c), x)
    # ... and the action conditioning trains: the modulation gets a gradient.
    pred.train()
    pred(x, c).pow(2).sum().backward()
    assert pred.blocks[0].adaLN_modulation[-1].weight.grad.abs().sum() > 0


def test_replinear_starts_at_base_function_and_merges_exactly():
    torch.manual_seed(0)
    layer = RepLinear(16, 24, rank=4, scale=0.5)
    x = torch.randn(5, 16)
    base = torch.nn.functional.linear(x, layer.weight, layer.bias)
    torch.testing.assert_close(layer(x), base)  # B = 0 at init
    layer.branch_b.data.normal_()
    merged = torch.nn.Linear(16, 24)
    state = merged_state_dict(layer)
    assert set(state) == {"weight", "bias"}
    merged.load_state_dict(state)
    y, y_merged = layer(x), merged(x)
    assert not torch.allclose(y, base)
    assert ((y - y_merged).norm() / y.norm()).item() < 1e-6


def test_depth_projection_does_not_move_batchnorm_running_stats():
    proj = Projector(8, 16, 4).train()
    before = proj.norm.running_mean.clone()
    proj(torch.randn(10, 8) + 3.0, update_stats=False)
    torch.testing.assert_close(proj.norm.running_mean, before)
    proj(torch.randn(10, 8) + 3.0)
    assert not torch.allclose(proj.norm.running_mean, before)
