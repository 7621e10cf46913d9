"""`lerobot-train --policy.type=depth_lewm` trains a few steps on a freshly converted dataset (end to end)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dataset_conversion.convert import convert

TINY = ["--policy.image_size=32", "--policy.patch_size=8", "--policy.encoder_depth=2", "--policy.encoder_heads=2",
        "--policy.encoder_mlp_dim=64", "--policy.embed_dim=32", "--policy.projector_hidden_dim=64",
        "--policy.predictor_depth=2", "--policy.predictor_heads=2", "--policy.predictor_head_dim=16",
        "--policy.predictor_mlp_dim=64", "--policy.sigreg_num_projections=64"]


@pytest.mark.slow
def test_lerobot_train_runs_on_a_converted_synthetic_dataset(tmp_path):
    summary = convert("synthetic", tmp_path / "raw", "local/field", tmp_path / "field", image_size=32, workers=1,
                      progress=False, synthetic=dict(domain="field", n_episodes=2, n_frames=12, image_size=32, seed=0))
    assert summary.episodes == 2
    exe = shutil.which("lerobot-train", path=str(Path(sys.executable).parent)) or "lerobot-train"
    cmd = [exe, "--dataset.repo_id=local/field", f"--dataset.root={tmp_path / 'field'}", "--dataset.video_backend=pyav",
           "--policy.type=depth_lewm", "--policy.device=cpu", "--policy.push_to_hub=false", *TINY,
           "--batch_size=2", "--steps=3", "--save_freq=3", "--log_freq=1", "--num_workers=0",
           f"--output_dir={tmp_path / 'run'}"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    ckpt = tmp_path / "run" / "checkpoints" / "000003" / "pretrained_model"
    assert (ckpt / "model.safetensors").is_file() and (ckpt / "config.json").is_file()
