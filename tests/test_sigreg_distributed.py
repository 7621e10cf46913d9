"""Batch statistics under 2 gloo processes (DDP): sigreg_scope="global" gives the loss and gradients of 1
process on the whole batch (SIGReg, projector BatchNorm, masked means); "local" gives each rank's own."""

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
    mask[B:, 1] = False  # and unevenly many: rank 1 has fewer real frames
    return x, mask


def _model():
    torch.manual_seed(1)
    return torch.nn.Linear(D_IN, D)


def _projector(global_stats: bool):
    from lerobot_depth_wm.model.projector import Projector

    torch.manual_seed(2)
    return Projector(D_IN, 32, D, global_stats=global_stats).train()


def _masked_mean(z, mask):
    from lerobot_depth_wm.losses import prediction_loss

    return prediction_loss(z, torch.zeros_like(z), mask)  # mean of z^2 over real frames


def _worker(rank: int, world: int, init_file: str, out_dir: str) -> None:
    from lerobot_depth_wm.common.distributed import global_share
    from lerobot_depth_wm.losses.sigreg import SIGReg

    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        x, mask = _data()
        half = slice(rank * B, (rank + 1) * B)
        out = {}
        for scope in ("global", "local"):
            model = torch.nn.parallel.DistributedDataParallel(_model())
            loss = SIGReg(num_projections=64, scope=scope)(model(x[half]), mask[half], step=7)
            loss.backward()  # DDP averages the parameter gradients over ranks
            out[f"sigreg_{scope}"] = (loss.detach(), model.module.weight.grad.clone())
        projector = torch.nn.parallel.DistributedDataParallel(_projector(global_stats=True))
        z = projector(x[half], mask=mask[half])
        loss = _masked_mean(z, mask[half]) * global_share(mask[half].sum()[None])[0]
        loss.backward()
        out["projector"] = (z.detach(), projector.module.fc1.weight.grad.clone(), projector.module.norm.running_mean.clone())
        torch.save(out, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_batch_statistics_match_single_process_per_scope(tmp_path):
    from lerobot_depth_wm.losses.sigreg import SIGReg

    mp.spawn(_worker, args=(2, str(tmp_path / "init"), str(tmp_path)), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in range(2)]
    x, mask = _data()

    model = _model()  # global: the statistic of the whole batch, on every rank
    reference = SIGReg(num_projections=64)(model(x), mask, step=7)
    reference.backward()
    for out in ranks:
        torch.testing.assert_close(out["sigreg_global"][0], reference.detach(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out["sigreg_global"][1], model.weight.grad, rtol=1e-4, atol=1e-6)

    halves = []  # local: each rank's statistic of its own half; DDP's gradient is the mean over ranks
    grads = torch.zeros_like(model.weight)
    for r in range(2):
        m = _model()
        value = SIGReg(num_projections=64, scope="local")(m(x[r * B : (r + 1) * B]), mask[r * B : (r + 1) * B], step=7)
        (value / 2).backward()
        halves.append(value.detach())
        grads += m.weight.grad
    for r, out in enumerate(ranks):
        torch.testing.assert_close(out["sigreg_local"][0], halves[r], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out["sigreg_local"][1], grads, rtol=1e-4, atol=1e-6)
    assert not torch.allclose(halves[0], reference.detach(), rtol=1e-3)  # the test can tell the scopes apart

    projector = _projector(global_stats=False)  # one process: masked BatchNorm and mean over the whole batch
    z = projector(x, mask=mask)
    _masked_mean(z, mask).backward()
    torch.testing.assert_close(torch.cat([ranks[0]["projector"][0], ranks[1]["projector"][0]]), z.detach(), rtol=1e-4, atol=1e-5)
    for out in ranks:
        torch.testing.assert_close(out["projector"][1], projector.fc1.weight.grad, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(out["projector"][2], projector.norm.running_mean, rtol=1e-4, atol=1e-6)
