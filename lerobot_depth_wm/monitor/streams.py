"""Streams for `depth-wm monitor`: (stamp, RGB frame, action since the previous frame), frame by frame.

Sources, read the way `depth-wm convert` reads them (same readers, topics, resampling to `fps` and actions
from odometry or held commands), but one frame at a time, as a live robot would receive them:
- `rosbag`: a ROS 1 bag, a ROS 2 bag folder (sqlite3 / MCAP) or a bare .mcap (topics as in convert);
- `robolog`: a robolog folder (one episode or a folder of episodes);
- `dataset`: a LeRobotDataset folder or Hub repo id (`[@REVISION]`), with an episode selector.
Images are decoded lazily per frame; what is held is the reader's small index (stamps, poses), never frames.
A new source episode or a gap in the stream yields `action=None` (the monitor's history restarts).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_depth_wm.common.errors import DepthWMError

SOURCES = ("rosbag", "robolog", "dataset")


class StreamError(DepthWMError):
    """A monitor source cannot be read (missing path, unknown source, bad episode selector)."""


@dataclass(frozen=True)
class StreamFrame:
    stamp_ns: int  # sensor stamp of the frame
    frame: np.ndarray  # (H, W, 3) uint8 RGB
    action: np.ndarray | None  # (3,) raw action executed since the previous frame; None at a restart
    episode: str  # source episode name
    index: int  # frame index within the stream


@dataclass(frozen=True)
class Stream:
    frames: Iterator[StreamFrame]
    n_frames: int  # for the progress bar
    fps: float


def detect_source(source: str) -> str:
    """Guess the source kind of a path or repo id: robolog folder, LeRobotDataset, else a bag."""
    path = Path(source)
    if not path.exists():
        if "/" in source and not source.startswith((".", "/")):
            return "dataset"  # a Hub repo id
        raise StreamError(f"SOURCE {source}: no such file or folder (and not a Hub repo id owner/name).")
    if (path / "meta" / "info.json").is_file():
        return "dataset"
    if path.is_dir() and ((path / "meta.json").is_file() or any((p / "meta.json").is_file() for p in path.iterdir())):
        return "robolog"
    return "rosbag"


def open_stream(kind: str, source: str, *, fps: int | None = None, options=None, action_from: str = "poses",
                episodes: list[int] | None = None) -> Stream:
    """Open `source` as a frame stream (see the module docstring)."""
    if kind not in SOURCES:
        raise StreamError(f"--source-type {kind!r}: choose one of {SOURCES}.")
    if kind == "dataset":
        return _dataset_stream(source, episodes)
    return _reader_stream(kind, source, fps, options, action_from)


def _reader_stream(kind: str, source: str, fps: int | None, options, action_from: str) -> Stream:
    import importlib

    from dataset_conversion.convert import SOURCES as READERS
    from dataset_conversion.convert import ConvertSettings, _resolve_fps, episode_segments
    from dataset_conversion.errors import ConversionError
    from dataset_conversion.sources.base import ReaderOptions

    reader = importlib.import_module(READERS[kind])
    options = options or ReaderOptions()
    try:
        specs = reader.list_episodes(Path(source), options)
        fps = _resolve_fps(specs, fps)
    except ConversionError as err:
        raise StreamError(str(err)) from err
    settings = ConvertSettings(kind, "stream", 0, fps, "fail", action_from, 0.5, options)

    def frames() -> Iterator[StreamFrame]:
        index = 0
        for spec in specs:
            try:
                raw = reader.open_episode(spec, options)
                plans, _ = episode_segments(raw, settings)
            except ConversionError as err:
                raise StreamError(str(err)) from err
            try:
                for plan in plans:  # one segment = gap-free frames on the fps grid
                    for k, i in enumerate(plan["indices"]):
                        action = plan["action"][k - 1] if k > 0 else None  # t-1 -> t, known at t
                        yield StreamFrame(int(plan["stamps"][k]), raw.read_rgb(int(i)), action, raw.name, index)
                        index += 1
            finally:
                raw.close()

    return Stream(frames(), sum(s.frames_hint for s in specs), float(fps))


def _dataset_stream(source: str, episodes: list[int] | None) -> Stream:
    from lerobot_depth_wm.eval.data import load_dataset, parse_source

    data = load_dataset(parse_source(f"stream={source}", what="SOURCE"), what="dataset")
    present = np.unique(data.episode_index)
    chosen = set(present.tolist()) if episodes is None else set(episodes)
    bad = sorted(chosen - set(present.tolist()))
    if bad:
        raise StreamError(f"--episodes {bad}: {source} has episodes {present.min()}..{present.max()}.")
    table = data.dataset.hf_dataset
    if "source_stamp_ns" in table.column_names:
        stamps = np.asarray(table.select_columns(["source_stamp_ns"]).with_format("numpy")[:]["source_stamp_ns"]).reshape(-1)
    else:
        stamps = np.round(np.asarray(table.select_columns(["timestamp"]).with_format("numpy")[:]["timestamp"]) * 1e9)
    keep = np.isin(data.episode_index, sorted(chosen))

    def frames() -> Iterator[StreamFrame]:
        index = 0
        for rows, images in data.iter_frames(chunk=32):  # decoded a chunk at a time, in dataset order
            if not keep[rows[0]]:
                continue
            for row, image in zip(rows, images):
                first = row == 0 or data.episode_index[row - 1] != data.episode_index[row]
                action = None if first else data.actions[row - 1]  # the previous row's action: t-1 -> t
                yield StreamFrame(int(stamps[row]), image.permute(1, 2, 0).numpy(), action,
                                  f"episode_{data.episode_index[row]}", index)
                index += 1

    return Stream(frames(), int(keep.sum()), float(data.dataset.meta.fps))
