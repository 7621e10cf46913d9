"""LeRobotDataset v3.0 writing: the feature schema, episode writing, and atomic publication of the output.

Nothing half-written: every dataset is built under a hidden staging sibling of the target
(`<parent>/.<name>.partial/`) and appears at `--root` only through a final `os.rename` once it is complete
(finalized, metadata written). A dataset counts as complete when `meta/info.json` exists; such a target is
never overwritten. A staging folder left by an interrupted run is deleted and rebuilt on the next run.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from dataset_conversion.depth import depth_encoder_config
from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import ACTION_NAMES, DELTA_POSE_NAMES, STATE_NAMES
from lerobot_depth_wm.common.json_default import json_default

RGB_KEY = "observation.images.rgb"
DEPTH_KEY = "observation.images.depth"
STATE_KEY = "observation.state"
ACTION_KEY = "action"
DELTA_POSE_KEY = "delta_pose"
STAMP_KEY = "source_stamp_ns"  # original sensor stamp of the frame (int64 ns); `timestamp` is frame_index / fps
CONVERSION_FILE = "meta/conversion.json"  # source, settings, depth convention, per-episode intrinsics
VIDEO_BACKEND = "pyav"  # torchcodec cannot load without system FFmpeg here; PyAV bundles its own


def features(image_size: int) -> dict:
    """The dataset contract of docs/architecture.md (one schema for every source)."""
    hwc = ["height", "width", "channels"]
    return {
        RGB_KEY: {"dtype": "video", "shape": (image_size, image_size, 3), "names": hwc},
        DEPTH_KEY: {"dtype": "video", "shape": (image_size, image_size, 1), "names": hwc, "info": {"is_depth_map": True}},
        STATE_KEY: {"dtype": "float32", "shape": (7,), "names": STATE_NAMES},
        ACTION_KEY: {"dtype": "float32", "shape": (3,), "names": ACTION_NAMES},
        DELTA_POSE_KEY: {"dtype": "float32", "shape": (6,), "names": DELTA_POSE_NAMES},
        STAMP_KEY: {"dtype": "int64", "shape": (1,), "names": None},
    }


IMAGE_WRITER_LOGGER = "lerobot.datasets.image_writer"
NEARLY_FULL_BYTES = 64 << 10  # a write error with less than this free on the output's filesystem is ENOSPC


class _ImageWriteFailures(logging.Filter):
    """LeRobot's `write_image` logs a failed frame write (e.g. ENOSPC) and carries on, so the episode fails
    later reading the truncated frame back, with the cause gone. This keeps the first such failure, for
    EpisodeWriter to raise at once, and drops the log line (the error is reported once, as ours)."""

    def __init__(self):
        super().__init__()
        self.failures: list[tuple[str, BaseException]] = []

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR and str(record.msg).startswith("Error writing image") and len(record.args or ()) == 2:
            self.failures.append((str(record.args[0]), record.args[1]))
            return False
        return True

    def raise_first(self) -> None:
        if not self.failures:
            return
        path, err = self.failures[0]
        self.failures.clear()
        if isinstance(err, OSError):
            raise OSError(err.errno, err.strerror, path) from err
        raise ConversionError(f"{path}: LeRobot could not write this frame ({err}).") from err


IMAGE_WRITE_FAILURES = _ImageWriteFailures()


@contextlib.contextmanager
def quiet_encoders():
    """Silence SVT-AV1 banners and libav info lines while encoding (x265 is quietened by its params).

    LeRobot's encoder hands libav's logs back to FFmpeg's own terminal callback after each video, so PyAV's
    level alone does not hold from the second video on: FFmpeg's level is lowered too, and restored to its
    default (INFO; FFmpeg has no getter) on exit.
    """
    import av.logging
    import datasets

    bars = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()  # the per-episode "Map" bars of HF datasets
    old_env = os.environ.get("SVT_LOG")
    os.environ["SVT_LOG"] = "1"  # SVT-AV1: errors only
    old_level = av.logging.get_level()
    av.logging.set_level(av.logging.ERROR)
    av.logging.set_libav_level(av.logging.ERROR)  # e.g. "[mp4 @ 0x..] Starting second pass: moving the moov atom"
    lerobot_logger = logging.getLogger("lerobot")
    old_log = lerobot_logger.level
    lerobot_logger.setLevel(max(old_log, logging.WARNING))
    image_logger = logging.getLogger(IMAGE_WRITER_LOGGER)
    image_logger.addFilter(IMAGE_WRITE_FAILURES)
    try:
        yield
    finally:
        image_logger.removeFilter(IMAGE_WRITE_FAILURES)
        if bars:
            datasets.enable_progress_bars()
        av.logging.set_level(old_level)
        av.logging.set_libav_level(av.logging.INFO)
        lerobot_logger.setLevel(old_log)
        if old_env is None:
            os.environ.pop("SVT_LOG", None)
        else:
            os.environ["SVT_LOG"] = old_env


class EpisodeWriter:
    """One LeRobotDataset being written (created lazily on the first episode, so empty shards make no dataset)."""

    def __init__(self, repo_id: str, root: Path, fps: int, image_size: int, robot_type: str | None):
        self.repo_id, self.root, self.fps, self.image_size, self.robot_type = repo_id, Path(root), fps, image_size, robot_type
        self.dataset = None
        self.episodes = 0
        self.frames = 0

    def _open(self):
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        self.dataset = LeRobotDataset.create(
            repo_id=self.repo_id,
            fps=self.fps,
            features=features(self.image_size),
            root=self.root,
            robot_type=self.robot_type,
            use_videos=True,
            depth_encoder=depth_encoder_config(),
            video_backend=VIDEO_BACKEND,
        )

    def add_frame(self, frame: dict) -> None:
        with self._full_disk_as_oserror():
            if self.dataset is None:
                self._open()
            self.dataset.add_frame(frame)
            IMAGE_WRITE_FAILURES.raise_first()  # a frame LeRobot failed to write (full disk): stop here

    def save_episode(self) -> None:
        with self._full_disk_as_oserror():
            self.dataset.save_episode(parallel_encoding=False)  # parallelism comes from episode workers
        self.episodes += 1
        self.frames = self.dataset.meta.total_frames

    @contextlib.contextmanager
    def _full_disk_as_oserror(self):
        """PIL's TIFF writer can leave a short depth frame on a full disk without raising, and LeRobot then
        fails reading it back ("image file is truncated"), the cause gone: a library error while the
        filesystem is (nearly) full is raised as the ENOSPC it is, before the staging folder is removed."""
        try:
            yield
        except ConversionError:
            raise
        except Exception as err:
            from lerobot_depth_wm.common.safe_write import disk_full_cause, free_bytes, human_bytes

            free = free_bytes(self.root)
            if disk_full_cause(err) is None and free < NEARLY_FULL_BYTES:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC),
                              f"{self.root} ({human_bytes(free)} free when {type(err).__name__}: {err})") from err
            raise

    def discard_episode(self) -> None:
        """Drop the frames buffered for an episode that failed half-way (--on-error skip-episode)."""
        if self.dataset is not None:
            self.dataset.clear_episode_buffer()

    def finalize(self) -> bool:
        """Finish the files; returns False when no episode was saved (a dataset opened for an episode that
        then failed holds no episode and must not be published)."""
        if self.dataset is None:
            return False
        self.dataset.finalize()
        return self.episodes > 0

    def abandon(self) -> None:
        """After a failure: whether or not finalize() got through, LeRobot's finalize-on-garbage-collection
        (DatasetWriter / metadata `__del__`) must write nothing later, into a staging folder already removed."""
        ds = self.dataset
        if ds is None:
            return
        for part, flag in ((ds, "_is_finalized"), (getattr(ds, "writer", None), "_finalized"),
                           (getattr(ds, "meta", None), "_finalized")):
            if part is not None:
                setattr(part, flag, True)
        with contextlib.suppress(Exception):
            ds.meta._metadata_buffer.clear()


@contextlib.contextmanager
def closing_on_error(writers):
    """On any exception (Ctrl-C included) finish the writers' files now, inside the staging folder, so that
    LeRobot's finalize-on-garbage-collection cannot write into the folder after it has been removed."""
    try:
        yield
    except BaseException:
        for w in writers:
            with contextlib.suppress(Exception):
                w.finalize()
            w.abandon()
        raise


# ----------------------------------------------------------------------------------------------- atomic output
def is_complete(root: Path) -> bool:
    return (Path(root) / "meta" / "info.json").is_file()


def staging_dir(root: Path) -> Path:
    root = Path(root).absolute()
    return root.parent / f".{root.name}.partial"


def check_target(root: Path, what: str = "--root") -> None:
    """Refuse to overwrite, and fail now rather than after the work: a complete dataset, a file or any
    non-empty folder at the target is an error, and so is a target whose folder cannot be written."""
    root = Path(root)
    if is_complete(root):
        raise ConversionError(
            f"{root}: a complete dataset already exists ({what}). Choose another {what} or delete it to convert again."
        )
    if root.exists() and not root.is_dir():
        raise ConversionError(f"{root}: is a file, not a folder ({what}). Choose a new folder; nothing was written.")
    if root.exists() and any(root.iterdir()):
        raise ConversionError(f"{root}: exists and is not empty ({what}). Choose a new folder; nothing was written.")
    check_writable(root, what)


def check_writable(root: Path, what: str) -> None:
    """The staging folder and `root` are created next to it, in its first existing ancestor: try that."""
    root = Path(root).absolute()
    existing = next(p for p in root.parents if p.exists())
    if not existing.is_dir():
        raise ConversionError(f"{existing}: is a file, so {what} {root} cannot be created. Choose another folder.")
    try:
        probe = tempfile.mkdtemp(dir=existing, prefix=".depth-wm-write-test-")
        os.rmdir(probe)
    except OSError as err:
        raise ConversionError(
            f"{existing}: cannot write there ({err.strerror}), so {what} {root} cannot be created. Choose a "
            "writable folder; nothing was converted."
        ) from None


def start_staging(root: Path) -> Path:
    """A fresh staging folder next to the target (a leftover from an interrupted run is removed)."""
    stage = staging_dir(root)
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    return stage


def total_episodes(root: Path) -> int:
    return int(json.loads((Path(root) / "meta" / "info.json").read_text()).get("total_episodes", 0))


def remove_empty_dirs(root: Path) -> None:
    """Drop folders LeRobot left empty (e.g. `images/`, the frame buffer of the video encoder)."""
    for folder in sorted((p for p in Path(root).rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()


def publish(built: Path, root: Path) -> None:
    """Move a complete dataset into place in one rename (same filesystem: the staging folder is a sibling).

    The one gate every dataset passes: an empty dataset (no episode) is never published.
    """
    root = Path(root)
    if not is_complete(built) or total_episodes(built) == 0:
        raise ConversionError(f"{root}: no episode was converted, so no dataset is written there (nothing was published).")
    remove_empty_dirs(built)
    if root.is_dir() and not any(root.iterdir()):
        root.rmdir()
    root.parent.mkdir(parents=True, exist_ok=True)
    os.rename(built, root)


def write_conversion_metadata(root: Path, record: dict) -> None:
    path = Path(root) / CONVERSION_FILE
    path.write_text(json.dumps(record, indent=1, default=json_default))


def merge_shards(shards: list[Path], repo_id: str, out: Path) -> None:
    """Concatenate shard datasets (in order) into one dataset at `out` with LeRobot's aggregate_datasets."""
    if len(shards) == 1:
        os.rename(shards[0], out)
        return
    from lerobot.datasets.aggregate import aggregate_datasets

    with quiet_encoders():
        aggregate_datasets(
            repo_ids=[f"{repo_id}_shard{i}" for i in range(len(shards))],
            aggr_repo_id=repo_id,
            roots=list(shards),
            aggr_root=out,
        )
    for s in shards:
        shutil.rmtree(s, ignore_errors=True)
