"""Synthetic scenes: deterministic, metric depth in the 0-1 m band, real layouts, and the CLI end to end."""

import json

import numpy as np
import pytest
from fixtures_convert import assert_contract, load

from dataset_conversion import depth as D
from dataset_conversion import scene_stats
from dataset_conversion.errors import ConversionError
from dataset_conversion.sources import robolog, synthetic, tartanground
from dataset_conversion.sources.base import Intrinsics, ReaderOptions
from lerobot_depth_wm.cli import main


@pytest.mark.parametrize("domain", synthetic.DOMAINS)
def test_render_is_deterministic_in_the_real_layout_with_near_depth(tmp_path, domain):
    a = synthetic.render(domain, tmp_path / "a", n_episodes=1, n_frames=5, image_size=32, seed=3)
    b = synthetic.render(domain, tmp_path / "b", n_episodes=1, n_frames=5, image_size=32, seed=3)
    c = synthetic.render(domain, tmp_path / "c", n_episodes=1, n_frames=5, image_size=32, seed=4)
    reader = robolog if synthetic.READER_OF_DOMAIN[domain] == "robolog" else tartanground
    eps = [reader.open_episode(reader.list_episodes(p, ReaderOptions())[0], ReaderOptions()) for p in (a, b, c)]
    assert (eps[0].read_rgb(2) == eps[1].read_rgb(2)).all() and (eps[0].read_depth(2) == eps[1].read_depth(2)).all()
    assert not (eps[0].read_rgb(2) == eps[2].read_rgb(2)).all()
    depth = eps[0].read_depth(2)
    assert ((depth > 0) & (depth < 1.0)).mean() > 0.2  # the model's 0-1 m band is populated
    assert depth.max() <= D.DEPTH_MAX_M
    # same settings re-use the rendering; other settings in the same folder are refused
    assert synthetic.render(domain, a, n_episodes=1, n_frames=5, image_size=32, seed=3) == a
    with pytest.raises(ConversionError, match="holds a synthetic rendering with other settings"):
        synthetic.render(domain, a, n_episodes=2, n_frames=5, image_size=32, seed=3)


def test_cli_synthetic_field_and_offroad(tmp_path, capfd):  # capfd: libav writes to fd 2 from C
    rc = main(["convert", "synthetic", "--domain", "field", "--episodes", "3", "--frames", "8", "--image-size", "32",
               "--repo-id", "local/field", "--root", str(tmp_path / "field"), "--val-episodes", "1", "--workers", "1",
               "--no-progress"])
    assert rc == 0
    out, err = capfd.readouterr()
    assert "[mp4 @" not in err and "moov atom" not in err, err[-2000:]  # encoders stay quiet on every episode
    assert "Wrote 2 episodes, 14 frames" in out and "Validation: 1 episodes, 7 frames" in out
    assert (tmp_path / "field_raw" / "episode_000" / "meta.json").is_file()  # raw robolog next to the output
    assert_contract(tmp_path / "field", 32, "local/field")
    conv = json.loads((tmp_path / "field" / "meta" / "conversion.json").read_text())
    assert conv["source"] == "synthetic:field" and conv["episodes"][0]["T_body_camera"] is not None
    a = np.stack([x["action"].numpy() for x in load(tmp_path / "field", "local/field")])
    assert 0.4 < a[:, 0].mean() < 1.0 and np.abs(a[:, 2]).max() < 0.5  # slow unicycle
    rc = main(["convert", "synthetic", str(tmp_path / "off_raw"), "--domain", "offroad", "--episodes", "1",
               "--frames", "6", "--image-size", "32", "--repo-id", "local/off", "--root", str(tmp_path / "off"),
               "--no-progress"])
    assert rc == 0 and (tmp_path / "off_raw" / "SynthOffroad" / "Data_diff" / "P0000" / "pose_lcam_front.txt").is_file()
    assert load(tmp_path / "off", "local/off").meta.total_frames == 5


def test_cli_errors_are_printed_not_raised(tmp_path, capsys):
    assert main(["convert", "robolog", str(tmp_path / "nothing"), "--repo-id", "a/b", "--root", str(tmp_path / "o")]) == 1
    assert "ERROR: " in capsys.readouterr().err
    assert main(["convert", "robolog", "--repo-id", "a/b", "--root", str(tmp_path / "o")]) == 1
    assert "needs an INPUT path" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["convert", "--help"])
    text = capsys.readouterr().out
    assert "field_dusk" in text and "offroad" in text
    for flag in ("--image-size", "--fps", "--val-episodes", "--on-error", "--camera", "--rgb-topic", "--topics",
                 "--push-to-hub", "--domain", "--action-from"):
        assert flag in text


def _episodes(reader, raw):
    return [reader.open_episode(spec, ReaderOptions()) for spec in reader.list_episodes(raw, ReaderOptions())]


def test_field_dusk_keeps_field_geometry_and_changes_its_appearance(tmp_path):
    field = _episodes(robolog, synthetic.render("field", tmp_path / "f", n_episodes=2, n_frames=6, image_size=32))
    dusk = _episodes(robolog, synthetic.render("field_dusk", tmp_path / "d", n_episodes=2, n_frames=6, image_size=32))
    for f, d in zip(field, dusk, strict=True):
        np.testing.assert_array_equal(f.odom_poses, d.odom_poses)
        np.testing.assert_array_equal(f.stamps_ns, d.stamps_ns)
        for i in (0, 5):
            np.testing.assert_array_equal(f.read_depth(i), d.read_depth(i))  # same rows, same camera, same dropout
            diff = np.abs(f.read_rgb(i).astype(int) - d.read_rgb(i).astype(int)).mean(2)
            assert (diff > 20).mean() > 0.5  # most pixels change colour


def test_field_depth_near_the_bottom_edge_stereo_range_and_dropout(tmp_path):
    eps = _episodes(robolog, synthetic.render("field", tmp_path / "f", n_episodes=3, n_frames=30, image_size=32))
    depth = np.stack([ep.read_depth(i) for ep in eps for i in range(len(ep.stamps_ns))])  # (N, 32, 32) metres
    bottom = depth[:, -1][depth[:, -1] > 0]
    assert bottom.max() <= 0.6 and np.median(bottom) >= 0.5  # ground (or a plant) 0.4-0.6 m away
    assert depth.max() < synthetic.FIELD_STEREO_RANGE_M and (depth[:, :4] == 0).mean() > 0.3  # far rows invalid
    near = depth[:, 16:]  # the lower half is all within range: its zeros are the random dropout
    assert 0.005 < (near == 0).mean() < 0.02


def test_scene_statistics_on_known_inputs():
    episodes = np.repeat([0, 1], 4)
    between = np.c_[episodes * 1.0, np.tile([0.0, 1.0], 4), np.ones(8)]  # all between, all within, constant
    share = scene_stats.within_episode_share(between, episodes)
    np.testing.assert_allclose(share[:2], [0.0, 1.0], atol=1e-12)
    assert np.isnan(share[2])  # a constant dimension has no share
    k = Intrinsics(16, 16, 16, 16, 32, 32)
    wall = np.full((32, 32), 2.0)  # a wall 2 m ahead
    yaw = scene_stats.image_motion_px(wall, np.array([0, 0, 0, 0, 0, 0.05]), k)
    centre = 16 * np.tan(0.05) * 64 / 32  # a pure yaw moves the centre by f tan(yaw) (64-px units)
    assert abs(np.min(yaw) - centre) < 0.05
    ahead = scene_stats.image_motion_px(wall, np.array([1.0, 0, 0, 0, 0, 0]), k)  # halfway to the wall
    np.testing.assert_allclose(ahead.max(), np.hypot(15.5, 15.5) * 64 / 32, rtol=1e-6)  # corners: double
    assert len(scene_stats.image_motion_px(np.zeros((32, 32)), np.zeros(6), k)) == 0  # no known depth


@pytest.mark.parametrize("domain", synthetic.DOMAINS)
def test_most_motion_varies_within_episodes_and_moves_the_image(tmp_path, domain):
    raw = synthetic.render(domain, tmp_path / "raw", n_episodes=5, n_frames=80, image_size=32, seed=0)
    stats = scene_stats.log_statistics(synthetic.READER_OF_DOMAIN[domain], raw)
    pose_share, action_share = stats.shares()
    varying = stats.delta_pose.std(0) > 1e-3
    assert varying.all()  # every delta_pose dimension moves (also dy, droll, dpitch)
    assert (pose_share > 0.7).all(), pose_share
    assert (action_share[np.isfinite(action_share)] > 0.7).all(), action_share
    assert np.median(stats.motion_px) >= 1.0  # pixels per 10 Hz step at 64 px
    assert abs(np.corrcoef(stats.delta_pose[:, 0], stats.delta_pose[:, 2])[0, 1]) < 0.99  # dx, dz not 1 DOF
    assert abs(np.corrcoef(stats.delta_pose[:, 3], stats.delta_pose[:, 5])[0, 1]) < 0.9  # nor droll, dyaw
    assert np.abs(stats.action[:, 2]).max() > 0.4  # turns reach ~0.5 rad/s
    assert (np.abs(stats.action[:, 0]) < 0.05).mean() > 0.01  # and the base stops sometimes
