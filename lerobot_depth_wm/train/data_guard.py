"""Data that changes under a `lerobot-train` run of depth_lewm: one line naming the file and the episode.

The pre-flight (streaming.py) checks every file before the first step; a video removed or damaged later
surfaces in LeRobot's `__getitem__` as a decoder error many frames deep (av.error.FileNotFoundError,
FrameTimestampError, ...), in a DataLoader worker or in the main process. `install()` wraps LeRobot's
`make_train_eval_datasets` so that, for depth_lewm runs, the map-style datasets it returns are
GuardedLeRobotDataset: the same object, whose read errors become DataChangedError. A class rather than a
patched function, so DataLoader workers started with "spawn" (lerobot-train's default) unpickle it with
this behaviour. Parquet files are not read during training: LeRobot copies them into memory-mapped Arrow
files when the dataset is made, so a parquet file changed later does not reach the run.
"""

from __future__ import annotations

import functools
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_depth_wm.common.errors import DepthWMError
from lerobot_depth_wm.common.pretrained_files import resume_command

WORKER_PREFIX = "Caught DataChangedError"


class DataChangedError(DepthWMError):
    """A dataset file was removed or damaged while the run trained on it.

    torch's DataLoader re-raises a worker's exception as `DataChangedError("Caught DataChangedError in
    DataLoader worker process N.\\nOriginal Traceback ...")`; the message is then the original one line.
    """

    def __init__(self, message: str):
        if message.startswith(WORKER_PREFIX) and f"{__name__}.DataChangedError: " in message:
            message = message.rsplit(f"{__name__}.DataChangedError: ", 1)[1].strip()
        super().__init__(message)


def _episode(dataset: LeRobotDataset, idx: int) -> int | None:
    try:
        return int(dataset.hf_dataset[int(idx)]["episode_index"])
    except Exception:  # noqa: BLE001 - only for the message; the original error is what matters
        return None


def changed_file(dataset: LeRobotDataset, episode: int | None, err: BaseException) -> tuple[Path | str, str] | None:
    """(file, what happened to it) when `err` comes from a dataset file that changed under the run."""
    videos = []
    if episode is not None:
        for key in dataset.meta.video_keys:
            try:
                videos.append(Path(dataset.root) / dataset.meta.get_video_file_path(episode, key))
            except Exception:  # noqa: BLE001 - an episode the metadata does not know: no file to name
                continue
    for video in videos:
        if not video.exists():
            return video, "was removed while the run trained on it"
    named = getattr(err, "filename", None)  # PyAV also puts a function's name there ("avcodec_send_packet()")
    named = Path(named) if isinstance(named, str) and Path(named).is_relative_to(Path(dataset.root)) else None
    if named is not None and not named.exists():
        return named, "was removed while the run trained on it"
    from lerobot.datasets.video_utils import FrameTimestampError

    decoding = type(err).__module__.startswith("av") or isinstance(err, (FrameTimestampError, OSError))
    if decoding:  # the file PyAV names, else the one LeRobot's message names, else those the manifest disowns
        candidates = [named] if named else [v for v in videos if str(v) in str(err)] or _changed(dataset, videos)
        if candidates:
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            return (" or ".join(map(str, candidates)),
                    f"no longer decodes ({reason}); it was changed or damaged after the pre-flight")
    return None


def _changed(dataset: LeRobotDataset, videos: list[Path]) -> list[Path]:
    """Those of `videos` whose content is no longer what the dataset's manifest says (all of them when the
    dataset has no manifest: any may be the one)."""
    from dataset_conversion.integrity import load_manifest, sha256_file

    try:
        manifest = load_manifest(dataset.root)
    except DepthWMError:
        manifest = None
    if manifest is None:
        return videos
    root = Path(dataset.root)
    return [v for v in videos if sha256_file(v) != manifest.get(str(v.relative_to(root)), {}).get("sha256")]


class GuardedLeRobotDataset(LeRobotDataset):
    """LeRobotDataset whose read errors from a file that changed under the run are DataChangedError."""

    depth_wm_label: str = "--dataset.root"
    depth_wm_output_dir: str | None = None

    def __getitem__(self, idx):
        try:
            return super().__getitem__(idx)
        except Exception as err:
            if isinstance(idx, slice):
                raise
            episode = _episode(self, idx)
            found = changed_file(self, episode, err)
            if found is None:
                raise
            raise DataChangedError(self._message(*found, episode)) from None

    def _message(self, path: Path | str, happened: str, episode: int | None) -> str:
        out = Path(self.depth_wm_output_dir) if self.depth_wm_output_dir else None
        where = f" (episode {episode})" if episode is not None else ""
        then = (f"then resume from the last checkpoint, which is intact: {resume_command(out)}"
                if out is not None and (out / "checkpoints" / "last").exists() else
                "then start the run again (no checkpoint was complete yet)")
        return (f"{self.depth_wm_label}: {path}{where} {happened}. Restore it or re-convert the dataset "
                f"(`depth-wm verify {self.root}` lists every problem), {then}.")


def guard(dataset, cfg):
    """`dataset` as a GuardedLeRobotDataset (in place) when it is LeRobot's map-style dataset."""
    if type(dataset) is LeRobotDataset:
        dataset.__class__ = GuardedLeRobotDataset
        dataset.depth_wm_label = f"--dataset.repo_id={cfg.dataset.repo_id}"
        dataset.depth_wm_output_dir = str(Path(cfg.output_dir).absolute()) if cfg.output_dir else None
    return dataset


def _guarded(make_train_eval_datasets):
    @functools.wraps(make_train_eval_datasets)
    def wrapper(cfg, *args, **kwargs):
        datasets = make_train_eval_datasets(cfg, *args, **kwargs)
        if getattr(cfg.policy, "type", None) != "depth_lewm":
            return datasets
        return tuple(guard(d, cfg) for d in datasets)

    wrapper.depth_lewm_data_guard = True
    return wrapper


def install() -> None:
    """Route lerobot-train's `make_train_eval_datasets` through `guard` (idempotent)."""
    import sys

    from lerobot.datasets import factory

    original = factory.make_train_eval_datasets
    if getattr(original, "depth_lewm_data_guard", False):
        return
    factory.make_train_eval_datasets = _guarded(original)
    for module in (sys.modules.get("lerobot.scripts.lerobot_train"), sys.modules.get("__main__")):
        if module is not None and getattr(module, "make_train_eval_datasets", None) is original:
            module.make_train_eval_datasets = factory.make_train_eval_datasets
