"""robolog -> LeRobotDataset: contract, values, resampling, validation split, errors, atomic output."""

import json
import math
import shutil

import cv2
import numpy as np
import pytest
from fixtures_convert import FPS, V, W_Z, assert_contract, frame_images, load, write_robolog, write_robolog_episode

from dataset_conversion import writer as W
from dataset_conversion.convert import convert
from dataset_conversion.errors import ConversionError

SIZE = 32


def run(src, out, **kw):
    kw.setdefault("image_size", SIZE)
    kw.setdefault("workers", 1)
    kw.setdefault("progress", False)
    return convert("robolog", src, "local/x", out, **kw)


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    base = tmp_path_factory.mktemp("robolog")
    src = write_robolog(base / "logs", n_episodes=3, n=12, h=32, w=40)
    summary = run(src, base / "out", val_episodes=1)
    return base, src, summary


def test_contract_values_and_metadata(converted):
    base, src, summary = converted
    assert summary.episodes == 2 and summary.val_episodes == 1
    assert summary.frames == 2 * 11 and summary.val_frames == 11  # the last frame has no t+1
    ds = assert_contract(base / "out", SIZE)
    assert ds.meta.fps == FPS
    actions = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    # frames are jittered by 1 ms but poses are interpolated at the true stamps, so v and yaw rate come back
    np.testing.assert_allclose(actions[:, 0], V, atol=2e-3)
    np.testing.assert_allclose(actions[:, 2], W_Z, atol=2e-3)
    item = ds[5]
    assert item["timestamp"].item() == pytest.approx(item["frame_index"].item() / FPS)
    assert item["source_stamp_ns"].item() == 1_650_000_000_000_000_000 + 5 * 100_000_000 + 1_000_000
    state0 = ds[0]["observation.state"].numpy()
    np.testing.assert_allclose(state0, [0, 0, 0, 0, 0, 0, 1], atol=1e-6)
    yaw5 = 2 * math.atan2(item["observation.state"][5].item(), item["observation.state"][6].item())
    assert yaw5 == pytest.approx(W_Z * 0.501, abs=2e-3)
    # RGB is the centred 32x32 crop of the 40x32 source (area resize is the identity here); depth in mm
    rgb, depth = frame_images(5, 32, 40, seed=0)
    got_rgb = item["observation.images.rgb"].numpy().transpose(1, 2, 0) * 255  # lossy AV1: compare on average
    err_centre = np.abs(got_rgb - rgb[:, 4:36]).mean()
    assert err_centre < 8 and err_centre < 0.5 * np.abs(got_rgb - rgb[:, 0:32]).mean()  # the crop is centred
    got = item["observation.images.depth"].numpy()[0]
    true_mm = np.rint(depth[:, 4:36] * 1000)
    assert (got[true_mm == 0] == 0).all()  # invalid pixels stay 0
    np.testing.assert_allclose(got[true_mm > 0], true_mm[true_mm > 0], atol=1.5 + 0.004 * true_mm.max())
    conv = json.loads((base / "out" / "meta" / "conversion.json").read_text())
    assert conv["source"] == "robolog" and conv["settings"]["image_size"] == SIZE
    assert conv["episodes"][0]["intrinsics"] == {"fx": 20.0, "fy": 20.0, "cx": 16.0, "cy": 16.0, "width": 32, "height": 32}
    val = json.loads((base / "out_val" / "meta" / "conversion.json").read_text())
    assert [e["name"] for e in val["episodes"]] == ["ep01"] and [e["name"] for e in conv["episodes"]] == ["ep00", "ep02"]
    assert load(base / "out_val", "local/x_val").meta.total_episodes == 1


def test_refuses_to_overwrite_a_complete_dataset(converted):
    base, src, _ = converted
    with pytest.raises(ConversionError, match="a complete dataset already exists"):
        run(src, base / "out")


def test_fps_subsampling_commands_and_npy_depth(tmp_path):
    src = write_robolog_episode(tmp_path / "ep", n=13, depth_kind="npy")
    summary = run(src, tmp_path / "out", fps=5, action_from="commands")
    ds = load(tmp_path / "out")
    assert ds.meta.fps == 5 and summary.frames == 6  # 7 frames on the 5 Hz grid, minus the last
    stamps = [ds[i]["source_stamp_ns"].item() for i in range(len(ds))]
    np.testing.assert_allclose(np.diff(stamps), 200_000_000, atol=1_000_000)
    np.testing.assert_allclose(ds[2]["action"].numpy(), [V, 0, W_Z], atol=1e-6)  # held commands, exactly
    assert summary.dropped["not on the fps grid (subsampled or duplicate stamps)"] == 6
    with pytest.raises(ConversionError, match="higher than the source frame rate"):
        run(src, tmp_path / "out2", fps=20)


def test_gap_splits_the_episode(tmp_path):
    src = write_robolog_episode(tmp_path / "ep", n=12, gap_after=4)  # frames 0-4, a 1 s pause, frames 5-11
    summary = run(src, tmp_path / "out")
    assert summary.episodes == 2 and summary.frames == 4 + 6
    conv = json.loads((tmp_path / "out" / "meta" / "conversion.json").read_text())
    assert [e["name"] for e in conv["episodes"]] == ["ep", "ep#1"]
    ds = load(tmp_path / "out")
    assert ds[4]["episode_index"].item() == 1 and ds[4]["frame_index"].item() == 0
    np.testing.assert_allclose(ds[4]["observation.state"].numpy(), [0, 0, 0, 0, 0, 0, 1], atol=1e-6)


def _bad(tmp_path, name, mutate, n_episodes=2):
    src = write_robolog(tmp_path / name, n_episodes=n_episodes, n=8)
    mutate(src / "ep01")
    return src


BAD_INPUTS = {
    "truncated_rgb": (lambda ep: (ep / "rgb" / "0003.png").write_bytes((ep / "rgb" / "0003.png").read_bytes()[:40]),
                      r"ep01/rgb/0003.png: cannot read the RGB image"),
    "depth_wrong_size": (lambda ep: cv2.imwrite(str(ep / "depth" / "0002.png"), np.zeros((10, 10), np.uint16)),
                         r"0002.png \(frame 2\): depth is 10x10, expected 40x32"),
    "depth_wrong_dtype": (lambda ep: cv2.imwrite(str(ep / "depth" / "0001.png"), np.zeros((32, 40), np.uint8)),
                          r"0001.png: depth PNG must be 16-bit single channel"),
    "count_mismatch": (lambda ep: (ep / "depth" / "0006.png").unlink(),
                       r"1 of 8 depth files listed are missing, first at frame 6"),
    "non_monotonic": (lambda ep: (ep / "frames.csv").write_text(
        (ep / "frames.csv").read_text().replace("1650000000200000000", "1650000000100000000")),
        r"frames.csv: stamps are not strictly increasing at data row 3 \(1650000000101000000 then 1650000000100000000"),
    "nan_pose": (lambda ep: (ep / "odometry.csv").write_text(
        "\n".join([(ep / "odometry.csv").read_text().splitlines()[0]] + [
            ",".join(["nan" if (k == 3 and j == 1) else c for j, c in enumerate(r.split(","))])
            for k, r in enumerate((ep / "odometry.csv").read_text().splitlines()[1:])]) + "\n"),
        r"odometry.csv: pose 3 is not finite"),
    "empty_episode": (lambda ep: (ep / "frames.csv").write_text("t_ns,rgb,depth\n"),
                      r"frames.csv: the episode has no frames"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_inputs_fail_with_file_frame_and_fix(tmp_path, case):
    mutate, pattern = BAD_INPUTS[case]
    src = _bad(tmp_path, case, mutate)
    with pytest.raises(ConversionError, match=pattern) as info:
        run(src, tmp_path / "out")
    assert "Episode 'ep01'" in str(info.value)
    assert not (tmp_path / "out").exists() and not W.staging_dir(tmp_path / "out").exists()


def test_skip_episode_converts_the_rest_and_reports(tmp_path):
    mutate, _ = BAD_INPUTS["truncated_rgb"]
    src = _bad(tmp_path, "skip", mutate, n_episodes=3)
    summary = run(src, tmp_path / "out", on_error="skip-episode")
    assert summary.episodes == 2 and [n for n, _ in summary.skipped] == ["ep01"]
    assert "cannot read the RGB image" in summary.skipped[0][1] and "skipped episode ep01" in str(summary)
    ds = load(tmp_path / "out")
    assert ds.meta.total_episodes == 2 and len(ds) == 14
    ds[len(ds) - 1]  # the last frame decodes: the discarded half episode left nothing behind


def test_interrupted_run_leaves_no_complete_output_and_rerun_finishes(tmp_path, monkeypatch):
    src = write_robolog(tmp_path / "logs", n_episodes=2, n=8)
    import dataset_conversion.convert as C

    real = C.write_segment
    calls = []

    def crash_on_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the user pressed Ctrl-C half-way
        return real(*args, **kwargs)

    monkeypatch.setattr(C, "write_segment", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        run(src, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not W.is_complete(tmp_path / "out")
    # a crash that kills the process leaves the staging folder: simulate it, then re-run
    W.staging_dir(tmp_path / "out").mkdir()
    (W.staging_dir(tmp_path / "out") / "junk").write_text("half-written")
    monkeypatch.setattr(C, "write_segment", real)
    summary = run(src, tmp_path / "out")
    assert summary.episodes == 2 and W.is_complete(tmp_path / "out")
    assert not W.staging_dir(tmp_path / "out").exists()


def test_parallel_workers_match_a_single_process(tmp_path):
    src = write_robolog(tmp_path / "logs", n_episodes=3, n=8)
    run(src, tmp_path / "one", workers=1)
    run(src, tmp_path / "two", workers=2)
    a, b = load(tmp_path / "one"), load(tmp_path / "two")
    assert a.meta.total_episodes == b.meta.total_episodes == 3 and len(a) == len(b)
    for i in (0, 7, len(a) - 1):
        for key in ("action", "observation.state", "delta_pose", "episode_index", "source_stamp_ns"):
            assert (a[i][key] == b[i][key]).all(), key
        assert (a[i]["observation.images.depth"] == b[i]["observation.images.depth"]).all()
    ca = json.loads((tmp_path / "one" / "meta" / "conversion.json").read_text())["episodes"]
    cb = json.loads((tmp_path / "two" / "meta" / "conversion.json").read_text())["episodes"]
    assert [e["name"] for e in ca] == [e["name"] for e in cb] == ["ep00", "ep01", "ep02"]
    shutil.rmtree(tmp_path / "one")
