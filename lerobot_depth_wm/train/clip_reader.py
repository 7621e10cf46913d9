"""Clips assembled from in-memory columns for `lerobot-train`: LeRobot's samples without its per-sample cost.

LeRobot 0.6.1's map-style reader (datasets/dataset_reader.py, `DatasetReader.get_item`) builds each sample
through the HF dataset's row access: one formatted row, then one `select` + format per windowed key (state,
action, each camera's timestamps), and the episode's bounds and video offsets from `meta.episodes` (another HF
dataset row each time); with two cameras it then starts a thread pool per sample. Measured on a 2-core CPU
with the decoded-frame cache, that is ~9 ms per sample (a clip of 4 frames, 15 actions, RGB + depth), ~1.2 s
of a batch of 128, while the frames themselves come from memory in well under a millisecond
(benchmarks/RESULTS.md, "Data path").

`ClipReader` is a DatasetReader whose `get_item` does the same work from tensors: every tabular column of the
selected episodes is converted ONCE, by LeRobot's own `hf_transform_to_torch` (so dtypes and values are
LeRobot's), and stacked into one tensor per column; the episodes' bounds, video files and video offsets are
read once from the metadata. A sample is then a few tensor indexings, with LeRobot's clamping and padding
rules. Frames still come from `dataset_reader.decode_video_frames` (the decoded-frame cache when it is on),
cameras one after the other when the cache serves them and in LeRobot's thread pool when they are decoded.
The result equals LeRobot's `get_item`, key for key, bit for bit (tests/test_clip_reader.py).

Only datasets whose columns are all numeric qualify (video cameras; no image or language columns, which
LeRobot decodes per row): others keep LeRobot's reader (`use_clip_reader` says which). Streaming datasets
have their own reader (train/streaming.py) and are not touched. The class is swapped on the dataset's reader
instance, so DataLoader workers (spawned: they unpickle the reader) run it too; its columns are not pickled
but rebuilt in each worker.
"""

from __future__ import annotations

import logging

import torch
from lerobot.datasets import dataset_reader
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.io_utils import hf_transform_to_torch
from torch import Tensor

from lerobot_depth_wm.train import frame_cache


class ClipColumns:
    """The selected episodes' tabular columns as tensors (row i = relative index i) and per-episode facts."""

    def __init__(self, reader: DatasetReader):
        hf = reader.hf_dataset
        self.source = hf  # the HF dataset these columns were read from
        names = hf.column_names
        rows = hf.with_format(None)[:]  # {column: [values]}, no transform: converted below as LeRobot does
        converted = hf_transform_to_torch({name: rows[name] for name in names})
        self.columns: dict[str, Tensor] = {name: torch.stack(converted[name]) for name in names}  # (n, ...)
        meta = reader._meta
        episodes = meta.episodes
        self.episode_from = dict(zip(episodes["episode_index"], episodes["dataset_from_index"], strict=True))
        self.episode_to = dict(zip(episodes["episode_index"], episodes["dataset_to_index"], strict=True))
        self.video_from: dict[str, dict[int, float]] = {}
        self.video_path: dict[str, dict[int, object]] = {}
        for key in meta.video_keys:
            self.video_from[key] = dict(zip(episodes["episode_index"], episodes[f"videos/{key}/from_timestamp"], strict=True))
            self.video_path[key] = {ep: reader.root / meta.get_video_file_path(ep, key) for ep in self.episode_from}
        self.task_names = [str(name) for name in meta.tasks.index]  # task_index -> task string


def metric_depth(codes: Tensor, config, output_unit: str) -> Tensor:
    """Decoded depth video codes (n, 1, H, W) -> depth in `output_unit`, with the camera's DepthEncoderConfig
    (LeRobot's `dequantize_depth`, as its readers call it)."""
    return dataset_reader.dequantize_depth(codes, depth_min=config.depth_min, depth_max=config.depth_max,
                                           shift=config.shift, use_log=config.use_log, output_unit=output_unit)


def use_clip_reader(dataset) -> bool:
    """Whether `dataset` (a LeRobotDataset) can be read by ClipReader: every column numeric, cameras as video."""
    meta = dataset.meta
    if meta.image_keys or getattr(meta, "has_language_columns", False):
        return False
    reader = dataset._ensure_reader()
    if reader.hf_dataset is None:
        return False
    return all(getattr(feature, "dtype", None) not in (None, "string") for feature in _leaf_features(reader.hf_dataset.features))


def _leaf_features(features) -> list:
    leaves = []
    for feature in features.values():
        while hasattr(feature, "feature"):  # List / Sequence of values
            feature = feature.feature
        leaves.append(feature)
    return leaves


class ClipReader(DatasetReader):
    """LeRobot's DatasetReader, with `get_item` served from ClipColumns (built on first use)."""

    _clip_columns: ClipColumns | None = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_clip_columns", None)  # rebuilt where it is used (each DataLoader worker)
        return state

    def _clip_table(self) -> ClipColumns:
        table = self._clip_columns
        if table is None or table.source is not self.hf_dataset:
            table = self._clip_columns = ClipColumns(self)
        return table

    def _relative(self, absolute: list[int]) -> list[int]:
        if self._absolute_to_relative_idx is None:
            return absolute
        return [self._absolute_to_relative_idx[i] for i in absolute]

    def get_item(self, idx) -> dict:
        """LeRobot's `DatasetReader.get_item(idx)` (relative index `idx`), from memory."""
        table = self._clip_table()
        columns = table.columns
        item = {name: column[idx].clone() for name, column in columns.items()}  # = hf_dataset[idx]
        ep_idx = int(item["episode_index"])
        abs_idx = int(item["index"])

        query_indices = None
        if self.delta_indices is not None:
            start, end = table.episode_from[ep_idx], table.episode_to[ep_idx]
            query_indices, padding = {}, {}
            for key, deltas in self.delta_indices.items():
                query_indices[key] = [max(start, min(end - 1, abs_idx + d)) for d in deltas]
                padding[f"{key}_is_pad"] = torch.BoolTensor([not start <= abs_idx + d < end for d in deltas])
            item = {**item, **padding}
            for key, indices in query_indices.items():
                if key not in self._meta.video_keys:
                    item[key] = columns[key][self._relative(indices)]  # (k, ...)

        if self._meta.video_keys:
            query_timestamps = {}
            for key in self._meta.video_keys:
                if query_indices is not None and key in query_indices:
                    query_timestamps[key] = columns["timestamp"][self._relative(query_indices[key])].tolist()
                else:
                    query_timestamps[key] = [item["timestamp"].item()]
            item = {**self._clip_videos(table, query_timestamps, ep_idx), **item}

        if self._image_transforms is not None:
            for cam in self._meta.camera_keys:
                if cam not in self._meta.depth_keys:
                    item[cam] = self._image_transforms(item[cam])
        item["task"] = table.task_names[int(item["task_index"])]
        return item

    def _clip_videos(self, table: ClipColumns, query_timestamps: dict[str, list[float]], ep_idx: int) -> dict:
        """Each camera's frames at `query_timestamps` (episode time), as LeRobot's `_query_videos` returns them."""
        if frame_cache.active() is None and len(query_timestamps) > 1:
            return self._query_videos(query_timestamps, ep_idx)  # decoded per clip: LeRobot's thread pool
        frames = {}
        for key, stamps in query_timestamps.items():
            offset = table.video_from[key][ep_idx]
            is_depth = key in self._meta.depth_keys
            clip = dataset_reader.decode_video_frames(
                table.video_path[key][ep_idx],
                [offset + t for t in stamps],
                self._tolerance_s,
                self._video_backend,
                return_uint8=self._return_uint8,
                is_depth=is_depth,
            )
            if is_depth:
                clip = metric_depth(clip, self._depth_encoder_configs[key], self._depth_output_unit)
            frames[key] = clip.squeeze(0)
        return frames


def install(dataset) -> bool:
    """Serve `dataset`'s samples with ClipReader when it qualifies (`use_clip_reader`); True when it does."""
    if not use_clip_reader(dataset):
        logging.info("clip reader: this dataset has image or text columns; LeRobot's per-row reader is used")
        return False
    reader = dataset._ensure_reader()
    if type(reader) is DatasetReader:
        reader.__class__ = ClipReader
    return isinstance(reader, ClipReader)
