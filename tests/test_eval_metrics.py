"""Evaluation metrics on inputs whose answer is known (no model, no dataset)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eval_fixtures import LinearDynamicsModel
from lerobot_depth_wm.eval import geometry, rollout, stats, surprise, vo_probe
from lerobot_depth_wm.eval.clips import episode_bounds, make_clips
from lerobot_depth_wm.eval.data import EncodedDataset


# ------------------------------------------------------------------------------------------------ stats
def test_auroc_matches_pair_counting_with_ties():
    rng = np.random.default_rng(0)
    neg = rng.integers(0, 5, 40).astype(float)
    pos = rng.integers(2, 7, 30).astype(float)
    pairs = (pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()
    assert stats.auroc(neg, pos) == pytest.approx(pairs)
    assert stats.auroc(neg, neg + 100) == 1.0 and stats.auroc(neg + 100, neg) == 0.0


def test_group_bootstrap_interval_covers_value_and_shrinks_with_more_groups():
    rng = np.random.default_rng(1)
    few = stats.mean_estimate(rng.normal(size=50), np.repeat(np.arange(5), 10))
    many = stats.mean_estimate(rng.normal(size=5000), np.repeat(np.arange(500), 10))
    assert few.ci_low <= few.value <= few.ci_high and many.ci_low <= many.value <= many.ci_high
    assert (many.ci_high - many.ci_low) < (few.ci_high - few.ci_low)
    assert few.n == 50 and few.n_groups == 5
    single = stats.mean_estimate(np.ones(7), np.zeros(7))
    assert single.ci_low == single.value == single.ci_high == 1.0 and single.n_groups == 1


# ------------------------------------------------------------------------------------------------ clips
def test_clips_stay_inside_episodes_and_count_short_ones():
    episodes = np.repeat([0, 1, 2], [20, 5, 12])
    clips = make_clips(episodes, n_steps=4, n_blocks=3, frameskip=2, stride=1)
    bounds = episode_bounds(episodes)
    assert clips.skipped_episodes == [1]  # 5 frames < (4 - 1) * 2 + 1 = 7
    for frames, acts, ep in zip(clips.frames, clips.actions, clips.episode):
        a, b = bounds[ep]
        assert a <= frames.min() and frames.max() < b and acts.max() < b
        assert np.all(np.diff(frames) == 2) and acts[0] == frames[0] and len(acts) == 6
    assert len(clips) == (20 - 6) + (12 - 6)


# ------------------------------------------------------------------------------------------------ VO probe
def _motion_dataset(n_episodes=6, n_frames=60, dim=16, noise=0.0, seed=0):
    """Embeddings that linearly encode the integrated motion (so delta_pose is linear in [z_t, z_t+1])."""
    rng = np.random.default_rng(seed)
    mix = rng.standard_normal((6, dim))
    lat, dp, eps = [], [], []
    for ep in range(n_episodes):
        delta = rng.standard_normal((n_frames, 6)) * [1.0, 0.5, 0.0, 0.0, 0.0, 0.3]
        pose = np.concatenate([np.zeros((1, 6)), np.cumsum(delta, 0)[:-1]])  # pose_t, pose_{t+1} = pose_t + delta_t
        lat.append(pose @ mix + noise * rng.standard_normal((n_frames, dim)))
        dp.append(delta), eps.append(np.full(n_frames, ep))
    return np.concatenate(lat), np.concatenate(dp), np.concatenate(eps)


def test_vo_probe_is_near_zero_on_motion_embeddings_and_near_one_on_random_ones():
    lat, dp, eps = _motion_dataset()
    train_eps, test_eps = vo_probe.split_episodes(eps, 0.3, seed=0)
    split = vo_probe.ProbeSplit(lat, dp, eps, "d")
    good = vo_probe.fit_and_evaluate(split.select(train_eps), split.select(test_eps), n_bootstrap=50)
    assert good.mse.value < 1e-3
    assert good.target_dims == [0, 1, 5]  # constant dz, droll, dpitch are excluded
    rand = vo_probe.ProbeSplit(np.random.default_rng(5).standard_normal(lat.shape), dp, eps, "d")
    bad = vo_probe.fit_and_evaluate(rand.select(train_eps), rand.select(test_eps), n_bootstrap=50)
    assert bad.mse.value > 0.8
    assert bad.lam >= good.lam  # noise features call for more regularisation
    assert good.cv_skill > 0.99 and abs(bad.cv_skill) < 0.05  # skill: relative to the training mean


def test_vo_probe_never_tests_on_training_episodes_and_pairs_stay_in_episode():
    lat, dp, eps = _motion_dataset(n_episodes=7, n_frames=10)
    train_eps, test_eps = vo_probe.split_episodes(eps, 0.3, seed=3)
    assert set(train_eps).isdisjoint(test_eps) and set(train_eps) | set(test_eps) == set(range(7))
    t, t1 = vo_probe.consecutive_pairs(eps)
    assert np.all(eps[t] == eps[t1]) and len(t) == 7 * 9  # no pair spans two episodes
    split = vo_probe.ProbeSplit(lat, dp, eps, "d")
    result = vo_probe.fit_and_evaluate(split.select(train_eps), split.select(test_eps), n_bootstrap=20)
    assert set(result.test[1]) == set(test_eps) and set(result.train[1]) == set(train_eps)
    with pytest.raises(vo_probe.ProbeError, match="both the training and the test split"):
        vo_probe.fit_and_evaluate(split, split.select(test_eps))
    with pytest.raises(vo_probe.ProbeError, match="at least 2 episodes"):
        vo_probe.split_episodes(np.zeros(10))


def test_probe_each_fits_on_the_named_dataset_and_keeps_going_past_one_that_fails():
    lat, dp, eps = _motion_dataset()
    a = vo_probe.ProbeSplit(lat, dp, eps, "a")
    lat_b, dp_b, eps_b = _motion_dataset(n_episodes=3, seed=1)
    b = vo_probe.ProbeSplit(lat_b, dp_b, eps_b, "b")
    short = vo_probe.ProbeSplit(lat[:6], dp[:6], np.repeat([0, 1], 3), "short")  # 3-frame episodes: no gap-5 pair
    own = vo_probe.probe_each({"a": a, "b": b, "short": short}, gap=1, n_bootstrap=20)
    train, test = vo_probe.split_episodes(eps, seed=0)
    assert own["a"].train == ("a", train) and own["a"].test == ("a", test)
    assert own["b"].train[0] == "b" and isinstance(own["short"], vo_probe.ProbeError)
    fit_on_a = vo_probe.probe_each({"a": a, "b": b, "short": short}, "a", gap=5, n_bootstrap=20)
    assert fit_on_a["a"].to_dict() == vo_probe.fit_and_evaluate(a.select(train), a.select(test), gap=5,
                                                                n_bootstrap=20).to_dict()
    assert fit_on_a["b"].train == ("a", train) and fit_on_a["b"].test == ("b", [0, 1, 2])  # b is scored whole
    assert isinstance(fit_on_a["short"], vo_probe.ProbeError) and "0 test pairs" in str(fit_on_a["short"])


# ------------------------------------------------------------------------------------------------ surprise
def _encoded_from_dynamics(model, n_episodes=4, n_frames=50, seed=0, image_variants=None):
    lat, act, eps = model.generate(n_episodes, n_frames, seed=seed)
    latents = {"rgb": lat, **(image_variants(lat) if image_variants else {})}
    return EncodedDataset("toy", latents, act, eps)


def test_surprise_separation_is_zero_for_perturbations_the_model_cannot_see():
    model = LinearDynamicsModel(dim=8, history_size=3, frameskip=2)
    # the "encoder" is blind to brightness and colour: re-encoded frames give the same latents
    enc = _encoded_from_dynamics(model, image_variants=lambda z: {"brightness": z.copy(), "color_swap": z.copy()})
    settings = surprise.SurpriseSettings(teleport_min_gap=15, max_clips=None)
    scores = surprise.compute_surprise(enc, model, settings)
    result = surprise.surprise_metrics(scores, n_bootstrap=50)
    assert np.all(scores.plausible < 1e-8)  # true dynamics predict plausible clips exactly
    for blind in ("brightness", "color_swap"):
        assert abs(result["per_type"][blind]["separation"]["value"]) < 1e-8
        assert result["per_type"][blind]["accuracy"]["value"] == 0.0
        assert result["per_type"][blind]["auroc"]["value"] == pytest.approx(0.5)
    for visible in ("teleport", "reversal"):
        assert result["per_type"][visible]["accuracy"]["value"] == 1.0
        assert result["per_type"][visible]["auroc"]["value"] == 1.0
        assert result["per_type"][visible]["separation"]["value"] > 0.1
    assert result["overall"]["accuracy"]["value"] == pytest.approx(0.5)
    assert result["n_clips"] == 4 * (50 - 3 * 2)


def test_surprise_teleport_targets_are_far_and_in_episode():
    episodes = np.repeat([0, 1], [60, 40])
    clips = make_clips(episodes, n_steps=4, n_blocks=3, frameskip=1)
    targets, fallbacks = surprise.teleport_targets(clips, episodes, min_gap=20, seed=0)
    assert np.all(np.abs(targets - clips.frames[:, -1]) >= 20) and fallbacks == 0
    assert np.all(episodes[targets] == clips.episode)
    # a gap longer than the episodes: the farthest frame, counted
    targets, fallbacks = surprise.teleport_targets(clips, episodes, min_gap=1000, seed=0)
    assert fallbacks == len(clips) and np.all(episodes[targets] == clips.episode)


def test_image_perturbations():
    x = torch.rand(2, 3, 4, 4) * 0.4  # dark frames get brighter
    assert torch.all(surprise.brightness_jump(x, 0.3) >= x + 0.3 - 1e-6)
    assert torch.all(surprise.brightness_jump(1 - x, 0.3) <= 1 - x)
    swapped = surprise.color_swap(x, (2, 0, 1))
    assert torch.equal(swapped[:, 0], x[:, 2]) and torch.equal(swapped[:, 1], x[:, 0])
    with pytest.raises(ValueError, match="move every channel"):
        surprise.SurpriseSettings(color_permutation=(0, 2, 1))


# ------------------------------------------------------------------------------------------------ rollout
def test_rollout_similarity_is_one_for_the_true_dynamics_and_lower_for_a_wrong_one():
    model = LinearDynamicsModel(dim=8, history_size=3, frameskip=1)
    enc = _encoded_from_dynamics(model, n_episodes=3, n_frames=30)
    enc.episode_index[enc.episode_index == 2] = 2
    short = np.concatenate([enc.episode_index, np.full(5, 9)])  # a 5-frame episode is too short
    enc = EncodedDataset("toy", {"rgb": np.concatenate([enc.latents["rgb"], np.ones((5, 8), np.float32)])},
                         np.concatenate([enc.actions, np.zeros((5, 3), np.float32)]), short)
    settings = rollout.RolloutSettings(horizons=(5, 10), max_windows=None)
    result = rollout.evaluate_rollout(enc, model, settings, n_bootstrap=20)
    for h in (5, 10):
        assert result[f"h{h}"]["goal"]["value"] == pytest.approx(1.0, abs=1e-5)
        assert result[f"h{h}"]["trajectory"]["value"] == pytest.approx(1.0, abs=1e-5)
        assert result[f"h{h}"]["skipped_episodes"] == 1
        assert result[f"h{h}"]["n_windows"] == 3 * (30 - (3 + h - 1))
    wrong = LinearDynamicsModel(dim=8, history_size=3, frameskip=1, seed=7)
    bad = rollout.evaluate_rollout(enc, wrong, settings, n_bootstrap=20)
    assert bad["h10"]["goal"]["value"] < 0.9


def test_rollout_similarity_is_the_cosine_at_the_goal_and_its_mean_over_the_path():
    target = np.tile(np.eye(3)[None], (2, 1, 1))  # (m=2, h=3, D=3)
    pred = np.stack([2.0 * target[0], np.stack([[0.0, 1, 0], [1, 1, 0], -target[1, 2]])])
    goal, traj, per_step = rollout.rollout_similarity(pred, target)
    np.testing.assert_allclose(per_step, [[1, 1, 1], [0, 2**-0.5, -1]], atol=1e-9)  # scale-free, signed
    np.testing.assert_allclose(goal, [1, -1], atol=1e-9)
    np.testing.assert_allclose(traj, [1, (2**-0.5 - 1) / 3], atol=1e-9)


# ------------------------------------------------------------------------------------------------ geometry
def _anisotropic(n, dim, rng, shift=0.0):
    scales = 3.0 * 0.8 ** np.arange(dim)  # distinct variances: well-defined principal directions
    return rng.standard_normal((n, dim)) * scales + shift


def test_geometry_of_identical_domains():
    rng = np.random.default_rng(0)
    a, b = _anisotropic(1500, 16, rng), _anisotropic(1500, 16, rng)
    eps = np.repeat(np.arange(5), 300)
    g = geometry.geometry_metrics(a, eps, b, eps, geometry.GeometrySettings(max_points=600))
    assert g["subspace"]["k"] == list(range(1, 9))
    assert min(g["subspace"]["overlap"][:4]) > 0.95 and max(g["subspace"]["mean_angle_deg"][:4]) < 15
    assert abs(g["silhouette"]) < 0.05
    assert g["centroid_separation_sigma"] < 0.2
    assert abs(g["knn_accuracy"] - 0.5) < 0.1 and abs(g["linear_accuracy"] - 0.5) < 0.1


def test_geometry_of_separated_domains_with_different_subspaces():
    rng = np.random.default_rng(1)
    a = _anisotropic(800, 16, rng)
    b = _anisotropic(800, 16, rng)[:, ::-1] + 10.0  # reversed spectrum: the top directions of B are A's last
    eps = np.repeat(np.arange(4), 200)
    g = geometry.geometry_metrics(a, eps, b, eps, geometry.GeometrySettings(max_points=400))
    assert g["subspace"]["overlap"][0] < 0.05 and g["subspace"]["mean_angle_deg"][0] > 80
    assert g["silhouette"] > 0.5 and g["centroid_separation_sigma"] > 10
    assert g["knn_accuracy"] == 1.0 and g["linear_accuracy"] == 1.0
    # the overlap can never drop below the dimensional floor (2k - d) / k
    assert all(o >= f - 1e-9 for o, f in zip(g["subspace"]["overlap"], g["subspace"]["overlap_floor"]))


def test_subspace_overlap_and_mean_angle_for_known_principal_angles():
    # Points +-s_i e_i: covariance exactly diag(s^2), principal directions e1, e2, e3, e4 in that order.
    spread = np.array([3.0, 2.0, 0.3, 0.1])
    a = np.concatenate([np.diag(spread), -np.diag(spread)])  # (8, 4)
    c, s = np.cos(np.radians(60)), np.sin(np.radians(60))
    rot = np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])  # e2 -> 60 degrees toward e3
    curves = geometry.subspace_curves(a, a @ rot.T, k_max=2)
    # k=1: both top directions are e1. k=2: principal angles 0 and 60 degrees, cosines 1 and 0.5.
    np.testing.assert_allclose(curves["overlap"], [1.0, (1 + 0.25) / 2], atol=1e-9)
    np.testing.assert_allclose(curves["mean_angle_deg"], [0.0, 30.0], atol=1e-6)


def test_centroid_separation_units():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((20000, 4)) * 2.0
    b = rng.standard_normal((20000, 4)) * 2.0 + np.array([6.0, 0, 0, 0])
    assert geometry.centroid_separation(a, b) == pytest.approx(3.0, rel=0.03)  # 6 / sigma=2


def test_the_evaluation_runs_blas_on_one_thread_and_gives_the_threads_back():
    from threadpoolctl import threadpool_info, threadpool_limits

    from lerobot_depth_wm.common.blas_threads import single_blas_thread
    from lerobot_depth_wm.eval import suite

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):  # as a 2-core machine loads it, whatever this one has
        before = blas_threads()
        inside = single_blas_thread(blas_threads)()
        assert before and inside == [1] * len(before) and blas_threads() == before
        # the evaluation runs inside this wrapper (under its output lock), and a failure gives the threads back
        assert suite.evaluate.__wrapped__.__code__ is single_blas_thread(blas_threads).__code__
        with pytest.raises(ZeroDivisionError):
            single_blas_thread(lambda: 1 / 0)()
        assert blas_threads() == before
