"""TartanGround / TartanAir v1 -> LeRobotDataset: layouts, NED->FLU actions, sky depth, errors."""

import numpy as np
import pytest
from fixtures_convert import V, W_Z, assert_contract, circle_poses, frame_images, load, ned_from_flu, write_tartanground_trajectory

from dataset_conversion.convert import convert
from dataset_conversion.depth import DEPTH_MAX_M
from dataset_conversion.errors import ConversionError
from dataset_conversion.sources.base import ReaderOptions

SIZE = 32


def run(src, out, **kw):
    return convert("tartanground", src, "local/x", out, image_size=SIZE, workers=1, progress=False, **kw)


def test_environment_root_converts_every_trajectory_with_flu_actions(tmp_path):
    root = tmp_path / "TartanGround"
    write_tartanground_trajectory(root / "ForestEnv" / "Data_diff" / "P0000", n=10, w=W_Z)
    write_tartanground_trajectory(root / "ForestEnv" / "Data_diff" / "P0001", n=8, w=-W_Z)  # a right turn
    write_tartanground_trajectory(root / "Desert" / "Data_omni" / "P0000", n=6)
    summary = run(root / "ForestEnv", tmp_path / "forest")
    assert summary.episodes == 2 and summary.frames == 9 + 7
    ds = assert_contract(tmp_path / "forest", SIZE)
    assert ds.meta.fps == 10
    a = np.stack([ds[i]["action"].numpy() for i in range(len(ds))])
    np.testing.assert_allclose(a[:9, 2], W_Z, atol=1e-4)  # left turn: positive yaw rate in FLU
    np.testing.assert_allclose(a[9:, 2], -W_Z, atol=1e-4)  # right turn: negative
    np.testing.assert_allclose(a[:, 0], V, atol=1e-3)
    assert (a[:9, 1] > 0).all() and (a[9:, 1] < 0).all()
    assert ds[3]["task"] == "drive through ForestEnv (diff)"
    depth = ds[3]["observation.images.depth"].numpy()[0] / 1000
    assert depth[0].max() == pytest.approx(DEPTH_MAX_M)  # sky (1e4 m) saturates at the far limit
    _, true = frame_images(3, 48, 48)
    near = (true[16:32, 16:32] > 0) & (true[16:32, 16:32] < 1.0)
    assert near.any()
    # root and single trajectory levels are accepted too
    assert run(root, tmp_path / "all").episodes == 3
    assert run(root / "Desert" / "Data_omni" / "P0000", tmp_path / "one").episodes == 1


def test_tartanair_v1_layout_and_camera_choice(tmp_path):
    traj = tmp_path / "abandonedfactory" / "Easy" / "P000"
    (traj / "image_left").mkdir(parents=True)
    (traj / "depth_left").mkdir()
    import cv2

    for i in range(6):
        rgb, depth = frame_images(i, 48, 64)
        cv2.imwrite(str(traj / "image_left" / f"{i:06d}_left.png"), rgb[..., ::-1])
        np.save(traj / "depth_left" / f"{i:06d}_left_depth.npy", np.where(depth > 0, depth, 0.5).astype(np.float32))
    np.savetxt(traj / "pose_left.txt", ned_from_flu(circle_poses(6)))
    run(tmp_path, tmp_path / "v1")
    conv = load(tmp_path / "v1")
    assert conv.meta.total_frames == 5
    import json

    intr = json.loads((tmp_path / "v1" / "meta" / "conversion.json").read_text())["episodes"][0]["intrinsics"]
    # 64x48 source, fx = W / 2 = 32 -> centred 48x48 crop -> 32 px: fx = 32 * 32 / 48, principal point centred
    assert intr == pytest.approx({"fx": 64 / 3, "fy": 64 / 3, "cx": 16.0, "cy": 16.0, "width": 32, "height": 32})
    write_tartanground_trajectory(tmp_path / "E" / "Data_diff" / "P0000", n=5, camera="rcam_left")
    with pytest.raises(ConversionError, match=r"no trajectory with image_lcam_back/ found. Cameras present: \['rcam_left'\]"):
        convert("tartanground", tmp_path / "E", "local/x", tmp_path / "bad", reader_options=ReaderOptions(camera="lcam_back"))
    s = convert("tartanground", tmp_path / "E", "local/x", tmp_path / "rcam", image_size=SIZE, workers=1, progress=False,
                reader_options=ReaderOptions(camera="rcam_left"))
    assert s.episodes == 1


def test_count_mismatch_names_the_three_counts(tmp_path):
    traj = write_tartanground_trajectory(tmp_path / "E" / "Data_diff" / "P0003", n=6)
    (traj / "depth_lcam_front" / "000004_lcam_front_depth.png").unlink()
    with pytest.raises(ConversionError, match=r"count mismatch: 6 images in image_lcam_front/, 5 depth maps in "
                                              r"depth_lcam_front/, 6 poses in pose_lcam_front.txt"):
        run(tmp_path / "E", tmp_path / "out")
    assert not (tmp_path / "out").exists()
