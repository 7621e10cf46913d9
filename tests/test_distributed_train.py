"""`lerobot-train` under torchrun: 2 processes on one machine, and 2 one-process "nodes" meeting at a
rendezvous on 127.0.0.1, each take the same first step as ONE process on the concatenated global batch.

Equal means, in float32 with dropout off (its masks are per-rank random draws) and the same seed: the
logged loss terms and gradient norm (to the 3 decimals LeRobot logs), the gradient of the step (AdamW's
exp_avg = 0.1 g after one step; rtol 1e-3, atol 1e-4 of the tensor's largest or 1e-7: the
final LayerNorm bias, whose gradient BatchNorm makes zero, holds float noise only), the BatchNorm running
statistics (the global batch's mean and variance; rtol 1e-4) and the updated weights (to 1e-3 of the
learning rate, wherever the gradient is clear of AdamW's eps).
That holds because sigreg_scope="global" (the default) makes SIGReg, the projector BatchNorm and the masked
loss means statistics of the global batch; accelerate gives rank r the r-th sampler batch, so ranks 0 and 1
hold the first and second half of what one process reads at the doubled batch size.
"""

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

REPO = Path(__file__).parent.parent
BIN = Path(sys.executable).parent
PER_RANK_BATCH = 2
FLAGS = [  # tiny model; dropout off so one process and two draw the same function; float32, not `dtype: auto`'s
    # bf16 on a native-bf16 CPU, whose rounding differs between a batch of 4 and two of 2 far beyond these tolerances
    f"--config_path={REPO / 'configs' / 'depth_lewm_cpu.json'}", "--dataset.video_backend=pyav",
    "--policy.dtype=float32", "--policy.teacher_dtype=float32",
    "--policy.image_size=32", "--policy.encoder_depth=2", "--policy.predictor_depth=1", "--policy.device=cpu",
    "--policy.push_to_hub=false", "--policy.predictor_dropout=0", "--policy.optimizer_lr=0.001",
    "--steps=1", "--save_freq=1", "--log_freq=1", "--num_workers=0",
]
TERMS = ("loss", "grdn", "pred_loss", "sigreg_loss", "depth_loss")
LR, BETA1 = 1e-3, 0.9


def _env() -> dict:
    # one thread per process: on a shared 2-core machine a busy second core stalls every multi-threaded op
    return {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _logged_step(log: str) -> dict[str, float]:
    line = next(line for line in log.splitlines() if " step:1 " in line)
    return {k: float(v) for k, v in re.findall(r"(\w+):(-?[\d.]+(?:e[-+]\d+)?)\b", line.split("ot_train.py")[-1])}


def _train(ds, out: Path, launcher: list[str], batch_size: int) -> str:
    args = [*launcher, str(BIN / "lerobot-train"), *FLAGS, f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}",
            f"--batch_size={batch_size}", f"--output_dir={out}"]
    proc = subprocess.run(args, cwd=out.parent, env=_env(), capture_output=True, text=True, timeout=300)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    return log


def policy_parameters(out: Path):
    from lerobot_depth_wm import DepthLewmPolicy

    policy = DepthLewmPolicy.from_pretrained(out / "checkpoints" / "000001" / "pretrained_model")
    return [(n, p) for n, p in policy.named_parameters() if p.requires_grad]


def _checkpoint(out: Path) -> dict[str, dict[str, torch.Tensor]]:
    step = out / "checkpoints" / "000001"
    return {
        "model": load_file(step / "pretrained_model" / "model.safetensors"),
        "optimizer": load_file(step / "training_state" / "optimizer_state.safetensors"),
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from conftest import write_tiny_dataset

    return write_tiny_dataset(tmp_path_factory.mktemp("ddp") / "tiny", "local/tiny", n_episodes=2, n_frames=12)


@pytest.fixture(scope="module")
def one_process(dataset, tmp_path_factory):
    """The reference: one process, batch 2 x PER_RANK_BATCH."""
    out = tmp_path_factory.mktemp("one") / "run"
    log = _train(dataset, out, [], 2 * PER_RANK_BATCH)
    from lerobot_depth_wm import DepthLewmPolicy

    init = DepthLewmPolicy.from_pretrained(out / "checkpoints" / "000001" / "pretrained_model")
    return _logged_step(log), _checkpoint(out), init


def _assert_same_step(log: str, out: Path, one_process) -> None:
    ref_logs, ref, _ = one_process
    assert f"Effective batch size: {PER_RANK_BATCH} x 2 = {2 * PER_RANK_BATCH}" in log  # two ranks really ran
    logs = _logged_step(log)
    for term in TERMS:  # LeRobot logs the mean over ranks; ours are the global-batch values
        assert logs[term] == pytest.approx(ref_logs[term], abs=1.5e-3), term
    got = _checkpoint(out)
    names = [n for n, p in policy_parameters(out)]  # optimizer state i belongs to the i-th trained parameter
    for i, name in enumerate(names):
        grad_ref = ref["optimizer"][f"state/{i}/exp_avg"] / (1 - BETA1)  # the clipped gradient of the step
        grad = got["optimizer"][f"state/{i}/exp_avg"] / (1 - BETA1)
        scale = grad_ref.abs().max().item()
        torch.testing.assert_close(grad, grad_ref, rtol=1e-3, atol=max(1e-4 * scale, 1e-7), msg=name)  # 1e-7: noise floor
        # AdamW's first update is lr * g / (|g| + eps): where |g| is not far above eps=1e-8 it is ill-conditioned,
        # so the weights are compared where the gradient is clear of it.
        clear = grad_ref.abs() > 1e-6
        torch.testing.assert_close(got["model"][name][clear], ref["model"][name][clear], rtol=1e-6, atol=LR * 1e-3, msg=name)
    for name in (n for n in ref["model"] if "running_" in n):  # BatchNorm: the global batch's statistics
        torch.testing.assert_close(got["model"][name], ref["model"][name], rtol=1e-4, atol=1e-6, msg=name)
    from lerobot_depth_wm import DepthLewmPolicy

    policy = DepthLewmPolicy.from_pretrained(out / "checkpoints" / "000001" / "pretrained_model")  # loads strictly
    assert int(policy.train_step) == 1


@pytest.mark.slow
def test_two_processes_take_the_step_of_one_process_on_the_global_batch(dataset, one_process, tmp_path):
    out = tmp_path / "ddp"
    log = _train(dataset, out, [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", "2"], PER_RANK_BATCH)
    _assert_same_step(log, out, one_process)


@pytest.mark.slow
def test_two_nodes_meeting_at_a_rendezvous_take_the_same_step(dataset, one_process, tmp_path):
    """The multi-node recipe: one torchrun launcher per machine, `--nnodes 2 --node_rank R`, node 0's address
    as the rendezvous endpoint (`--master_addr/--master_port`)."""
    out = tmp_path / "nodes"
    port = str(_free_port())
    nodes = []
    for rank in (1, 0):
        launcher = [
            str(BIN / "torchrun"), "--nnodes", "2", "--nproc_per_node", "1", "--node_rank", str(rank),
            "--master_addr", "127.0.0.1", "--master_port", port,
        ]
        args = [*launcher, str(BIN / "lerobot-train"), *FLAGS, f"--dataset.repo_id={dataset.repo_id}",
                f"--dataset.root={dataset.root}", f"--batch_size={PER_RANK_BATCH}", f"--output_dir={out}"]
        nodes.append(subprocess.Popen(args, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    logs = [node.communicate(timeout=300)[0] for node in nodes]
    assert [node.returncode for node in nodes] == [0, 0], logs[1][-3000:] + logs[0][-3000:]
    assert "Effective batch size" not in logs[0]  # node 1 runs rank 1, which neither logs nor saves
    _assert_same_step(logs[1], out, one_process)  # node 0 runs rank 0, the main process
