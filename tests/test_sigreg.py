"""SIGReg sanity values (B=128, D=192, M=1024), gradient on a collapsed batch, float32, padding masks."""

import pytest
import torch

from lerobot_depth_wm.losses.sigreg import SIGReg


def test_gaussian_latents_sit_at_the_finite_sample_floor():
    sigreg = SIGReg(num_projections=1024, num_knots=17)
    torch.manual_seed(0)
    values = [sigreg(torch.randn(128, 1, 192), step=s).item() for s in range(8)]
    mean = sum(values) / len(values)
    assert 0.95 < mean < 1.15, values  # about 1.05


def test_all_zero_batch_is_about_51():
    sigreg = SIGReg()
    assert sigreg(torch.zeros(128, 4, 192)).item() == pytest.approx(51.5, abs=0.5)
    collapsed = torch.ones(128, 4, 192) * torch.randn(1, 1, 192)  # every sample identical
    assert sigreg(collapsed).item() > 10


def test_gradient_spreads_a_collapsed_batch():
    sigreg = SIGReg(num_projections=256)
    torch.manual_seed(0)
    z = (0.01 * torch.randn(128, 1, 64)).requires_grad_()
    start_spread = z.detach().std(0).mean().item()
    opt = torch.optim.Adam([z], lr=0.02)
    losses = []
    for step in range(30):
        loss = sigreg(z, step=step)
        losses.append(loss.item())
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert z.detach().std(0).mean().item() > 5 * start_spread
    assert losses[-1] < 0.5 * losses[0]


def test_float32_under_bf16_autocast():
    sigreg = SIGReg(num_projections=128)
    z = torch.randn(64, 2, 32)
    ref = sigreg(z, step=3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = sigreg(z.bfloat16(), step=3)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, sigreg(z.bfloat16().float(), step=3))
    assert ref.dtype == torch.float32


def test_directions_depend_on_step_only():
    sigreg = SIGReg(num_projections=16)
    torch.testing.assert_close(sigreg.directions(8, 5, torch.device("cpu")), sigreg.directions(8, 5, torch.device("cpu")))
    assert not torch.allclose(sigreg.directions(8, 5, torch.device("cpu")), sigreg.directions(8, 6, torch.device("cpu")))
    u = sigreg.directions(8, 0, torch.device("cpu"))
    torch.testing.assert_close(u.norm(dim=0), torch.ones(16))


def test_padded_frames_are_ignored():
    sigreg = SIGReg(num_projections=64)
    torch.manual_seed(0)
    z = torch.randn(32, 3, 16)
    mask = torch.ones(32, 3, dtype=torch.bool)
    mask[20:, 2] = False
    garbage = z.clone()
    garbage[20:, 2] = 1e3
    expected_t2 = sigreg(z[:20, 2:3])
    full = sigreg(garbage, mask)
    per_t = torch.stack([sigreg(z[:, 0:1]), sigreg(z[:, 1:2]), expected_t2]).mean()
    torch.testing.assert_close(full, per_t)
