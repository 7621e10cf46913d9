"""`depth-wm export CHECKPOINT_DIR OUT_DIR`: fold RepLinear branches into the base weights, write a
deployable LeRobot pretrained-model folder.

The output has the vanilla architecture (config.json with replinear_rank=0, no branch tensors in
model.safetensors, float32 weights) plus the checkpoint's processors, and loads with
`DepthLewmPolicy.from_pretrained(OUT_DIR)` or LeRobot's `--policy.path=OUT_DIR`. Training checkpoints are
left untouched (they keep the branches so `--resume=true` works).
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import tempfile
from pathlib import Path

import torch

from lerobot_depth_wm.errors import CheckpointError

PROCESSOR_PATTERNS = ("policy_preprocessor*", "policy_postprocessor*")


def merge_policy(policy):
    """A new eval-mode DepthLewmPolicy with replinear_rank=0 whose float32 weights fold in every branch.

    The result computes the same function as `policy` in eval mode (relative error ~1e-6 in float32).
    """
    from lerobot_depth_wm.model.replinear import merged_state_dict
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

    config = dataclasses.replace(policy.config, replinear_rank=0, pretrained_path=None)
    merged = DepthLewmPolicy(config)
    merged.load_state_dict(merged_state_dict(policy), strict=True)
    return merged.to(dtype=torch.float32, device=next(policy.parameters()).device).eval()


def resolve_pretrained_dir(path: Path) -> Path:
    """Accept a pretrained_model folder, a checkpoint step folder, or a training output dir (uses `last`)."""
    for candidate in (path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if (candidate / "config.json").is_file():
            return candidate
    raise CheckpointError(
        f"No config.json under {path}: pass OUTPUT_DIR, OUTPUT_DIR/checkpoints/<step>, or its pretrained_model folder."
    )


def export_checkpoint(checkpoint_dir: Path, out_dir: Path, overwrite: bool = False, onnx: bool = False) -> Path:
    """Merge `checkpoint_dir` into `out_dir` (written atomically: nothing half-written on failure).

    `onnx` also writes the RGB-only frame step as `model.onnx` (lerobot_depth_wm/onnx_export.py)."""
    source = resolve_pretrained_dir(Path(checkpoint_dir))
    out_dir = Path(out_dir)
    if out_dir.exists() and not overwrite:
        raise CheckpointError(f"{out_dir} already exists; choose a new OUT_DIR or pass --overwrite.")
    policy = _load_cpu(source)
    merged = merge_policy(policy)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir.parent, prefix=f".{out_dir.name}.") as tmp:
        staging = Path(tmp) / "export"
        merged.save_pretrained(staging)
        for pattern in PROCESSOR_PATTERNS:
            for file in sorted(source.glob(pattern)):
                shutil.copy2(file, staging / file.name)
        if onnx:
            from lerobot_depth_wm.onnx_export import ONNX_NAME, export_onnx

            export_onnx(merged, staging / ONNX_NAME)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        staging.rename(out_dir)
    return out_dir


def _load_cpu(source: Path):
    from lerobot.configs import PreTrainedConfig

    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy, check_pretrained_folder

    check_pretrained_folder(source)  # before draccus parses a foreign config
    config = PreTrainedConfig.from_pretrained(source)
    config.device = "cpu"
    return DepthLewmPolicy.from_pretrained(source, config=config)


def configure_export_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint_dir",
        type=Path,
        help="training output dir (uses checkpoints/last), a checkpoints/<step> folder, or its pretrained_model folder",
    )
    parser.add_argument("out_dir", type=Path, help="folder to write (must not exist unless --overwrite)")
    parser.add_argument("--overwrite", action="store_true", help="replace OUT_DIR if it exists")
    parser.add_argument(
        "--onnx",
        action="store_true",
        help="also write OUT_DIR/model.onnx: the RGB-only frame step (encode the newest frame, predict the next "
        "latent) for ONNX Runtime; needs the onnx extra",
    )


def run_export(args: argparse.Namespace) -> int:
    out = export_checkpoint(args.checkpoint_dir, args.out_dir, overwrite=args.overwrite, onnx=args.onnx)
    print(f"Exported merged policy to {out}")
    return 0
