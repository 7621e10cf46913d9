"""Writes this folder: a tiny depth_lewm training checkpoint and its merged export, saved by lerobot-depth-wm
0.1.0 BEFORE its modules moved into role folders, with reference inputs and outputs. tests/test_saved_before_move.py
loads them with today's code; do not regenerate them with a later version (that would test nothing).

    python tests/data/checkpoint_0_1_0/make.py      (from the repository root; needs the dev install)
"""

import shutil
import sys
import tempfile
from pathlib import Path

import torch
from safetensors.torch import save_file

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))  # tests/ (conftest's dataset writer and TINY_MODEL)

from conftest import TINY_MODEL, write_tiny_dataset  # noqa: E402


def main() -> None:
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_depth_wm import DepthLewmConfig
    from lerobot_depth_wm.cli import main as depth_wm

    for name in ("checkpoint", "export", "reference.safetensors"):
        path = HERE / name
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        ds = write_tiny_dataset(Path(tmp) / "rgbd", "local/rgbd")
        cfg = DepthLewmConfig(**{**TINY_MODEL, "device": "cpu", "push_to_hub": False})
        meta = ds.load().meta
        torch.manual_seed(0)
        policy = make_policy(cfg, ds_meta=meta)
        pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        dataset = ds.load(delta_timestamps=resolve_delta_timestamps(cfg, meta))
        batch = pre(torch.utils.data.default_collate([dataset[i] for i in (0, 5, 20)]))
        with torch.no_grad():  # as a trained checkpoint: branches and AdaLN-zero weights non-zero
            for n, p in policy.named_parameters():
                if n.endswith("branch_b") or "adaLN_modulation" in n:
                    p.normal_(std=0.05)
        policy.train()
        policy.forward(batch)  # BatchNorm statistics move
        for part in (policy, pre, post):
            part.save_pretrained(HERE / "checkpoint")
        policy.eval()
        frames = batch["observation.images.rgb"]  # (3, 4, 3, 32, 32)
        blocks = policy.action_blocks(batch["action"])
        with torch.no_grad():
            z = policy.encode(frames)  # (3, 4, D)
            prediction = policy.predict(z[:, :3], blocks)  # (3, 3, D)
        save_file({"frames": frames.contiguous(), "blocks": blocks.contiguous(), "latents": z.contiguous(),
                   "prediction": prediction.contiguous()}, str(HERE / "reference.safetensors"))
    assert depth_wm(["export", str(HERE / "checkpoint"), str(HERE / "export")]) == 0


if __name__ == "__main__":
    main()
