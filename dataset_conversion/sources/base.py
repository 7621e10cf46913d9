"""What every reader hands to the converter: a list of episode specs, then one RawEpisode per spec.

A reader module exposes
    list_episodes(input_path: Path, options: ReaderOptions) -> list[EpisodeSpec]   (cheap, in the parent)
    open_episode(spec: EpisodeSpec, options: ReaderOptions) -> RawEpisode          (in a worker process)
Specs are small and picklable so episodes can be converted in parallel; RawEpisode loads images lazily.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ReaderOptions:
    """Source-specific reading settings (the CLI flags); unused fields are ignored by other readers."""

    camera: str | None = None  # tartanground: camera name (default lcam_front)
    rgb_topic: str | None = None  # rosbag topics
    depth_topic: str | None = None
    odom_topic: str | None = None
    cmd_topic: str | None = None
    camera_info_topic: str | None = None
    topic_map: str | None = None  # rosbag: YAML topic map (a name under configs/topics/ or a path)
    task: str | None = None  # overrides the source's task string


@dataclass(frozen=True)
class EpisodeSpec:
    """One source episode (a trajectory folder, a robolog episode, a time window of a bag)."""

    name: str
    path: str
    frames_hint: int  # expected frame count, for progress bars
    rate_hz: float | None = None  # source frame rate (median of stamp differences), picks the default fps
    rate_problem: str | None = None  # why rate_hz is unknown (e.g. unsorted stamps), said before 'pass --fps'
    extra: tuple = ()  # reader-specific picklable details (e.g. a bag's time window)


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


@dataclass
class RawEpisode:
    """A source episode at sensor rate. RGB is the master clock: frame i is the i-th usable RGB image.

    Attributes:
        stamps_ns: (N,) int64 sensor stamps of the frames, strictly increasing.
        read_rgb: i -> (H, W, 3) uint8 RGB.
        read_depth: i -> (H, W) float32 metres, 0 = invalid (see depth.py).
        odom_ns, odom_poses: (M,), (M, 7) body poses in a z-up world, FLU bodies (`x y z qx qy qz qw`).
        cmd_ns, cmds: (K,), (K, 3) commanded `v_x v_y w_z` (optional).
        T_body_camera: (7,) camera body pose (FLU axes, x along the optical axis) in the odometry body.
        frame_names: per-frame source reference (file name or topic@stamp) used in error messages.
        dropped: reason -> count of source frames the reader could not use.
    """

    name: str
    source_path: str
    stamps_ns: np.ndarray
    read_rgb: Callable[[int], np.ndarray]
    read_depth: Callable[[int], np.ndarray]
    odom_ns: np.ndarray
    odom_poses: np.ndarray
    intrinsics: Intrinsics
    task: str
    frame_names: list[str]
    depth_source: str  # human-readable description of the source depth (unit, invalid convention)
    cmd_ns: np.ndarray | None = None
    cmds: np.ndarray | None = None
    T_body_camera: np.ndarray | None = None
    dropped: Counter = field(default_factory=Counter)
    close: Callable[[], None] = lambda: None
