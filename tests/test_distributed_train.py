"""`lerobot-train` under torchrun: 2 processes on one machine, and 2 one-process "nodes" meeting at a
rendezvous on 127.0.0.1, each take the same first step as ONE process on the concatenated global batch.

Equal means, in float32 with dropout off (its masks are per-rank random draws) and the same seed: the
logged loss terms and gradient norm (to the 3 decimals LeRobot logs), the AdamW moments after the step
(exp_avg = 0.1 g and exp_avg_sq = 0.001 g^2, i.e. the clipped gradient itself; rtol 1e-3), the BatchNorm
running statistics (the global batch's mean and variance) and every weight (rtol 1e-4 of the update).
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
FLAGS = [  # tiny model; dropout off so one process and two draw the same function
    f"--config_path={REPO / 'configs' / 'depth_lewm_cpu.json'}", "--dataset.video_backend=pyav",
    "--policy.image_size=32", "--policy.encoder_depth=2", "--policy.predictor_depth=1", "--policy.device=cpu",
    "--policy.push_to_hub=false", "--policy.predictor_dropout=0", "--policy.optimizer_lr=1e-3",
    "--steps=1", "--save_freq=1", "--log_freq=1", "--num_workers=0",
]
TERMS = ("loss", "grdn", "pred_loss", "sigreg_loss", "depth_loss")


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
    for name, value in ref["optimizer"].items():
        torch.testing.assert_close(got["optimizer"][name], value, rtol=1e-3, atol=1e-9, msg=name)
    for name, value in ref["model"].items():
        torch.testing.assert_close(got["model"][name], value, rtol=1e-4, atol=1e-6, msg=name)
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
    """The multi-node recipe: one torchrun launcher per machine, `--nnodes 2 --node_rank R`, c10d rendezvous."""
    out = tmp_path / "nodes"
    endpoint = f"127.0.0.1:{_free_port()}"
    nodes = []
    for rank in (1, 0):  # node 0 hosts the rendezvous store
        launcher = [
            str(BIN / "torchrun"), "--nnodes", "2", "--nproc_per_node", "1", "--node_rank", str(rank),
            "--rdzv_backend", "c10d", "--rdzv_endpoint", endpoint, "--rdzv_id", "depth_lewm_test",
        ]
        args = [*launcher, str(BIN / "lerobot-train"), *FLAGS, f"--dataset.repo_id={dataset.repo_id}",
                f"--dataset.root={dataset.root}", f"--batch_size={PER_RANK_BATCH}", f"--output_dir={out}"]
        nodes.append(subprocess.Popen(args, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    logs = [node.communicate(timeout=300)[0] for node in nodes]
    assert [node.returncode for node in nodes] == [0, 0], logs[1][-3000:] + logs[0][-3000:]
    _assert_same_step(logs[1], out, one_process)  # node 0's process is the main one: it logs and saves
