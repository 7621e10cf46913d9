"""VO probe sanity rows: the oracle decodes motion exactly, floors stay below it, k-gap targets compose in SE(3)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from dataset_conversion import poses as P
from eval_fixtures import make_contract_dataset, save_random_dinov2, save_untrained_policy
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval import vo_probe
from lerobot_depth_wm.eval.cli import configure_eval_parser, options_from_args
from lerobot_depth_wm.eval.data import load_dataset, parse_source
from lerobot_depth_wm.eval.suite import EvalOptions, evaluate, options_from_dict

DINO_HIDDEN = 32  # save_random_dinov2's hidden size
DINO_EMBED = 16  # the DINOv2 reference's projector output, different on purpose


def _smooth_poses(rng, n: int) -> np.ndarray:
    """(n, 7) FLU poses with varying speed, yaw rate, roll and pitch (a bumpy, turning path)."""
    t = np.arange(n) * 0.1
    yaw = np.cumsum(0.05 * np.sin(0.3 * t + rng.uniform(0, 6)) + 0.04)
    roll, pitch = 0.1 * np.sin(1.3 * t), 0.08 * np.cos(0.9 * t)
    v = 0.5 + 0.3 * np.sin(0.5 * t)
    xy = np.cumsum(np.stack([v * np.cos(yaw), v * np.sin(yaw)], 1) * 0.1, axis=0)
    z = 0.05 * np.sin(0.7 * t)
    return np.concatenate([xy, z[:, None], P.quat_from_euler(roll, pitch, yaw)], axis=1)


def test_k_gap_target_is_the_composed_se3_motion_of_known_poses():
    rng = np.random.default_rng(0)
    poses = np.concatenate([_smooth_poses(rng, 40), _smooth_poses(rng, 30)])
    episodes = np.repeat([0, 1], [40, 30])
    step = np.concatenate([P.body_motion(poses[:40]), [np.zeros(6)], P.body_motion(poses[40:]), [np.zeros(6)]])
    for k in (1, 3, 7):
        t, tk = vo_probe.gap_pairs(episodes, k)
        assert (episodes[t] == episodes[tk]).all() and len(t) == (40 - k) + (30 - k)
        m = P.compose(P.invert(poses[t]), poses[tk])  # T_t^-1 T_t+k, ground truth
        truth = np.concatenate([m[:, :3], P.euler_from_matrix(P.quat_to_matrix(m[:, 3:]))], axis=1)
        np.testing.assert_allclose(vo_probe.compose_delta_poses(step, t, k), truth, atol=2e-5)
        if k > 1:  # summing the per-step motions is measurably wrong on a turning path
            summed = sum(step[t + j] for j in range(k))
            assert np.abs(summed[:, :2] - truth[:, :2]).max() > 1e-3
    # the oracle's feature map holds the same motion of the body: its translation and angles are M itself
    t, tk = vo_probe.gap_pairs(episodes, 3)
    feats = vo_probe.relative_pose_features(poses[t], poses[tk])
    np.testing.assert_allclose(feats[:, [0, 1, 2, 12, 13, 14]], vo_probe.compose_delta_poses(step, t, 3), atol=2e-5)
    with pytest.raises(vo_probe.ProbeError, match="gap must be >= 1"):
        vo_probe.gap_pairs(episodes, 0)
    with pytest.raises(ConfigError, match="--vo-gap 0"):
        options_from_dict({"vo_gap": 0})
    parser = argparse.ArgumentParser()
    configure_eval_parser(parser)
    args = parser.parse_args(["--policy", "a=b", "--dataset", "c=d", "--out", "o", "--vo-gap", "3"])
    assert options_from_args(args).vo_gap == 3 and options_from_dict({"vo_gap": 3}).vo_gap == 3
    assert "--vo-gap" in parser.format_help()


def _linear_world(seed: int, n_episodes: int = 8, n_frames: int = 40):
    """Latents that carry the motion linearly (z_t = A delta_pose_t + noise) and their delta_pose."""
    rng = np.random.default_rng(seed)
    dp = rng.standard_normal((n_episodes * n_frames, 6)) * [0.05, 0.02, 0.0, 0.0, 0.0, 0.03]
    a = np.random.default_rng(99).standard_normal((6, 12))
    lat = dp @ a + 0.001 * rng.standard_normal((len(dp), 12))
    return lat, dp, np.repeat(np.arange(n_episodes), n_frames)


def test_recentring_removes_a_constant_offset_and_nothing_else():
    lat, dp, eps = _linear_world(0)
    train = vo_probe.ProbeSplit(lat, dp, eps, "a")
    lat_b, dp_b, eps_b = _linear_world(1, n_episodes=4)
    plain = vo_probe.fit_and_evaluate(train, vo_probe.ProbeSplit(lat_b, dp_b, eps_b, "b"), n_bootstrap=20).to_dict()
    shift = np.random.default_rng(2).standard_normal(12)  # a constant latent offset: a constant prediction bias
    moved = vo_probe.fit_and_evaluate(train, vo_probe.ProbeSplit(lat_b + shift, dp_b, eps_b, "b"), n_bootstrap=20).to_dict()
    assert plain["mse"]["value"] < 0.05 and moved["mse"]["value"] > 20 * plain["mse"]["value"] + 0.5
    # re-centred, the offset is gone and the within-dataset tracking error is what it was
    assert moved["mse_recentred"]["value"] == pytest.approx(plain["mse_recentred"]["value"], rel=1e-6)
    assert moved["planar_mse_recentred"]["value"] == pytest.approx(plain["planar_mse_recentred"]["value"], rel=1e-6)
    assert plain["mse_recentred"]["value"] <= plain["mse"]["value"]
    # planar = dx, dy, dyaw (dz, droll, dpitch are constant here and excluded)
    assert plain["target_dims"] == [0, 1, 5] and plain["planar_dims"] == ["dx", "dy", "dyaw"]
    assert plain["planar_mse"]["value"] == pytest.approx(plain["mse"]["value"])
    # a target that moves with the latent offset is NOT a constant bias: re-centring does not hide it
    noisy = vo_probe.fit_and_evaluate(
        train, vo_probe.ProbeSplit(lat_b + np.random.default_rng(3).standard_normal(lat_b.shape), dp_b, eps_b, "b"),
        n_bootstrap=20).to_dict()
    assert noisy["mse_recentred"]["value"] > 10 * plain["mse_recentred"]["value"]


@pytest.fixture(scope="module")
def built_in(tmp_path_factory):
    """The built-in `field` scene (synthetic source through the converter) and a second, unrelated domain."""
    from lerobot_depth_wm.cli import main

    root = tmp_path_factory.mktemp("vo_sanity")
    assert main(["convert", "synthetic", str(root / "field_raw"), "--domain", "field", "--episodes", "6", "--frames",
                 "20", "--image-size", "32", "--repo-id", "local/field", "--root", str(root / "field"),
                 "--val-episodes", "0", "--workers", "1", "--no-progress"]) == 0
    other = make_contract_dataset(root / "other", style="offroad", n_episodes=3, n_frames=24, seed=1)
    return {"root": root, "field": root / "field", "other": other}


def test_oracle_decodes_built_in_motion_for_any_gap(built_in):
    ds = load_dataset(parse_source(f"field={built_in['field']}", what="--dataset"))
    assert ds.state is not None and ds.state.shape[1] == 7
    tr, te = vo_probe.split_episodes(ds.episode_index, 0.2, 0)
    split = vo_probe.ProbeSplit(ds.state, ds.delta_pose, ds.episode_index, "field", "relative_pose")
    for k in (1, 4):
        r = vo_probe.fit_and_evaluate(split.select(tr), split.select(te), gap=k, n_bootstrap=20)
        assert r.cv_skill >= 0.95 and r.extra["heldout_skill"]["value"] >= 0.95, (k, r.cv_skill)
        assert r.extra["feature_dim"] == 15 and r.extra["gap"] == k and r.n_train_pairs == len(tr) * (19 - k)


@pytest.mark.slow
def test_every_report_has_the_sanity_rows_and_the_oracle_tops_them(built_in, tmp_path):
    root = built_in["root"]
    lewm = save_untrained_policy(built_in["field"], tmp_path / "lewm")
    dino = save_untrained_policy(
        built_in["field"], tmp_path / "dino", encoder_type="dinov2", dinov2_path=str(save_random_dinov2(tmp_path / "w")),
        depth_weight=0.0, replinear_rank=0, embed_dim=DINO_EMBED,
    )
    options = EvalOptions(metrics=("vo",), probe_train="field", n_bootstrap=50, plots=False, cache_dir="")
    results = evaluate({"lewm": str(lewm), "lewm_again": str(lewm), "dino": str(dino)},
                       {"field": str(built_in["field"]), "other": str(built_in["other"])}, tmp_path / "out", options)
    sanity = results["metrics"]["vo_sanity"]
    assert set(sanity) == {"oracle", "raw pixels", "untrained (lewm)", "lewm", "lewm_again", "untrained (dino)", "dino",
                           "dino (frozen CLS)"}  # one untrained row per architecture
    assert results["models"]["lewm_again"]["untrained_row"] == "untrained (lewm)"
    assert results["models"]["dino"]["untrained_row"] == "untrained (dino)"
    field = {row: per["field"] for row, per in sanity.items()}
    assert len({json.dumps(v["test_episodes"]) for v in field.values()}) == 1  # one split for every row
    oracle = field["oracle"]
    assert oracle["cv_skill"] >= 0.95 and oracle["heldout_skill"]["value"] >= 0.95
    for row in ("raw pixels", "untrained (lewm)", "untrained (dino)"):
        assert field[row]["cv_skill"] < oracle["cv_skill"] - 0.3
        assert field[row]["heldout_skill"]["value"] < oracle["heldout_skill"]["value"]
        assert field[row]["planar_mse"]["value"] > oracle["planar_mse"]["value"]
    # feature dimensions: pairs of 7-d states -> 15, PCA pairs and differences, projector vs the frozen CLS token
    assert field["raw pixels"]["feature_dim"] == 3 * vo_probe.RAW_PIXEL_COMPONENTS
    assert field["dino"]["feature_dim"] == 2 * DINO_EMBED and field["dino (frozen CLS)"]["feature_dim"] == 2 * DINO_HIDDEN
    assert field["lewm"]["feature_dim"] == 2 * results["models"]["lewm"]["config"]["embed_dim"]
    # out of domain: the un-centred and the re-centred numbers, with intervals
    other = sanity["lewm"]["other"]
    assert other["train_dataset"] == "field" and other["mse_recentred"]["n_groups"] == 3
    assert other["mse_recentred"]["ci_low"] <= other["mse_recentred"]["value"] <= other["mse_recentred"]["ci_high"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## VO probe sanity" in report and "### other" in report and "MSE, re-centred ↓" in report
    assert "| VO probe MSE, re-centred on other's mean — other ↓ |" in report
    assert "| VO probe planar MSE (dx, dy, dyaw) — field ↓ |" in report
    for row in sanity:
        assert f"| {row} | " in report
