"""`lerobot-train --dataset.streaming=true` for depth_lewm: checks before training, and PyAV decoding.

LeRobot 0.6.1's StreamingLeRobotDataset (datasets/streaming_dataset.py, built by datasets/factory.py) has
four properties that decide whether a depth_lewm run streams correctly:
- the factory passes `max_num_shards=num_workers`, so `--num_workers=0` splits the stream into 0 shards and
  the first batch is empty (accelerate: "Batch does not contain any data");
- RGB video is always decoded with torchcodec, whatever `--dataset.video_backend` says, and torchcodec needs
  system FFmpeg libraries; depth goes through PyAV, but by path, which PyAV cannot open for `hf://` files;
- video is sought at the dataset-global time `index / fps`, right only while every episode of a camera
  starts in its video file at that time (one file per camera; huggingface/lerobot#4524, fixes open in
  #4528 / #4702 / #4316);
- future video offsets are clamped to one frame PAST the episode (the next episode's first frame, not
  marked as padding). depth_lewm asks for past offsets only (its clips end at the sampled frame), so this
  never applies to it.
`check_streaming` turns the first and third (and two flags streaming ignores) into one-line errors
before any data is read; `PyAVStreamingDataset` is the streaming reader with `--dataset.video_backend=pyav`
honoured: every video file is opened through fsspec (huggingface_hub's HfFileSystem for `hf://`, so the
Hub endpoint, token and revision are huggingface_hub's) and decoded with PyAV. `install()` puts both in
front of LeRobot's `make_dataset` for depth_lewm runs only; other policies get LeRobot's behaviour.
"""

from __future__ import annotations

import functools

import av
import fsspec
import torch
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.streaming_dataset import StreamingLeRobotDataset
from torch import Tensor

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.train import clip_reader
from dataset_conversion.integrity import check_training_data

DEPTH_UNIT_WHEN_STREAMING = "mm"  # LeRobot 0.6.1's factory does not pass depth_output_unit when streaming
TIMESTAMP_TOLERANCE_S = 1e-4


def check_streaming(cfg, meta) -> None:
    """Raise ConfigError if this streaming run of depth_lewm would read nothing or the wrong frames.

    Args:
        cfg: lerobot-train's TrainPipelineConfig (`cfg.dataset.streaming` is true).
        meta: The dataset's LeRobotDatasetMetadata.
    """
    policy, data = cfg.policy, cfg.dataset
    if cfg.num_workers < 1:
        raise ConfigError(
            f"--dataset.streaming=true needs --num_workers >= 1 (got --num_workers={cfg.num_workers}): LeRobot "
            "splits the stream into min(num_workers, parquet files) shards, so 0 workers read nothing. "
            "Pass --num_workers=1 (or more)."
        )
    if data.episodes is not None:
        raise ConfigError(
            f"--dataset.episodes={data.episodes} is ignored by LeRobot's streaming reader (it streams every "
            "episode). Drop --dataset.episodes, or train without --dataset.streaming."
        )
    if policy.needs_depth and (data.depth_output_unit != DEPTH_UNIT_WHEN_STREAMING or policy.depth_unit != "mm"):
        raise ConfigError(
            "When streaming, LeRobot hands depth maps in millimetres whatever --dataset.depth_output_unit says; "
            f"got --dataset.depth_output_unit={data.depth_output_unit} and --policy.depth_unit={policy.depth_unit}. "
            "Leave both at mm."
        )
    if data.video_backend != "pyav":
        raise ConfigError(
            f"--dataset.video_backend={data.video_backend} with --dataset.streaming=true: depth_lewm streams video "
            "with PyAV (its wheel bundles FFmpeg). Pass --dataset.video_backend=pyav."
        )
    for key in meta.video_keys:
        for ep in range(meta.total_episodes):
            episode = meta.episodes[ep]
            global_start = episode["dataset_from_index"] / meta.fps
            file_start = episode[f"videos/{key}/from_timestamp"]
            if abs(file_start - global_start) > TIMESTAMP_TOLERANCE_S:
                raise ConfigError(
                    f"`{key}` of this dataset is split into several video files (episode {ep} starts at "
                    f"{file_start:.3f} s of its file, not at the dataset time {global_start:.3f} s), and LeRobot "
                    "0.6.1's streaming reader seeks at dataset time, which would return frames of other episodes. "
                    "Train without --dataset.streaming, or convert the dataset with one video file per camera."
                )


def _decode(video_path: str, timestamps: list[float], tolerance_s: float, is_depth: bool) -> Tensor:
    """Frames closest to `timestamps` (s), each within `tolerance_s`: (n, 3, H, W) uint8 RGB or (n, 1, H, W)
    uint12 depth (what LeRobot's PyAV decoder returns), read through fsspec so `hf://` files stream."""
    from lerobot.datasets.video_utils import FrameTimestampError

    first, last = min(timestamps), max(timestamps)
    frames, stamps = [], []
    with fsspec.open(video_path, "rb") as fh, av.open(fh) as container:
        stream = container.streams.video[0]
        container.seek(round(first / stream.time_base) - 1, backward=True, any_frame=False, stream=stream)
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            t = float(frame.pts * stream.time_base)
            if is_depth:
                frames.append(torch.from_numpy(frame.to_ndarray(format="gray12le")).unsqueeze(0))  # (1, H, W)
            else:
                frames.append(torch.from_numpy(frame.to_ndarray(format="rgb24")).permute(2, 0, 1))  # (3, H, W)
            stamps.append(t)
            if t >= last:
                break
    if not frames:
        raise FrameTimestampError(f"No frames could be decoded from {video_path} in [{first}, {last}] s.")
    distance, nearest = torch.cdist(torch.tensor(timestamps)[:, None], torch.tensor(stamps)[:, None], p=1).min(1)
    if not (distance < tolerance_s).all():
        raise FrameTimestampError(
            f"{video_path}: no frame within {tolerance_s} s of {torch.tensor(timestamps)[distance >= tolerance_s].tolist()} "
            f"(decoded {stamps[0]:.3f}..{stamps[-1]:.3f} s)."
        )
    return torch.stack([frames[i].contiguous() for i in nearest])


class PyAVStreamingDataset(StreamingLeRobotDataset):
    """StreamingLeRobotDataset that decodes RGB and depth video with PyAV through fsspec.

    A class rather than a patched function, so DataLoader workers started with "spawn" (lerobot-train's
    default) unpickle it with this behaviour.
    """

    def _query_videos(self, query_timestamps: dict[str, list[float]], ep_idx: int) -> dict[str, Tensor]:
        root = self.meta.url_root if self.streaming and not self.streaming_from_local else self.root
        item = {}
        for key, query_ts in query_timestamps.items():
            video_path = f"{root}/{self.meta.get_video_file_path(ep_idx, key)}"
            if key in self.meta.depth_keys:
                frames = clip_reader.metric_depth(_decode(video_path, query_ts, self.tolerance_s, is_depth=True),
                                                  self._depth_encoder_configs[key], self._depth_output_unit)
            else:
                frames = _decode(video_path, query_ts, self.tolerance_s, is_depth=False)  # (n, 3, H, W) uint8
                frames = frames if self._return_uint8 else frames.float() / 255
            item[key] = frames.squeeze(0) if len(query_ts) == 1 else frames
        return item


def _start_run(cfg) -> None:
    """A depth_lewm run's own logging and data path: curves.jsonl in its output_dir, the decoded-frame cache."""
    from lerobot_depth_wm.train import curves, frame_cache

    if cfg.output_dir is not None:
        curves.start(cfg.output_dir)
    if not cfg.dataset.streaming:
        frame_cache.install(cfg.policy.frame_cache_mb)


def _preflight(make_dataset):
    """Wrap LeRobot's `make_dataset`: every depth_lewm run starts its curves log and frame cache (`_start_run`);
    streaming runs are checked, then built as PyAVStreamingDataset."""

    @functools.wraps(make_dataset)
    def wrapper(cfg):
        if getattr(cfg.policy, "type", None) != "depth_lewm":
            return make_dataset(cfg)
        check_training_data(cfg)  # the dataset's files against its manifest, before any step (integrity.py)
        _start_run(cfg)
        if not cfg.dataset.streaming:
            dataset = make_dataset(cfg)
            clip_reader.install(dataset)  # the same samples as LeRobot's reader, ~8x cheaper per sample
            return dataset
        from lerobot.datasets import factory

        meta = LeRobotDatasetMetadata(
            cfg.dataset.repo_id, root=cfg.dataset.root, revision=cfg.dataset.revision, repo_type=cfg.dataset.repo_type
        )
        check_streaming(cfg, meta)
        factory.StreamingLeRobotDataset = PyAVStreamingDataset
        try:
            return make_dataset(cfg)
        finally:
            factory.StreamingLeRobotDataset = StreamingLeRobotDataset

    wrapper.depth_lewm_preflight = True
    return wrapper


def install() -> None:
    """Route lerobot-train's dataset creation through `_preflight` (idempotent)."""
    from lerobot.datasets import factory

    if not getattr(factory.make_dataset, "depth_lewm_preflight", False):
        factory.make_dataset = _preflight(factory.make_dataset)
