"""Distributed SIGReg: 2 gloo processes under DDP give the loss and gradients of 1 process on the whole batch."""

import os

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

B, T, D_IN, D = 48, 3, 16, 24


def _data():
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(2 * B, T, D_IN, generator=gen)
    mask = torch.rand(2 * B, T, generator=gen) > 0.2  # some padded frames, different on each rank
    mask[:, 0] = True
    return x, mask


def _model():
    torch.manual_seed(1)
    return torch.nn.Linear(D_IN, D)


def _worker(rank: int, world: int, init_file: str, out_dir: str) -> None:
    from lerobot_depth_wm.losses.sigreg import SIGReg

    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        x, mask = _data()
        half = slice(rank * B, (rank + 1) * B)
        model = torch.nn.parallel.DistributedDataParallel(_model())
        loss = SIGReg(num_projections=64)(model(x[half]), mask[half], step=7)
        loss.backward()  # DDP averages the parameter gradients over ranks
        torch.save({"loss": loss.detach(), "grad": model.module.weight.grad.clone()}, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_sigreg_matches_single_process(tmp_path):
    from lerobot_depth_wm.losses.sigreg import SIGReg

    mp.spawn(_worker, args=(2, str(tmp_path / "init"), str(tmp_path)), nprocs=2, join=True)
    x, mask = _data()
    model = _model()
    reference = SIGReg(num_projections=64)(model(x), mask, step=7)
    reference.backward()
    local = SIGReg(num_projections=64)(_model()(x[:B]), mask[:B], step=7)  # what per-GPU SIGReg would see
    for rank in range(2):
        out = torch.load(tmp_path / f"rank{rank}.pt")
        torch.testing.assert_close(out["loss"], reference.detach(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out["grad"], model.weight.grad, rtol=1e-4, atol=1e-6)
    assert not torch.allclose(local.detach(), reference.detach(), rtol=1e-3)  # the test can tell them apart
