"""The decoded-frame cache (train/frame_cache.py) gives LeRobot's own frames, decoding each file once."""

import torch
from lerobot.datasets import dataset_reader

from lerobot_depth_wm.train import frame_cache

CLIP = [-3 / 10, -2 / 10, -1 / 10, 0.0]  # a depth_lewm clip at 10 fps: history 3, frameskip 1


def _items(ds, indices):
    dataset = ds.load(delta_timestamps={"observation.images.rgb": CLIP, "observation.images.depth": CLIP})
    return [dataset[i] for i in indices]


def test_cached_frames_equal_lerobots_decoder_bit_for_bit(tiny_rgbd, monkeypatch):
    monkeypatch.setattr(dataset_reader, "decode_video_frames", dataset_reader.decode_video_frames)  # restored after
    indices = [0, 1, 5, 15, 16, 20, 31]  # episode starts (padded clips), middles, ends, both episodes
    reference = _items(tiny_rgbd, indices)
    frames = frame_cache.install(budget_mb=64)
    assert frames is not None and frames.used_bytes == 0  # nothing decoded before a clip is asked for
    cached = _items(tiny_rgbd, indices)
    files = len({path for path, _ in frames._files})
    assert files >= 2 and frames.used_bytes > 0  # RGB and depth files, each decoded in full once
    for ref, got in zip(reference, cached, strict=True):
        for key in ("observation.images.rgb", "observation.images.depth"):
            assert got[key].dtype == ref[key].dtype and torch.equal(got[key], ref[key]), key
        assert torch.equal(got["observation.images.rgb_is_pad"], ref["observation.images.rgb_is_pad"])
    used = frames.used_bytes
    _items(tiny_rgbd, indices)
    assert frames.used_bytes == used  # served from memory: no file decoded twice


def test_a_file_over_the_budget_is_decoded_per_clip_with_the_same_frames(tiny_rgbd, monkeypatch, caplog):
    monkeypatch.setattr(dataset_reader, "decode_video_frames", dataset_reader.decode_video_frames)
    reference = _items(tiny_rgbd, [3, 20])
    frames = frame_cache.DecodedFrames(budget_bytes=1024)  # smaller than one 32-px file
    dataset_reader.decode_video_frames = frame_cache.caching_decoder(dataset_reader.decode_video_frames, frames)
    got = _items(tiny_rgbd, [3, 20])
    assert frames.used_bytes == 0 and "does not fit" in caplog.text and "frame_cache_mb" in caplog.text
    for ref, item in zip(reference, got, strict=True):
        assert torch.equal(item["observation.images.rgb"], ref["observation.images.rgb"])
        assert torch.equal(item["observation.images.depth"], ref["observation.images.depth"])
