"""Multi-step latent rollout fidelity (seed paper, Sec. "Rollout evaluation protocol").

Definitions (what results.json / report.md report), for each horizon h:
  - a window is N + h frames o_s, o_{s+f}, ..., o_{s+(N+h-1)f} of one episode with its N + h - 1
    ground-truth action blocks (N = history_size, f = frameskip);
  - the predictor is unrolled autoregressively from the encoded history z_s..z_{s+(N-1)f} over the action
    blocks for h steps, keeping the last N latents as context (`policy.rollout`): pred_1..pred_h;
  - goal similarity       = cos(pred_h, z_{s+(N-1+h)f});
    trajectory similarity = mean over k = 1..h of cos(pred_k, z_{s+(N-1+k)f});
  - reported as the mean over windows with an episode bootstrap interval; `curve` holds the mean cosine
    at every step k = 1..h. Episodes shorter than a window are skipped and counted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from lerobot_depth_wm.eval.clips import make_clips
from lerobot_depth_wm.eval.stats import mean_estimate


@dataclass(frozen=True)
class RolloutSettings:
    """Args:
    horizons: rollout lengths h in model steps.
    stride: frames between the starts of consecutive windows.
    max_windows: keep at most this many windows per dataset and horizon (seeded subset); None keeps all.
    seed: for window subsampling.
    """

    horizons: tuple[int, ...] = (10, 20)
    stride: int = 1
    max_windows: int | None = 1000
    seed: int = 0

    def __post_init__(self):
        if not self.horizons or min(self.horizons) < 1:
            raise ValueError(f"horizons must be positive integers, got {self.horizons}.")

    def to_dict(self) -> dict:
        return asdict(self)


def cosine(a: np.ndarray, b: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Cosine similarity over the last axis."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), eps)


def rollout_similarity(pred: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(m, h, D), (m, h, D) -> goal (m,), trajectory (m,), per-step cosine (m, h)."""
    cos = cosine(pred, target)  # (m, h)
    return cos[:, -1], cos.mean(axis=1), cos


@torch.no_grad()
def evaluate_rollout(encoded, model, settings: RolloutSettings, batch_size: int = 256, n_bootstrap: int = 1000) -> dict:
    """{"h<h>": {"goal", "trajectory", "curve", "n_windows", "skipped_episodes"}} for every horizon."""
    n, f = model.history_size, model.frameskip
    latents = encoded.latents["rgb"]
    out = {}
    for h in settings.horizons:
        clips = make_clips(
            encoded.episode_index, n_steps=n + h, n_blocks=n + h - 1, frameskip=f,
            stride=settings.stride, max_clips=settings.max_windows, seed=settings.seed,
        )
        goal, traj, curves = [], [], []
        for lo in range(0, len(clips), batch_size):
            z = torch.as_tensor(latents[clips.frames[lo : lo + batch_size]])  # (b, N + h, D)
            actions = torch.as_tensor(encoded.actions[clips.actions[lo : lo + batch_size]])  # (b, (N+h-1) f, A)
            pred = model.rollout(z[:, :n], actions, h)  # (b, h, D)
            g, t, c = rollout_similarity(pred, z[:, n:])
            goal.append(g), traj.append(t), curves.append(c)
        entry = {"n_windows": len(clips), "skipped_episodes": len(clips.skipped_episodes), "window_frames": (n + h - 1) * f + 1}
        if len(clips):
            goal, traj, curves = np.concatenate(goal), np.concatenate(traj), np.concatenate(curves)
            entry["goal"] = mean_estimate(goal, clips.episode, n_bootstrap=n_bootstrap).to_dict()
            entry["trajectory"] = mean_estimate(traj, clips.episode, n_bootstrap=n_bootstrap).to_dict()
            entry["curve"] = curves.mean(axis=0).tolist()
        out[f"h{h}"] = entry
    return out
