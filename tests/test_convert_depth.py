"""Depth units, invalid pixels, nearest-neighbour resizing, compressedDepth and the storage round trip."""

import struct

import cv2
import numpy as np
import pytest

from dataset_conversion import depth as D
from dataset_conversion import writer as W
from dataset_conversion.errors import ConversionError


def test_units_and_invalid_conventions():
    mm = np.array([[0, 1, 500, 65535]], dtype=np.uint16)
    np.testing.assert_allclose(D.to_metres(mm, "mm", "x"), [[0, 0.001, 0.5, D.DEPTH_MAX_M]])
    m = np.array([[np.nan, -np.inf, np.inf, -1.0, 0.0, 0.7, 1e4, 1e-5]], dtype=np.float32)
    out = D.to_metres(m, "m", "x")
    np.testing.assert_allclose(out, [[0, 0, D.DEPTH_MAX_M, 0, 0, 0.7, D.DEPTH_MAX_M, D.MIN_VALID_M]], rtol=1e-6)
    assert out.dtype == np.float32
    with pytest.raises(ConversionError, match="millimetre depth must be an integer"):
        D.to_metres(m, "mm", "f.png frame 3")
    with pytest.raises(ConversionError, match="f.npy frame 2: metre depth must be float"):
        D.to_metres(mm, "m", "f.npy frame 2")


def test_nearest_resize_never_blends_and_crop_intrinsics():
    depth = np.zeros((40, 60), np.float32)
    depth[:, 30:] = 5.0
    depth[::3, ::4] = 0.0
    out = D.crop_resize_depth(depth, 16)
    assert set(np.unique(out)) <= {0.0, 5.0}  # only source values, no averages across the edge
    cols = np.tile(np.arange(60, dtype=np.float32), (40, 1))  # depth = source column, 60x40 -> centred 40x40
    # Each output pixel takes the source pixel under its centre: columns 11, 13, .., 49 (symmetric), not 10..48.
    np.testing.assert_array_equal(D.crop_resize_depth(cols, 20)[0], 10 + 2 * np.arange(20) + 1)
    k = D.resized_intrinsics(30, 30, 30, 20, 60, 40, 20)  # 60x40 -> centred 40x40 -> 20x20
    assert k == {"fx": 15.0, "fy": 15.0, "cx": 10.0, "cy": 10.0, "width": 20, "height": 20}
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[:, 10:50] = 200  # exactly the centred square
    assert (D.crop_resize_rgb(rgb, 20) == 200).all()


def test_compressed_depth_16uc1_and_32fc1_inverse_depth():
    mm = (np.arange(24, dtype=np.uint16).reshape(4, 6) * 100)
    ok, png = cv2.imencode(".png", mm)
    arr, unit = D.decode_compressed_depth(struct.pack("<iff", 0, 0, 0) + png.tobytes(), "16UC1; compressedDepth", "t")
    assert unit == "mm" and (arr == mm).all()
    # 32FC1, as compressed_depth_image_transport encodes it: quantA = q (q + 1), quantB = 1 - quantA / depth_max,
    # v = quantA / depth + quantB as uint16, v = 0 invalid
    depth_max, q = 10.0, 100.0
    qa, qb = np.float32(q * (q + 1)), np.float32(1 - q * (q + 1) / depth_max)
    true = np.array([[0.5, 1.0, 2.0], [4.0, 8.0, np.nan]], np.float32)
    v = np.where(np.isfinite(true), np.rint(qa / np.where(np.isfinite(true), true, 1) + qb), 0).astype(np.uint16)
    ok, png = cv2.imencode(".png", v)
    arr, unit = D.decode_compressed_depth(struct.pack("<iff", 0, qa, qb) + png.tobytes(), "32FC1; compressedDepth", "t")
    assert unit == "m" and np.isnan(arr[1, 2])
    np.testing.assert_allclose(arr[np.isfinite(true)], true[np.isfinite(true)], rtol=2e-3)
    with pytest.raises(ConversionError, match="could not be decoded"):
        D.decode_compressed_depth(b"\0" * 12 + b"not a png", "16UC1; compressedDepth", "bag /d @ 5")


def test_tartan_depth_png_round_trip(tmp_path):
    depth = np.random.default_rng(0).uniform(0.1, 1e4, (8, 9)).astype(np.float32)
    D.write_tartan_depth_png(tmp_path / "d.png", depth)
    assert (D.read_tartan_depth_png(tmp_path / "d.png") == depth).all()


def test_quantiser_bound_is_a_few_millimetres_in_the_model_band():
    assert D.quantisation_error_bound_m(1.0) < 1e-3
    assert D.quantisation_error_bound_m(0.0) < 0.5e-3


def test_depth_video_round_trip_within_the_bound(tmp_path):
    """Noisy 0-1.2 m depth (the hard case for the codec) + invalid + far pixels through LeRobot's depth video."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    size, n = 32, 8
    rng = np.random.default_rng(1)
    frames = []
    writer = W.EpisodeWriter("local/depth", tmp_path / "ds", fps=10, image_size=size, robot_type=None)
    with W.quiet_encoders():
        for i in range(n):
            d = rng.uniform(0.0, 1.2, (size, size)).astype(np.float32)
            d[0, :4] = [0.0, np.nan, np.inf, 1e4]  # invalid, invalid, too far, sky
            metres = D.to_metres(d, "m", "test")
            frames.append(metres)
            writer.add_frame({
                W.RGB_KEY: rng.integers(0, 255, (size, size, 3), dtype=np.uint8),
                W.DEPTH_KEY: metres[..., None],
                W.STATE_KEY: np.zeros(7, np.float32), W.ACTION_KEY: np.zeros(3, np.float32),
                W.DELTA_POSE_KEY: np.zeros(6, np.float32), W.STAMP_KEY: np.array([i], np.int64), "task": "t",
            })
        writer.save_episode()
        writer.finalize()
    for unit, scale, extra in (("m", 1.0, 0.0), ("mm", 1000.0, 0.5e-3)):
        ds = LeRobotDataset("local/depth", root=tmp_path / "ds", video_backend="pyav", depth_output_unit=unit)
        for i in range(n):
            got = ds[i][W.DEPTH_KEY].numpy()[0] / scale  # (H, W) metres
            true = frames[i]
            assert got[0, 0] == 0.0 and got[0, 1] == 0.0  # invalid stays exactly 0
            assert got[0, 2] == pytest.approx(D.DEPTH_MAX_M) and got[0, 3] == pytest.approx(D.DEPTH_MAX_M)
            band = (true > 0) & (true <= 1.2)
            err = np.abs(got - true)[band]
            bound = D.quantisation_error_bound_m(true[band]) + extra
            assert (err <= bound).all(), f"frame {i} ({unit}): max error {err.max() * 1000:.3f} mm"
            assert err.max() < 1.5e-3
