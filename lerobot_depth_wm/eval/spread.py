"""Latent spread: how many directions the frozen embeddings of one dataset actually use, and where their
variance lives (a diagnostic printed next to every metric: a probe cannot read what the latent does not hold).

For the latents Z (n, D) of one dataset, with per-episode groups: the effective rank and the between-episode
share of model/latent_stats.py (the same definitions as the training log's), overall and within each episode.
SIGReg pushes training batches toward an isotropic Gaussian, so a trained model far below D has collapsed
dimensionally on this data; a share near 1 means the latent mostly says which episode a frame comes from.
"""

from __future__ import annotations

import numpy as np
import torch

from lerobot_depth_wm.model import latent_stats


def effective_rank(z: np.ndarray) -> float:
    """exp(entropy) of the normalised covariance spectrum of z (n, D) (model/latent_stats.py)."""
    return latent_stats.effective_rank(torch.from_numpy(np.asarray(z, dtype=np.float64)))


def between_episode_share(z: np.ndarray, episodes: np.ndarray) -> float:
    """Share of the total variance of z (n, D) explained by the episode means (0..1) (model/latent_stats.py)."""
    return latent_stats.between_episode_share(torch.from_numpy(np.asarray(z, dtype=np.float64)),
                                              torch.from_numpy(np.asarray(episodes)))


def latent_spread(z: np.ndarray, episodes: np.ndarray) -> dict:
    """{effective_rank, effective_rank_within_episode (mean over episodes), between_episode_share, dim, n}."""
    within = [effective_rank(z[episodes == e]) for e in np.unique(episodes) if (episodes == e).sum() > 1]
    return {
        "effective_rank": effective_rank(z),
        "effective_rank_within_episode": float(np.mean(within)) if within else float("nan"),
        "between_episode_share": between_episode_share(z, episodes),
        "dim": int(z.shape[1]),
        "n": int(z.shape[0]),
    }
