"""Synthetic scenes: deterministic, metric depth in the 0-1 m band, real layouts, and the CLI end to end."""

import json

import numpy as np
import pytest
from fixtures_convert import assert_contract, load

from dataset_conversion import depth as D
from dataset_conversion.errors import ConversionError
from dataset_conversion.sources import robolog, synthetic, tartanground
from dataset_conversion.sources.base import ReaderOptions
from lerobot_depth_wm.cli import main


@pytest.mark.parametrize("domain", ["field", "offroad"])
def test_render_is_deterministic_in_the_real_layout_with_near_depth(tmp_path, domain):
    a = synthetic.render(domain, tmp_path / "a", n_episodes=1, n_frames=5, image_size=32, seed=3)
    b = synthetic.render(domain, tmp_path / "b", n_episodes=1, n_frames=5, image_size=32, seed=3)
    c = synthetic.render(domain, tmp_path / "c", n_episodes=1, n_frames=5, image_size=32, seed=4)
    reader = robolog if domain == "field" else tartanground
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
    for flag in ("--image-size", "--fps", "--val-episodes", "--on-error", "--camera", "--rgb-topic", "--topics",
                 "--push-to-hub", "--domain", "--action-from"):
        assert flag in text
