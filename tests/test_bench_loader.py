"""The loader benchmark's storage options are real LeRobotDatasets: stock LeRobot loads each one and returns the
written frames (within the codec's tolerance) in the clip layout lerobot-train asks for. Behaviour only, no timing."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench_loader as B
from dataset_conversion.depth import quantisation_error_bound_m


@pytest.mark.parametrize("storage", list(B.STORAGE))
def test_storage_option_round_trips_through_stock_lerobot(tmp_path, storage):
    size, frames = 32, 12
    written = B.write_dataset(tmp_path / storage, size, storage, episodes=1, frames=frames)
    ds = B.open_for_training(tmp_path / storage)
    rgb_dtype, depth_dtype = B.STORAGE[storage]
    assert ds.meta.features[B.RGB]["dtype"] == rgb_dtype
    assert ds.meta.features[B.DEPTH]["dtype"] == depth_dtype
    assert len(ds) == frames

    item = ds[7]  # clip of frames 4..7
    assert item[B.RGB].shape == (len(B.CLIP), 3, size, size)
    assert item[B.DEPTH].shape == (len(B.CLIP), 1, size, size)
    assert not item[f"{B.RGB}_is_pad"].any()
    for k, i in enumerate(range(4, 8)):
        rgb, depth_mm = written[i]
        got = item[B.RGB][k].permute(1, 2, 0).numpy().astype(np.float64)
        if rgb_dtype == "video":  # uint8 from the decoder; lossy AV1 (crf 30, 4:2:0): the right frame, closely
            errors = [np.abs(got - w[0]).mean() for w in written]
            assert int(np.argmin(errors)) == i and errors[i] < 12.0
        else:  # PNG: lossless, LeRobot hands images as float in [0, 1]
            np.testing.assert_allclose(got * 255, rgb, atol=0.5)
        got_mm = item[B.DEPTH][k, 0].numpy()
        if depth_dtype == "video":  # 12-bit log quantiser + millimetre read-back rounding
            bound_mm = 1000 * quantisation_error_bound_m(depth_mm / 1000.0) + 0.5
            assert (np.abs(got_mm - depth_mm) <= bound_mm).all()
        else:  # 16-bit TIFF: exact
            np.testing.assert_array_equal(got_mm, depth_mm)
