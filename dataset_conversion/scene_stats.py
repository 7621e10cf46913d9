"""How much a rendered (or any raw) log moves: the statistics the built-in scenes are designed to meet.

- Within-episode variance share of a target dimension: sum over episodes of the squared deviations from the
  episode's own mean, over the squared deviations from the grand mean (1 = all variance within episodes,
  0 = each episode constant). A probe trained on few episodes can only learn within-episode variation.
- Image motion of a frame pair, in pixels of a 64-px image: every pixel of frame t with a known depth
  (valid and below `depth.DEPTH_MAX_M`, so sky is left out) is lifted to 3-D with its metric z-depth,
  moved into the camera of frame t+1 by `delta_pose` (M = T_t^-1 T_t+1) and projected again; its motion is
  the length of the pixel displacement, scaled by 64 / image width. This is the exact optical flow of the
  static scene (true depth, true pose), computed in closed form; occlusions are not removed.

Both are computed from what the converter would write: the real reader opens the raw log and
`convert.episode_segments` derives `delta_pose` and `action` exactly as a conversion does.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dataset_conversion import depth as depth_io
from dataset_conversion.poses import quat_from_euler, quat_to_matrix
from dataset_conversion.sources.base import Intrinsics, ReaderOptions

REFERENCE_SIZE = 64  # image motion is reported in pixels of a 64-px image


def within_episode_share(values: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """(N, D) values, (N,) episode ids -> (D,) share of the variance within episodes (nan: constant dim)."""
    values = np.asarray(values, dtype=np.float64)
    total = ((values - values.mean(0)) ** 2).sum(0)
    within = np.zeros(values.shape[1])
    for e in np.unique(episodes):
        v = values[episodes == e]
        within += ((v - v.mean(0)) ** 2).sum(0)
    constant = total <= 1e-12 * len(values)
    return np.where(constant, np.nan, within / np.where(constant, 1.0, total))


def image_motion_px(depth_m: np.ndarray, delta_pose: np.ndarray, k: Intrinsics) -> np.ndarray:
    """(H, W) metres (0 = invalid) of frame t, (6,) `dx dy dz droll dpitch dyaw` t -> t+1 -> (Q,) pixel motion
    (64-px units) of the pixels with a known depth that stay in front of the camera."""
    v, u = np.mgrid[0 : depth_m.shape[0], 0 : depth_m.shape[1]] + 0.5
    known = (depth_m > 0) & (depth_m < depth_io.DEPTH_MAX_M)
    z, u, v = depth_m[known].astype(np.float64), u[known], v[known]
    p = np.stack([z, -(u - k.cx) / k.fx * z, -(v - k.cy) / k.fy * z], 1)  # (Q, 3) camera body (FLU)
    R = quat_to_matrix(quat_from_euler(*delta_pose[3:]))
    q = (p - delta_pose[:3]) @ R  # R^T (p - t): the same points in the camera of frame t+1
    ahead = q[:, 0] > 1e-3
    u1 = k.cx - k.fx * q[ahead, 1] / q[ahead, 0]
    v1 = k.cy - k.fy * q[ahead, 2] / q[ahead, 0]
    return np.hypot(u1 - u[ahead], v1 - v[ahead]) * (REFERENCE_SIZE / depth_m.shape[1])


@dataclass
class LogStatistics:
    delta_pose: np.ndarray  # (N, 6) per frame pair, as the converter writes it
    action: np.ndarray  # (N, 3)
    episode: np.ndarray  # (N,) source episode index
    motion_px: np.ndarray  # (N,) median image motion of each frame pair (64-px units)

    def shares(self) -> tuple[np.ndarray, np.ndarray]:
        """Within-episode variance shares of `delta_pose` (6,) and `action` (3,)."""
        return within_episode_share(self.delta_pose, self.episode), within_episode_share(self.action, self.episode)


def log_statistics(reader_name: str, raw: str | Path, fps: int = 10, action_from: str = "poses") -> LogStatistics:
    """Open every episode of a raw log with the real reader and measure its targets and image motion."""
    from dataset_conversion.convert import SOURCES, ConvertSettings, episode_segments

    reader = importlib.import_module(SOURCES[reader_name])
    options = ReaderOptions()
    settings = ConvertSettings(reader_name, "local/stats", 64, fps, "fail", action_from, 0.5, options)
    deltas, actions, episodes, motion = [], [], [], []
    for e, spec in enumerate(reader.list_episodes(Path(raw), options)):
        episode = reader.open_episode(spec, options)
        plans, _ = episode_segments(episode, settings)
        for plan in plans:
            deltas.append(plan["delta_pose"])
            actions.append(plan["action"])
            episodes.append(np.full(len(plan["indices"]), e))
            motion += [float(np.median(image_motion_px(episode.read_depth(int(i)), dp, episode.intrinsics)))
                       for i, dp in zip(plan["indices"], plan["delta_pose"], strict=True)]
    return LogStatistics(np.concatenate(deltas), np.concatenate(actions), np.concatenate(episodes), np.array(motion))
