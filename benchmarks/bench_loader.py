"""Data path: decoded frames per second per loader worker, for each storage LeRobot can load, at 64 and 224 px.

Each storage option is written as a LeRobotDataset v3 (2 episodes x 60 frames of moving smooth texture,
RGB + native depth map) and read the way `lerobot-train` reads it: `dataset[i]` returns a training clip
of history_size + 1 = 4 frames (the policy's delta timestamps, also on `observation.state`, and the 3 actions
in between), in one process, i.e. one DataLoader worker. Frames/s counts RGB frames delivered; every option
also delivers the clip's depth maps.

  video        RGB and depth as video (the converter's storage): RGB AV1 (LeRobot's default, GOP 2), depth
               12-bit lossless all-intra HEVC; PyAV seeks once per clip and video key and decodes forward
  image        RGB as PNG and depth as lossless 16-bit TIFF inside the parquet files (use_videos=False)
  depth-image  RGB as video, depth as 16-bit TIFF images in the parquet files

LeRobot 0.6.1 reads image columns through the HF dataset's row access, which decodes every image column of
every row it touches: a clip costs 32 image decodes for the 8 it returns (18 without the state and action
windows), which is why image storage is slower than video here although a PNG decodes faster than a clip.

    python benchmarks/bench_loader.py                  # ~2-4 min on 2 cores
    python benchmarks/bench_loader.py --sizes 224 --items 100

A GPU training that consumes F RGB frames/s (4 per sample) needs F / (frames/s per worker) workers.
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
STATE = "observation.state"
CLIP = [-0.3, -0.2, -0.1, 0.0]  # 4 frames at 10 Hz, the policy's observation delta timestamps (history 3)
ACTIONS = [-0.3, -0.2, -0.1]  # the policy's action delta timestamps
# storage option -> (RGB dtype, depth dtype)
STORAGE = {"video": ("video", "video"), "image": ("image", "image"), "depth-image": ("video", "image")}


def frame(size: int, i: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Frame i of a moving smooth texture: (size, size, 3) uint8 RGB with sensor noise, (size, size) uint16 mm."""
    yy, xx = np.meshgrid(np.linspace(0, 1, size), np.linspace(0, 1, size), indexing="ij")
    u, v = xx + 0.02 * i, yy + 0.01 * i
    rgb = np.stack([np.sin(9 * u), np.sin(7 * v), np.cos(5 * (u + v))], -1) * 0.45 + 0.5
    rgb = rgb + rng.normal(0, 0.03, rgb.shape)  # sensor noise: real frames do not compress to nothing
    depth_mm = ((0.2 + 2.8 * ((v + 0.3 * np.sin(4 * u)) % 1.0)) * 1000).astype(np.uint16)
    return (rgb.clip(0, 1) * 255).astype(np.uint8), depth_mm


def write_dataset(root: Path, size: int, storage: str, episodes: int = 2, frames: int = 60) -> list[tuple]:
    """Write the benchmark dataset in `storage` (a STORAGE key); returns the (rgb, depth_mm) frames written."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rgb_dtype, depth_dtype = STORAGE[storage]
    hwc = ["height", "width", "channels"]
    features = {
        RGB: {"dtype": rgb_dtype, "shape": (size, size, 3), "names": hwc},
        DEPTH: {"dtype": depth_dtype, "shape": (size, size, 1), "names": hwc, "info": {"is_depth_map": True}},
        STATE: {"dtype": "float32", "shape": (7,), "names": None},
        "action": {"dtype": "float32", "shape": (3,), "names": ["v_forward", "v_left", "yaw_rate"]},
    }
    video = {"depth_encoder": depth_encoder_config()} if depth_dtype == "video" else {}  # the converter's depth video
    ds = LeRobotDataset.create("bench/loader", fps=10, features=features, root=root, use_videos=rgb_dtype == "video",
                               **video)
    rng = np.random.default_rng(0)
    written = []
    for _ in range(episodes):
        for i in range(frames):
            rgb, depth_mm = frame(size, i, rng)
            written.append((rgb, depth_mm))
            ds.add_frame({RGB: rgb, DEPTH: depth_mm[..., None], STATE: np.zeros(7, np.float32),
                          "action": np.zeros(3, np.float32), "task": "drive"})
        with quiet_encoders():
            ds.save_episode()
    ds.finalize()
    return written


def open_for_training(root: Path):
    """The dataset as lerobot-train opens it for depth_lewm (clip windows on every observation key and action)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("bench/loader", root=root, video_backend="pyav", return_uint8=True,
                          delta_timestamps={RGB: CLIP, DEPTH: CLIP, STATE: CLIP, "action": ACTIONS})


def frames_per_second(root: Path, items: int) -> float:
    ds = open_for_training(root)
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
    parser.add_argument("--storage", nargs="+", choices=tuple(STORAGE), default=list(STORAGE))
    parser.add_argument("--items", type=int, default=60, help="clips read per measurement (default 60)")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds; the best is reported (default 2)")
    parser.add_argument("--frames-per-s", type=float, default=20000.0,
                        help="decoded RGB frames/s a GPU training consumes, to size the loader for (default 20000: "
                        "an H100 at ~30%% MFU, ~5,000 samples/s of 4 frames at 224 px)")
    args = parser.parse_args()
    import torch

    from lerobot_depth_wm.common.video_backend import quiet_torchcodec_probe

    quiet_torchcodec_probe()
    torch.set_num_threads(1)  # as in a DataLoader worker

    print(f"one worker (1 torch thread), clips of {len(CLIP)} RGB frames + depth + state and action windows, PyAV; "
          f"best of {args.rounds} interleaved rounds")
    for size in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            roots, disk = {}, {}
            for storage in args.storage:
                roots[storage] = Path(tmp) / storage
                frames = len(write_dataset(roots[storage], size, storage))
                disk[storage] = sum(f.stat().st_size for f in roots[storage].rglob("*") if f.is_file()) / frames
            best = dict.fromkeys(args.storage, 0.0)
            for _ in range(args.rounds):
                for storage in args.storage:
                    best[storage] = max(best[storage], frames_per_second(roots[storage], args.items))
        for storage in args.storage:
            fps = best[storage]
            ratio = f"{fps / best['video']:5.2f}x video" if "video" in best else ""
            print(f"  {size:4d} px  {storage:11s} {fps:7.0f} RGB frames/s per worker  {ratio}  {disk[storage] / 1024:6.1f} "
                  f"KiB/frame on disk  -> {args.frames_per_s / fps:4.0f} workers for {args.frames_per_s:,.0f} frames/s")


if __name__ == "__main__":
    main()
