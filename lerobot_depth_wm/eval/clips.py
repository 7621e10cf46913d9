"""Clips and windows over a frame-ordered dataset, at the model's time step (every `frameskip` frames).

A clip of `n_steps` model steps starting at dataset frame s uses frames s, s+f, ..., s+(n_steps-1)f of one
episode. The action block of model step i is the f raw actions a_{s+if}, ..., a_{s+if+f-1} (frame t -> t+1
each), so step i's block takes frame s+if to s+(i+1)f. All arrays are in dataset order (sorted by episode,
then frame), as LeRobotDataset stores them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Clips:
    """Frame indices of equally shaped clips.

    Args:
        frames: (m, n_steps) dataset rows of each clip's frames.
        actions: (m, n_blocks * f) dataset rows of the raw actions of each clip's action blocks.
        episode: (m,) episode of each clip (the unit of the bootstrap).
        skipped_episodes: episodes too short for a single clip.
    """

    frames: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    skipped_episodes: list[int]

    def __len__(self) -> int:
        return len(self.frames)


def episode_bounds(episode_index: np.ndarray) -> dict[int, tuple[int, int]]:
    """episode -> (first row, one past the last row); rows of an episode must be contiguous."""
    episode_index = np.asarray(episode_index)
    bounds: dict[int, tuple[int, int]] = {}
    change = np.flatnonzero(np.diff(episode_index)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(episode_index)]])
    for a, b in zip(starts, stops):
        ep = int(episode_index[a])
        if ep in bounds:
            raise ValueError(f"Rows of episode {ep} are not contiguous; sort the frames by episode and frame index.")
        bounds[ep] = (int(a), int(b))
    return bounds


def make_clips(
    episode_index: np.ndarray,
    *,
    n_steps: int,
    n_blocks: int,
    frameskip: int,
    stride: int = 1,
    max_clips: int | None = None,
    seed: int = 0,
) -> Clips:
    """Every clip of `n_steps` frames (spacing `frameskip`) and `n_blocks` action blocks inside an episode.

    A clip needs (n_steps - 1) * f + 1 frames and n_blocks * f actions from its start; clips start every
    `stride` frames. With `max_clips`, a seeded random subset is kept (in dataset order).
    """
    span = max((n_steps - 1) * frameskip + 1, n_blocks * frameskip)
    frames, actions, episodes, skipped = [], [], [], []
    for ep, (a, b) in episode_bounds(episode_index).items():
        starts = np.arange(a, b - span + 1, stride)
        if len(starts) == 0:
            skipped.append(ep)
            continue
        frames.append(starts[:, None] + frameskip * np.arange(n_steps)[None, :])
        actions.append(starts[:, None] + np.arange(n_blocks * frameskip)[None, :])
        episodes.append(np.full(len(starts), ep))
    if not frames:
        empty = np.zeros((0, n_steps), dtype=np.int64)
        return Clips(empty, np.zeros((0, n_blocks * frameskip), dtype=np.int64), np.zeros(0, dtype=np.int64), skipped)
    clips = Clips(np.concatenate(frames), np.concatenate(actions), np.concatenate(episodes), skipped)
    if max_clips is not None and len(clips) > max_clips:
        keep = np.sort(np.random.default_rng(seed).choice(len(clips), size=max_clips, replace=False))
        clips = Clips(clips.frames[keep], clips.actions[keep], clips.episode[keep], skipped)
    return clips
