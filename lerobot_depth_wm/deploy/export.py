"""`depth-wm export CHECKPOINT_DIR OUT_DIR`: fold RepLinear branches into the base weights, write a
deployable LeRobot pretrained-model folder.

The output has the vanilla architecture (config.json with replinear_rank=0, no branch tensors in
model.safetensors, float32 weights) plus the checkpoint's processors, and loads with
`DepthLewmPolicy.from_pretrained(OUT_DIR)` or LeRobot's `--policy.path=OUT_DIR`. Training checkpoints are
left untouched (they keep the branches so `--resume=true` works): OUT_DIR may not be, contain or lie inside
the checkpoint or any training run, and `--overwrite` only replaces a previous export (recognised by the
marker file export writes last). The folder is built in a hidden sibling `.OUT_DIR.partial/` and renamed
into place when complete, so an interrupted export never leaves a folder that loads.
"""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

from lerobot_depth_wm.common.pretrained_files import (
    check_output_dir,
    check_pretrained_files,
    find_pretrained_dir,
    load_config,
    replace_dir,
    staging_dir,
    write_marker,
)
from lerobot_depth_wm.common.safe_write import writing

PROCESSOR_PATTERNS = ("policy_preprocessor*", "policy_postprocessor*")


def merge_policy(policy):
    """A new eval-mode DepthLewmPolicy with replinear_rank=0 whose float32 weights fold in every branch.

    The result computes the same function as `policy` in eval mode (relative error ~1e-6 in float32).
    """
    return policy.merged()


def export_checkpoint(checkpoint_dir: Path, out_dir: Path, overwrite: bool = False, onnx: bool = False,
                      aoti: bool = False, precision: str = "auto", max_autotune: bool = True,
                      aoti_monitor: bool = False) -> Path:
    """Merge `checkpoint_dir` into `out_dir` (written atomically: nothing half-written on failure).

    `onnx` also writes the RGB-only frame step as `model.onnx` (lerobot_depth_wm/deploy/onnx_export.py); `aoti` writes
    it as an AOTInductor package for this CPU in `precision`, its GEMM kernels chosen by timing them if
    `max_autotune` (lerobot_depth_wm/deploy/aoti_export.py); `aoti_monitor` packages the surprise monitor's step so."""
    checkpoint_dir = Path(checkpoint_dir)
    source = find_pretrained_dir(checkpoint_dir)
    out_dir = check_output_dir(out_dir, [checkpoint_dir, source], flag="OUT_DIR", overwrite=overwrite)
    staging = staging_dir(out_dir)
    # One export per OUT_DIR at a time; a full disk and SIGTERM / SIGHUP end in one line (common/safe_write.py).
    with writing(out_dir, what="OUT_DIR", staging=staging) as output:
        check_output_dir(out_dir, [checkpoint_dir, source], flag="OUT_DIR", overwrite=overwrite)  # again, locked
        check_pretrained_files(source, merged=False)  # ours and readable, before its size is read from it
        output.require(export_bytes(source, onnx=onnx))
        _export_locked(source, out_dir, staging, onnx, aoti, precision, max_autotune, aoti_monitor)
    return out_dir


def export_bytes(source: Path, onnx: bool = False) -> int:
    """The size of the merged export of pretrained folder `source` (float32 base weights, processors,
    config), from the weights' header: the free space checked before exporting (the AOTI packages are extra)."""
    from lerobot_depth_wm.common.pretrained_files import BRANCH_SUFFIXES, WEIGHTS_FILE, read_safetensors_header

    shapes = read_safetensors_header(source / WEIGHTS_FILE)
    weights = sum(4 * math.prod(shape) for name, shape in shapes.items() if not name.endswith(BRANCH_SUFFIXES))
    extra = sum(f.stat().st_size for pattern in PROCESSOR_PATTERNS for f in source.glob(pattern))
    return weights * (2 if onnx else 1) + extra


def _export_locked(source: Path, out_dir: Path, staging: Path, onnx: bool, aoti: bool, precision: str,
                   max_autotune: bool, aoti_monitor: bool) -> None:
    policy = _load_cpu(source)
    merged = merge_policy(policy)
    shutil.rmtree(staging, ignore_errors=True)  # left by an interrupted export
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    try:
        merged.save_pretrained(staging)
        for pattern in PROCESSOR_PATTERNS:
            for file in sorted(source.glob(pattern)):
                shutil.copy2(file, staging / file.name)
        check_pretrained_files(staging, merged=True)
        if onnx:
            from lerobot_depth_wm.deploy.onnx_export import ONNX_NAME, export_onnx

            export_onnx(merged, staging / ONNX_NAME)
        if aoti or aoti_monitor:
            from lerobot_depth_wm.deploy.aoti_export import package_files, write_frame_step_package
            from lerobot_depth_wm.deploy.steps import FrameStep, SurpriseStep

            for step, what, wanted in ((FrameStep, "frame step", aoti), (SurpriseStep, "monitor's step", aoti_monitor)):
                if not wanted:
                    continue
                print(f"Compiling the {what} into {package_files(step)[0]} for this CPU (1-4 min on 2 cores)...",
                      flush=True)
                meta = write_frame_step_package(merged, staging, precision, max_autotune, step)
                ms = meta["step_ms_at_build"]
                print(f"  {meta['precision']}, {meta['compile_s']:.0f} s to compile; {ms['package']:.1f} ms per step "
                      f"against {ms['eager']:.1f} ms eager, timed just now")
                if ms["package"] >= ms["eager"]:
                    print("  The package ran no faster than the eager step: its kernels were chosen by timing them, "
                          "which a busy machine can mislead; export again when the machine is quiet.")
        write_marker(staging, source)
        replace_dir(staging, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _load_cpu(source: Path):
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

    check_pretrained_files(source, merged=False)  # before draccus parses a foreign config
    config = load_config(source)
    config.device = "cpu"
    return DepthLewmPolicy.from_pretrained(source, config=config)


def configure_export_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint_dir",
        type=Path,
        help="training output dir (uses checkpoints/last), a checkpoints/<step> folder, or its pretrained_model folder",
    )
    parser.add_argument(
        "out_dir", type=Path,
        help="folder to write: new, or a previous export with --overwrite; never inside the checkpoint or a training run",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace OUT_DIR if it holds a previous export")
    parser.add_argument(
        "--onnx",
        action="store_true",
        help="also write OUT_DIR/model.onnx: the RGB-only frame step (encode the newest frame, predict the next "
        "latent) for ONNX Runtime; needs the onnx extra",
    )
    parser.add_argument(
        "--aoti",
        action="store_true",
        help="also write OUT_DIR/frame_step.pt2: the same frame step compiled ahead of time by AOTInductor for THIS "
        "CPU and torch (load with lerobot_depth_wm.deploy.aoti_export.load_frame_step, no compiling per process); takes "
        "1-4 min on 2 cores, needs a C++ compiler. Run it on the deployment machine",
    )
    parser.add_argument(
        "--aoti-monitor",
        action="store_true",
        help="also write OUT_DIR/surprise_step.pt2: the surprise monitor's step (encode the new frame, predict it "
        "from the history) compiled the same way, so `depth-wm monitor OUT_DIR ... --compile` starts in seconds "
        "instead of compiling for 1-2.5 min",
    )
    parser.add_argument(
        "--precision",
        choices=("auto", "bf16", "fp32"),
        default=None,
        help="precision of the --aoti / --aoti-monitor packages (default auto: bf16 on CPUs with AMX or AVX512-BF16, fp32 elsewhere)",
    )
    parser.add_argument(
        "--no-autotune",
        action="store_true",
        help="build the packages without max_autotune (inductor's default kernels instead of the fastest it "
        "times): 2-3x quicker to build; on an AVX2 CPU in fp32 the frame step ran as fast, the monitor's step "
        "15-45%% slower; in bf16 on an AMX CPU the frame step was up to ~20%% slower (benchmarks/RESULTS.md)",
    )


def run_export(args: argparse.Namespace) -> int:
    if (args.precision is not None or args.no_autotune) and not (args.aoti or args.aoti_monitor):
        from lerobot_depth_wm.common.errors import ConfigError

        flag = "--precision" if args.precision is not None else "--no-autotune"
        raise ConfigError(f"{flag} applies to the --aoti / --aoti-monitor packages: add one, or drop {flag}.")
    out = export_checkpoint(args.checkpoint_dir, args.out_dir, overwrite=args.overwrite, onnx=args.onnx,
                            aoti=args.aoti, precision=args.precision or "auto", max_autotune=not args.no_autotune,
                            aoti_monitor=args.aoti_monitor)
    print(f"Exported merged policy to {out}")
    return 0
