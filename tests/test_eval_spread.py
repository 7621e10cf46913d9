"""Latent spread diagnostics (eval/spread.py) on point clouds whose answers are known in closed form."""

import numpy as np
import pytest

from lerobot_depth_wm.eval.spread import between_episode_share, effective_rank, latent_spread


def test_effective_rank_counts_equal_directions_and_ignores_scale():
    rng = np.random.default_rng(0)
    basis = np.linalg.qr(rng.normal(size=(16, 16)))[0]
    for k in (1, 3, 8):
        # k orthogonal directions with equal variance (+-1 on each, all sign patterns): rank exactly k
        signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * k)).reshape(k, -1).T  # (2^k, k)
        z = 5.0 * signs @ basis[:k]  # (2^k, 16)
        assert effective_rank(z) == pytest.approx(k, rel=1e-9)
    # unequal variances: spectrum (4, 1) / 5 -> exp(H) below 2 and above 1
    z = np.array([[2.0, 0], [-2.0, 0], [0, 1.0], [0, -1.0]])
    p = np.array([0.8, 0.2])
    assert effective_rank(z) == pytest.approx(np.exp(-(p * np.log(p)).sum()), rel=1e-9)
    assert effective_rank(np.ones((5, 3))) == 0.0


def test_between_episode_share_splits_variance_by_episode():
    # two episodes at means -a and +a, each with within-episode spread +-b along the same axis
    a, b = 3.0, 1.0
    z = np.array([[-a - b], [-a + b], [a - b], [a + b]])
    episodes = np.array([0, 0, 1, 1])
    assert between_episode_share(z, episodes) == pytest.approx(a**2 / (a**2 + b**2))
    # only within-episode variation: share 0; only episode offsets: share 1
    assert between_episode_share(np.array([[-1.0], [1.0], [-1.0], [1.0]]), episodes) == pytest.approx(0.0)
    assert between_episode_share(np.array([[-1.0], [-1.0], [1.0], [1.0]]), episodes) == pytest.approx(1.0)


def test_latent_spread_reports_within_episode_rank():
    rng = np.random.default_rng(1)
    z = np.concatenate([rng.normal(size=(200, 6)) * [1, 1, 1, 0, 0, 0], rng.normal(size=(200, 6)) * [0, 0, 0, 1, 1, 1]])
    episodes = np.repeat([0, 1], 200)
    out = latent_spread(z, episodes)
    assert 2.7 < out["effective_rank_within_episode"] < 3.0  # each episode spans 3 directions
    assert 5.4 < out["effective_rank"] < 6.0  # together they span 6
    assert out["between_episode_share"] < 0.02 and out["dim"] == 6 and out["n"] == 400
