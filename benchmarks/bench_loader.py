"""Data path: decoded frames per second per loader worker, for each storage LeRobot can load, at 64 and 224 px.

Each storage option is written as a LeRobotDataset v3 (2 episodes x 60 frames of moving smooth texture,
RGB + native depth map) and read the way `lerobot-train` reads it: `dataset[i]` returns a training clip
of history_size + 1 = 4 frames (the policy's delta timestamps), in one process, i.e. one DataLoader worker.
Frames/s counts RGB frames delivered; every option also delivers the clip's depth maps.

  video   RGB and depth as video (the converter's storage today): PyAV seeks and decodes each clip
  image   RGB as PNG images and depth as lossless 16-bit images inside the parquet files (use_videos=False)

    python benchmarks/bench_loader.py                  # ~2-4 min on 2 cores
    python benchmarks/bench_loader.py --sizes 224 --items 100

A GPU training at R samples/s needs about R * 4 / (frames/s per worker) workers (4 RGB frames per sample).
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from pathlib import Path

import numpy as np

from dataset_conversion.depth import depth_encoder_config
from dataset_conversion.writer import quiet_encoders

RGB, DEPTH = "observation.images.rgb", "observation.images.depth"
CLIP = [-0.3, -0.2, -0.1, 0.0]  # 4 frames at 10 Hz, the policy's observation delta timestamps (history 3)


def write_dataset(root: Path, size: int, storage: str, episodes: int = 2, frames: int = 60):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    hwc = ["height", "width", "channels"]
    features = {
        RGB: {"dtype": storage, "shape": (size, size, 3), "names": hwc},
        DEPTH: {"dtype": storage, "shape": (size, size, 1), "names": hwc, "info": {"is_depth_map": True}},
        "action": {"dtype": "float32", "shape": (3,), "names": ["v_forward", "v_left", "yaw_rate"]},
    }
    video = {"depth_encoder": depth_encoder_config()} if storage == "video" else {}  # the converter's depth video
    ds = LeRobotDataset.create("bench/loader", fps=10, features=features, root=root, use_videos=storage == "video", **video)
    yy, xx = np.meshgrid(np.linspace(0, 1, size), np.linspace(0, 1, size), indexing="ij")
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        for i in range(frames):
            u, v = xx + 0.02 * i, yy + 0.01 * i
            rgb = np.stack([np.sin(9 * u), np.sin(7 * v), np.cos(5 * (u + v))], -1) * 0.45 + 0.5
            rgb = rgb + rng.normal(0, 0.03, rgb.shape)  # sensor noise: real frames do not compress to nothing
            depth_mm = ((0.2 + 2.8 * ((v + 0.3 * np.sin(4 * u)) % 1.0)) * 1000).astype(np.uint16)
            ds.add_frame({RGB: (rgb.clip(0, 1) * 255).astype(np.uint8), DEPTH: depth_mm[..., None],
                          "action": np.zeros(3, np.float32), "task": "drive"})
        with quiet_encoders():
            ds.save_episode()
    ds.finalize()


def frames_per_second(root: Path, items: int) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("bench/loader", root=root, video_backend="pyav",
                        delta_timestamps={RGB: CLIP, DEPTH: CLIP, "action": [0.0]})
    order = random.Random(0).choices(range(len(ds)), k=items + 5)
    for i in order[:5]:  # open files / warm caches
        ds[i]
    t0 = time.perf_counter()
    for i in order[5:]:
        item = ds[i]
        assert item[RGB].shape[0] == len(CLIP)
    return items * len(CLIP) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 224], help="image sides in pixels (default 64 224)")
    parser.add_argument("--storage", nargs="+", choices=("video", "image"), default=["video", "image"])
    parser.add_argument("--items", type=int, default=60, help="clips read per measurement (default 60)")
    parser.add_argument("--samples-per-s", type=float, default=5000.0,
                        help="GPU training rate to size the loader for (default 5000: an H100 at ~30%% MFU, 224 px)")
    args = parser.parse_args()
    from lerobot_depth_wm.video_backend import quiet_torchcodec_probe

    quiet_torchcodec_probe()

    print(f"one worker, clips of {len(CLIP)} frames + depth, PyAV")
    for size in args.sizes:
        for storage in args.storage:
            with tempfile.TemporaryDirectory() as tmp:
                root = Path(tmp) / "ds"
                write_dataset(root, size, storage)
                fps = frames_per_second(root, args.items)
                disk = sum(f.stat().st_size for f in root.rglob("*") if f.is_file()) / 120
            workers = args.samples_per_s * len(CLIP) / fps
            print(f"  {size:4d} px  {storage:6s} {fps:9.1f} RGB frames/s per worker   {disk / 1024:7.1f} KiB/frame on disk"
                  f"   -> {workers:6.0f} workers for {args.samples_per_s:.0f} samples/s")


if __name__ == "__main__":
    main()
