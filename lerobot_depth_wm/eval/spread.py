"""Latent spread: how many directions the frozen embeddings of one dataset actually use, and where their
variance lives (a diagnostic printed next to every metric: a probe cannot read what the latent does not hold).

For the latents Z (n, D) of one dataset, with per-episode groups:
  - effective rank   exp(H(p)), p = the eigenvalues of Z's covariance divided by their sum, H the Shannon
                     entropy (Roy & Vetterli 2007): D for an isotropic cloud, 1 when one direction holds all
                     the variance. SIGReg pushes training batches toward an isotropic Gaussian, so a trained
                     model far below D has collapsed dimensionally on this data;
  - between-episode share  sum_e n_e |mean_e - mean|^2 / sum_i |z_i - mean|^2: the fraction of the total
                     variance explained by which episode a frame comes from (lighting, scene layout); frame-to-
                     frame ego-motion lives in the remaining within-episode share.
"""

from __future__ import annotations

import numpy as np


def effective_rank(z: np.ndarray) -> float:
    """exp(entropy) of the normalised covariance spectrum of z (n, D)."""
    z = np.asarray(z, dtype=np.float64)
    s = np.linalg.svd(z - z.mean(0), compute_uv=False) ** 2  # (min(n, D),) eigenvalues x (n - 1)
    if s.sum() <= 0:
        return 0.0
    p = s / s.sum()
    p = p[p > 0]
    return float(np.exp(-(p * np.log(p)).sum()))


def between_episode_share(z: np.ndarray, episodes: np.ndarray) -> float:
    """Share of the total variance of z (n, D) explained by the episode means (0..1)."""
    z = np.asarray(z, dtype=np.float64)
    centred = z - z.mean(0)
    total = float((centred**2).sum())
    if total <= 0:
        return 0.0
    between = 0.0
    for e in np.unique(episodes):
        rows = centred[episodes == e]
        between += len(rows) * float((rows.mean(0) ** 2).sum())
    return between / total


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
