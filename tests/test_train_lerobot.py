"""End to end through LeRobot's own `lerobot-train` console script (plugin discovered, no plugin flags)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from safetensors import safe_open

from lerobot_depth_wm.train.curves import CURVES_FILE, read_curves

REPO = Path(__file__).parent.parent
LEROBOT_TRAIN = str(Path(sys.executable).parent / "lerobot-train")
TINY_FLAGS = [  # on top of the CPU config: 32 px and a smaller encoder so each step takes ~1 s on 2 cores
    "--policy.image_size=32", "--policy.encoder_depth=2", "--policy.predictor_depth=1",
    "--policy.device=cpu", "--policy.push_to_hub=false",
]


def _run(args: list[str], cwd: Path) -> str:
    # one thread: on a shared 2-core machine a busy second core stalls every multi-threaded op
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([LEROBOT_TRAIN, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out


def _logged_steps(log: str) -> list[dict[str, float]]:
    rows = []
    for line in log.splitlines():
        if " step:" in line and "loss:" in line:
            rows.append({k: float(v) for k, v in re.findall(r"(\w+):(-?[\d.]+(?:e[-+]\d+)?)\b", line.split("ot_train.py")[-1])})
    return rows


@pytest.mark.slow
def test_lerobot_train_depth_lewm_trains_saves_and_resumes(make_dataset, tmp_path):
    ds = make_dataset(image_size=32)
    out = tmp_path / "run"
    log = _run(
        [
            f"--config_path={REPO / 'configs' / 'depth_lewm_cpu.json'}", f"--dataset.repo_id={ds.repo_id}",
            f"--dataset.root={ds.root}", "--dataset.video_backend=pyav", *TINY_FLAGS,
            "--batch_size=4", "--steps=2", "--save_freq=2", "--log_freq=1", f"--output_dir={out}",
        ],
        tmp_path,
    )
    rows = _logged_steps(log)
    assert [r["step"] for r in rows] == [1, 2]
    curve_keys = ("pred_loss", "sigreg_loss", "depth_loss", "latent_std", "effective_rank", "episode_share",
                  "sigreg_floor")
    for key in ("loss", *curve_keys):
        assert all(key in r for r in rows), key
    curves = read_curves(out / CURVES_FILE)  # every step on disk, whatever the logger
    assert [c["step"] for c in curves] == [1, 2] and all(set(curve_keys) <= set(c) for c in curves)
    assert all(0 <= c["episode_share"] <= 1 and 0 < c["effective_rank"] <= 192 for c in curves)
    assert curves[0]["sigreg_floor"] == pytest.approx(1.0525, abs=1e-3)
    ckpt = out / "checkpoints" / "000002" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "depth_lewm" and config["replinear_rank"] == 16 and config["image_size"] == 32
    optimizer = json.loads((ckpt / "train_config.json").read_text())["optimizer"]
    assert optimizer["type"] == "lewm_adamw" and optimizer["fused"] is True  # the policy's preset, resumable
    with safe_open(ckpt / "model.safetensors", framework="pt") as fh:
        keys = set(fh.keys())
        assert int(fh.get_tensor("train_step")) == 2
    assert any(k.endswith("branch_a") for k in keys)  # training checkpoints keep the branches
    assert (ckpt / "policy_preprocessor.json").is_file()
    assert "depth_lewm_depth_to_grayscale" in (ckpt / "policy_preprocessor.json").read_text()

    log = _run(["--resume=true", f"--config_path={ckpt / 'train_config.json'}", "--steps=3"], tmp_path)
    rows = _logged_steps(log)
    assert [r["step"] for r in rows] == [3]
    assert [c["step"] for c in read_curves(out / CURVES_FILE)] == [1, 2, 3]  # the resumed run appends
    with safe_open(out / "checkpoints" / "000003" / "pretrained_model" / "model.safetensors", framework="pt") as fh:
        assert int(fh.get_tensor("train_step")) == 3  # the policy's step counter continued


@pytest.mark.slow
def test_lerobot_train_vanilla_on_a_dataset_without_depth(make_dataset, tmp_path):
    ds = make_dataset(image_size=32, with_depth=False)
    out = tmp_path / "vanilla"
    log = _run(  # plain --policy.type route (no config file): the vanilla baseline by flags
        [
            "--policy.type=depth_lewm", "--policy.depth_weight=0", "--policy.replinear_rank=0",
            "--policy.patch_size=8", "--policy.projector_hidden_dim=256", "--policy.predictor_mlp_dim=256",
            "--policy.sigreg_num_projections=128", f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}",
            "--dataset.video_backend=pyav", *TINY_FLAGS,
            "--batch_size=4", "--steps=1", "--save_freq=1", "--log_freq=1", "--num_workers=0", f"--output_dir={out}",
        ],
        tmp_path,
    )
    rows = _logged_steps(log)
    assert len(rows) == 1 and "pred_loss" in rows[0] and "depth_loss" not in rows[0]
    with safe_open(out / "checkpoints" / "000001" / "pretrained_model" / "model.safetensors", framework="pt") as fh:
        assert not any("branch" in k for k in fh.keys())


@pytest.mark.slow
def test_lerobot_train_refuses_depth_config_on_a_dataset_without_depth(make_dataset, tmp_path):
    ds = make_dataset(image_size=32, with_depth=False, n_episodes=1, n_frames=8)
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [
            LEROBOT_TRAIN, f"--config_path={REPO / 'configs' / 'depth_lewm_cpu.json'}", f"--dataset.repo_id={ds.repo_id}",
            f"--dataset.root={ds.root}", "--dataset.video_backend=pyav", *TINY_FLAGS, "--steps=1",
            f"--output_dir={tmp_path / 'x'}",
        ],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode != 0
    assert "--policy.depth_weight=0" in proc.stdout + proc.stderr
