"""The clip reader (train/clip_reader.py) returns LeRobot's own samples, key for key and bit for bit."""

import pickle

import pytest
import torch
from lerobot.datasets import dataset_reader
from lerobot.datasets.dataset_reader import DatasetReader

from lerobot_depth_wm.train import clip_reader, frame_cache

FPS = 10
N, F = 3, 5  # the study recipe's history and frameskip: clips reach 15 frames back, past episode starts
CLIP = [(i - N) * F / FPS for i in range(N + 1)]
ACTIONS = [d / FPS for d in range(-N * F, 0)]
WINDOWS = {"observation.images.rgb": CLIP, "observation.images.depth": CLIP, "observation.state": CLIP, "action": ACTIONS}


def assert_same_item(ref: dict, got: dict) -> None:
    assert list(got) == list(ref)  # the same keys, in LeRobot's order
    for key, value in ref.items():
        if isinstance(value, torch.Tensor):
            assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
            assert torch.equal(got[key], value), key
        else:
            assert got[key] == value, key


@pytest.mark.parametrize("cache_mb", [0, 64], ids=["decoded-per-clip", "frame-cache"])
@pytest.mark.parametrize("episodes", [None, [1]], ids=["all-episodes", "episode-subset"])
def test_clips_equal_lerobots_reader_bit_for_bit(tiny_rgbd, monkeypatch, cache_mb, episodes):
    monkeypatch.setattr(dataset_reader, "decode_video_frames", dataset_reader.decode_video_frames)  # restored after
    frame_cache.install(cache_mb)
    kwargs = dict(delta_timestamps=WINDOWS, return_uint8=True, episodes=episodes)  # as lerobot-train opens it
    reference, fast = tiny_rgbd.load(**kwargs), tiny_rgbd.load(**kwargs)
    assert clip_reader.install(fast) and type(fast.reader) is clip_reader.ClipReader
    assert type(reference.reader) is DatasetReader
    # episode starts (padded clips), the first unpadded clip, middles, ends
    for i in [0, 1, 4, 5, 8, len(reference) - 1, len(reference) - 2, len(reference) // 2]:
        assert_same_item(reference[i], fast[i])


def test_float_frames_and_a_state_free_window_match_too(tiny_rgbd):
    windows = {"observation.images.rgb": CLIP, "action": ACTIONS}  # RGB float in [0, 1]; depth one frame
    reference, fast = tiny_rgbd.load(delta_timestamps=windows), tiny_rgbd.load(delta_timestamps=windows)
    assert clip_reader.install(fast)
    for i in [0, 7, 16, 31]:
        assert_same_item(reference[i], fast[i])


def test_workers_unpickle_a_clip_reader_without_its_columns(tiny_rgbd):
    dataset = tiny_rgbd.load(delta_timestamps=WINDOWS, return_uint8=True)
    assert clip_reader.install(dataset)
    first = dataset[9]
    assert dataset.reader._clip_columns is not None
    copy = pickle.loads(pickle.dumps(dataset))  # what a spawned DataLoader worker receives
    assert type(copy.reader) is clip_reader.ClipReader and copy.reader._clip_columns is None
    assert_same_item(first, copy[9])


def test_datasets_with_image_columns_keep_lerobots_reader(make_dataset):
    images = make_dataset(name="depth_images", depth_dtype="image")  # depth as 16-bit TIFF in the parquet files
    dataset = images.load(delta_timestamps={"observation.images.rgb": CLIP})
    assert not clip_reader.install(dataset)
    assert type(dataset.reader) is DatasetReader
