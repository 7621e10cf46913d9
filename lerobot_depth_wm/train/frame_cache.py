"""A decoded-frame cache for `lerobot-train` (`--policy.frame_cache_mb=N`): decode each video file once.

LeRobot's map-style dataset decodes every clip on its own: PyAV seeks to the keyframe before the clip's
first frame and decodes forward, for each camera, for every sample of every epoch. At 64 px that costs
~6 ms per clip and camera, most of a CPU step's data time. Video files are small at that size (an episode of
100 64-px frames is ~1.2 MB decoded), so this cache decodes a whole file in one sequential pass the first
time any of its frames is asked for, keeps its frames (uint8 RGB, uint12-in-uint16 depth, as PyAV returns
them) and answers every later query from memory.

What comes back is what LeRobot's `decode_video_frames_pyav` returns, bit for bit: the same pixel formats,
the frame nearest each query timestamp, float32 / 255 for RGB unless uint8 was asked for. A query outside the
tolerance, a file over the budget, and any backend but PyAV go to LeRobot's own decoder (so its errors are
LeRobot's). The budget is per process: each DataLoader worker fills its own copy.
"""

from __future__ import annotations

import functools
import logging
import threading
from pathlib import Path

import av
import torch
from torch import Tensor

MIB = 1 << 20


class DecodedFrames:
    """Frames of whole video files in memory, up to `budget_bytes` in all."""

    def __init__(self, budget_bytes: int):
        self.budget_bytes = budget_bytes
        self.used_bytes = 0
        self._files: dict[tuple[str, bool], tuple[Tensor, Tensor] | None] = {}  # None: over budget, not cached
        self._lock = threading.Lock()

    def get(self, video_path: str | Path, is_depth: bool) -> tuple[Tensor, Tensor] | None:
        """(timestamps (n,) float64 seconds, frames (n, C, H, W)) of the file, or None when it is not cached."""
        key = (str(video_path), bool(is_depth))
        with self._lock:  # LeRobot decodes its cameras in threads; fill each file once
            if key not in self._files:
                self._files[key] = self._decode_file(*key)
            return self._files[key]

    def _decode_file(self, path: str, is_depth: bool) -> tuple[Tensor, Tensor] | None:
        with av.open(path) as container:
            stream = container.streams.video[0]
            channels, nbytes = (1, 2) if is_depth else (3, 1)
            estimate = stream.frames * channels * stream.codec_context.height * stream.codec_context.width * nbytes
            if self.used_bytes + estimate > self.budget_bytes:
                return self._over_budget(path, estimate)
            stamps, frames = [], []
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                if is_depth:
                    frames.append(torch.from_numpy(frame.to_ndarray(format="gray12le")).unsqueeze(0))  # (1, H, W)
                else:
                    frames.append(torch.from_numpy(frame.to_ndarray(format="rgb24")).permute(2, 0, 1))  # (3, H, W)
                stamps.append(float(frame.pts * stream.time_base))
        if not frames:
            return None
        stacked = torch.stack(frames).contiguous()  # (n, C, H, W)
        size = stacked.numel() * stacked.element_size()
        if self.used_bytes + size > self.budget_bytes:
            return self._over_budget(path, size)
        self.used_bytes += size
        return torch.tensor(stamps, dtype=torch.float64), stacked

    def _over_budget(self, path: str, size: int) -> None:
        logging.warning(
            f"frame cache: {path} ({size / MIB:.0f} MiB decoded) does not fit in what is left of "
            f"--policy.frame_cache_mb={self.budget_bytes // MIB} ({(self.budget_bytes - self.used_bytes) / MIB:.0f} "
            "MiB); its clips are decoded per sample. Raise frame_cache_mb to cache it."
        )
        return None


def caching_decoder(decode, frames: DecodedFrames):
    """Wrap LeRobot's `decode_video_frames(video_path, timestamps, tolerance_s, backend, return_uint8, is_depth)`."""

    @functools.wraps(decode)
    def decode_video_frames(video_path, timestamps, tolerance_s, backend=None, return_uint8=False, is_depth=False):
        entry = frames.get(video_path, is_depth) if (backend == "pyav" or is_depth) else None
        if entry is not None:
            stamps, stored = entry
            gap, nearest = (torch.tensor(timestamps, dtype=torch.float64)[:, None] - stamps[None]).abs().min(1)
            if bool((gap < tolerance_s).all()):
                picked = stored[nearest]  # (k, C, H, W), a copy
                return picked if (return_uint8 or is_depth) else picked.to(torch.float32) / 255
        return decode(video_path, timestamps, tolerance_s, backend, return_uint8=return_uint8, is_depth=is_depth)

    decode_video_frames.depth_lewm_frame_cache = frames
    return decode_video_frames


def active() -> DecodedFrames | None:
    """The installed cache, when LeRobot's decoding goes through one with a non-zero budget."""
    from lerobot.datasets import dataset_reader

    frames = getattr(dataset_reader.decode_video_frames, "depth_lewm_frame_cache", None)
    return frames if frames is not None and frames.budget_bytes > 0 else None


def install(budget_mb: int) -> DecodedFrames | None:
    """Route LeRobot's map-style dataset decoding through a cache of `budget_mb` MiB (0: leave it alone)."""
    from lerobot.datasets import dataset_reader

    current = dataset_reader.decode_video_frames
    if getattr(current, "depth_lewm_frame_cache", None) is not None:  # installed before: keep its frames
        current.depth_lewm_frame_cache.budget_bytes = budget_mb * MIB
        return current.depth_lewm_frame_cache
    if budget_mb <= 0:
        return None
    frames = DecodedFrames(budget_mb * MIB)
    dataset_reader.decode_video_frames = caching_decoder(current, frames)
    logging.info(f"frame cache: each video file is decoded once and kept, up to {budget_mb} MiB (frame_cache_mb)")
    return frames
