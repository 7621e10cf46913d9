"""`lerobot-train`'s own step split at the CPU study's recipe: `updt_s` (forward, backward, optimizer) and `data_s`
(the DataLoader's next batch, LeRobot's uint8 -> float, the preprocessor), per precision and data path.

Two measurements, on the built-in field scenes (8 training episodes of 500 frames at 64 px, converted here once):

  loop     stock `lerobot-train --config_path=configs/depth_lewm_cpu_study.json` (batch 128, frameskip 5, the
           decoded-frame cache), vanilla, --steps (default 60) with a log line every 20 steps; the LAST log line's
           updt_s / data_s (the first epoch decodes every video file once and is not in it). Once per precision:
           `auto` (what the config trains in here: bf16 on a CPU with AMX or AVX512-BF16, float32 elsewhere) and,
           where that is bf16, `--policy.dtype=float32` beside it.
  reader   the data side alone, in this process: a batch of 128 study clips (RGB + depth + actions) through
           LeRobot's reader and through the plugin's clip reader (train/clip_reader.py), both served by the
           decoded-frame cache, + LeRobot's uint8 -> float and the policy's preprocessor; best of 5 batches.

    python benchmarks/bench_train_loop.py                      # ~6 min (AVX2-only CPU) on 2 cores
    python benchmarks/bench_train_loop.py --only reader

Run it on a quiet machine: both halves of the split stretch with whatever else runs on the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
STUDY_CONFIG = REPO / "configs" / "depth_lewm_cpu_study.json"
LOG_LINE = re.compile(r"step:(\d+)\S* .*updt_s:([\d.]+) data_s:([\d.]+)")


def convert_field(root: Path, episodes: int, frames: int) -> None:
    subprocess.run([str(Path(sys.executable).parent / "depth-wm"), "convert", "synthetic", "--repo-id", "local/bench_field",
                    "--root", str(root), "--image-size", "64", "--domain", "field", "--episodes", str(episodes),
                    "--frames", str(frames), "--seed", "3", "--no-progress"], check=True, stdout=subprocess.DEVNULL)


def train_split(root: Path, out: Path, steps: int, dtype: str | None) -> tuple[int, float, float]:
    """(step, updt_s, data_s) of the last log line of a vanilla lerobot-train run at the study recipe."""
    cmd = [str(Path(sys.executable).parent / "lerobot-train"), f"--config_path={STUDY_CONFIG}",
           "--dataset.repo_id=local/bench_field", f"--dataset.root={root}", "--dataset.video_backend=pyav",
           "--policy.depth_weight=0.0", "--policy.replinear_rank=0", f"--steps={steps}", "--log_freq=20",
           f"--save_freq={steps}", f"--output_dir={out}"] + ([f"--policy.dtype={dtype}"] if dtype else [])
    run = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, HF_HUB_OFFLINE="1"))
    if run.returncode != 0:
        raise SystemExit(f"lerobot-train failed ({run.returncode}):\n{run.stderr[-3000:]}")
    lines = LOG_LINE.findall(run.stdout + run.stderr)
    step, updt, data = lines[-1]
    return int(step), float(updt), float(data)


def reader_split(root: Path, rounds: int = 5) -> dict[str, dict[str, float]]:
    """ms per batch of 128 study clips: next batch, uint8 -> float, preprocessor; per reader."""
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.sampler import EpisodeAwareSampler
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_depth_wm import DepthLewmConfig, make_depth_lewm_pre_post_processors
    from lerobot_depth_wm.train import clip_reader, frame_cache

    policy = json.loads(STUDY_CONFIG.read_text())["policy"]
    frame_cache.install(policy["frame_cache_mb"])
    fps = 10
    N, f = policy["history_size"], policy["frameskip"]
    clip = [(i - N) * f / fps for i in range(N + 1)]
    windows = {"observation.images.rgb": clip, "observation.images.depth": clip,
               "action": [d / fps for d in range(-N * f, 0)]}
    results = {}
    for name in ("lerobot", "clip_reader"):
        dataset = LeRobotDataset("local/bench_field", root=root, delta_timestamps=windows, video_backend="pyav",
                                 return_uint8=True)
        if name == "clip_reader":
            assert clip_reader.install(dataset)
        features = dataset_to_policy_features(dataset.meta.features)
        cfg = DepthLewmConfig(image_size=64, patch_size=8, device="cpu", frameskip=f, input_features={
            k: v for k, v in features.items() if v.type is not FeatureType.ACTION},
            output_features={k: v for k, v in features.items() if v.type is FeatureType.ACTION})
        preprocessor, _ = make_depth_lewm_pre_post_processors(cfg, dataset_stats=dataset.meta.stats)
        sampler = EpisodeAwareSampler(dataset.meta.episodes["dataset_from_index"],
                                      dataset.meta.episodes["dataset_to_index"], shuffle=True, seed=0)
        loader = torch.utils.data.DataLoader(dataset, batch_size=128, sampler=sampler, num_workers=0)
        batches = iter(loader)
        next(batches)  # fills the frame cache's files the first batch touches; the rest below
        for _ in range(2):
            next(batches)
        best = {"next": float("inf"), "uint8_to_float": float("inf"), "preprocessor": float("inf")}
        for _ in range(rounds):
            t0 = time.perf_counter()
            batch = next(batches)
            t1 = time.perf_counter()
            for key in dataset.meta.camera_keys:  # lerobot-train's own conversion, inside data_s
                if key in batch and batch[key].dtype == torch.uint8:
                    batch[key] = batch[key].to(dtype=torch.float32) / 255.0
            t2 = time.perf_counter()
            preprocessor(batch)
            t3 = time.perf_counter()
            for key, value in (("next", t1 - t0), ("uint8_to_float", t2 - t1), ("preprocessor", t3 - t2)):
                best[key] = min(best[key], 1000 * value)
        results[name] = best
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", choices=("loop", "reader"), default=["loop", "reader"],
                        help="which measurements to run (default: both)")
    parser.add_argument("--steps", type=int, default=60, help="lerobot-train steps per run (default 60)")
    parser.add_argument("--episodes", type=int, default=8, help="field episodes to convert (default 8)")
    parser.add_argument("--frames", type=int, default=500, help="frames per episode (default 500)")
    args = parser.parse_args()
    import torch

    from lerobot_depth_wm.common.precision import auto_dtype, cpu_description

    print(f"CPU: {cpu_description()}; torch {torch.__version__}, {torch.get_num_threads()} threads; "
          f"`dtype: auto` trains in {auto_dtype('cpu')} here")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "field"
        convert_field(root, args.episodes, args.frames)
        if "reader" in args.only:
            res = reader_split(root)
            print("\n[reader] ms per batch of 128 study clips (best of 5), frame cache on:")
            for name, parts in res.items():
                total = sum(parts.values())
                print(f"  {name:12s} next {parts['next']:7.1f}  uint8->float {parts['uint8_to_float']:5.1f}  "
                      f"preprocessor {parts['preprocessor']:5.1f}  = {total:7.1f} ms")
            print(f"  -> clip reader / LeRobot's reader, whole data side: "
                  f"{sum(res['lerobot'].values()) / sum(res['clip_reader'].values()):.1f}x faster")
        if "loop" in args.only:
            dtypes = [None] + (["float32"] if auto_dtype("cpu") == "bfloat16" else [])
            split = {}
            for dtype in dtypes:
                name = f"policy.dtype={dtype or 'auto (' + auto_dtype('cpu') + ')'}"
                split[name] = train_split(root, Path(tmp) / f"run_{dtype or 'auto'}", args.steps, dtype)
            print(f"\n[loop] lerobot-train, study recipe (batch 128), vanilla, last log line of {args.steps} steps:")
            for name, (step, updt, data) in split.items():
                print(f"  {name:32s} step {step}: updt_s {updt:.3f}  data_s {data:.3f}  "
                      f"data_s / updt_s = {data / updt:.1%} (target <= 15 %)")
            if len(split) == 2:
                (_, bf16, _), (_, fp32, _) = split.values()
                print(f"  -> updt_s float32 / bf16 = {fp32 / bf16:.2f}x (target >= 1.8x on a native-bf16 CPU)")


if __name__ == "__main__":
    main()
