"""Reader -> writer: resample each source episode to the dataset fps, derive state/action/delta_pose, write.

Per source episode (RawEpisode, RGB is the master clock):
1. drop frames outside the odometry time range (poses would be extrapolated);
2. resample to a uniform grid t_k = t_0 + k / fps: each slot takes the nearest frame within half a period;
   a slot with none is a gap, and the episode is split there (so `timestamp = frame_index / fps` holds and
   the original stamp is kept in `source_stamp_ns`);
3. poses interpolated at the frames' own stamps (linear position, slerp orientation);
4. `action` (poses or zero-order-held commands) and `delta_pose` for t -> t+1; the last frame of each
   segment has no t+1 and is dropped;
5. RGB and depth cropped to a centred square and resized (INTER_AREA / nearest neighbour).
Episodes are converted in parallel worker processes, each writing a shard dataset; shards are merged in
order with LeRobot's aggregate_datasets and the result is published atomically (writer.py).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import importlib
import math
import multiprocessing
import os
import queue as queue_mod
import shutil
import signal
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dataset_conversion import depth as depth_io
from dataset_conversion import writer as W
from dataset_conversion.errors import ConversionError
from dataset_conversion.poses import body_motion, compose, hold_commands, interpolate_poses, planar_actions, relative_to_first
from dataset_conversion.sources.base import EpisodeSpec, RawEpisode, ReaderOptions
from lerobot_depth_wm.common.errors import ConfigError
from dataset_conversion.integrity import write_manifest
from lerobot_depth_wm.common.safe_write import tree_bytes, writing

SOURCES = {
    "tartanground": "dataset_conversion.sources.tartanground",
    "robolog": "dataset_conversion.sources.robolog",
    "rosbag": "dataset_conversion.sources.rosbag",
}
ON_ERROR = ("fail", "skip-episode")
ACTION_FROM = ("poses", "commands")
FRAMES_PER_WORKER = 1000  # default parallelism: one worker per this many source frames (up to the core count)
MIN_IMAGE_SIZE = 32  # smaller frames crash the encoders here (SIGFPE in the 12-bit HEVC path at 16 px)
# The free-space check before a conversion: at least this fraction of the input's size, and this floor.
OUTPUT_FRACTION_OF_INPUT = 0.05
WORKER_STOP_S = 5  # seconds a terminated worker gets to exit before SIGKILL
MIN_OUTPUT_BYTES = 256 << 10  # meta/ alone is ~100 KiB


@dataclass(frozen=True)
class ConvertSettings:
    """Everything a worker needs besides the episode specs (picklable)."""

    source: str
    repo_id: str
    image_size: int
    fps: int
    on_error: str
    action_from: str
    cmd_timeout_s: float
    reader: ReaderOptions


@dataclass
class ConversionSummary:
    """What a conversion produced. `dropped` counts source frames not in the dataset, by reason."""

    root: str
    repo_id: str
    episodes: int = 0
    frames: int = 0
    val_root: str | None = None
    val_repo_id: str | None = None
    val_episodes: int = 0
    val_frames: int = 0
    source_episodes: int = 0
    dropped: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)  # [(episode name, reason)]
    seconds: float = 0.0

    def __str__(self) -> str:
        lines = [f"Wrote {self.episodes} episodes, {self.frames} frames -> {self.root} ({self.repo_id})"]
        if self.val_root:
            lines.append(f"Validation: {self.val_episodes} episodes, {self.val_frames} frames -> {self.val_root}")
        lines.append(f"From {self.source_episodes} source episodes in {self.seconds:.1f} s "
                     f"({(self.frames + self.val_frames) / max(self.seconds, 1e-9):.1f} frames/s)")
        for reason, n in sorted(self.dropped.items()):
            lines.append(f"  dropped {n} frames: {reason}")
        for name, reason in self.skipped:
            lines.append(f"  skipped episode {name}: {reason}")
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- one episode
def resample(stamps_ns: np.ndarray, fps: int) -> list[np.ndarray]:
    """Source stamps -> list of segments, each an array of source indices on a uniform 1/fps grid."""
    period = 1e9 / fps
    segments, current = [], []
    start = int(stamps_ns[0])
    k = 0
    last = int(stamps_ns[-1])
    while start + k * period <= last + period / 2:
        t = start + k * period
        j = int(np.clip(np.searchsorted(stamps_ns, t), 1, len(stamps_ns) - 1)) if len(stamps_ns) > 1 else 0
        if len(stamps_ns) > 1 and abs(stamps_ns[j - 1] - t) <= abs(stamps_ns[j] - t):
            j -= 1
        if abs(stamps_ns[j] - t) <= period / 2 and (not current or j != current[-1]):
            current.append(j)
            k += 1
            continue
        # Gap: close the segment and restart the grid at the next frame after t.
        if current:
            segments.append(np.array(current))
            current = []
        nxt = np.searchsorted(stamps_ns, t + period / 2, side="right")
        if nxt >= len(stamps_ns):
            break
        start, k = int(stamps_ns[nxt]), 0
    if current:
        segments.append(np.array(current))
    return segments


def episode_segments(raw: RawEpisode, settings: ConvertSettings) -> tuple[list[dict], Counter]:
    """Plan the dataset episodes of one source episode: per segment, frame indices and per-frame targets."""
    dropped = Counter(raw.dropped)
    stamps = raw.stamps_ns
    if len(stamps) < 2:
        raise ConversionError(
            f"{raw.source_path}: the episode has {len(stamps)} frame; at least 2 are needed (the action is t -> t+1)."
        )
    _, inside = interpolate_poses(raw.odom_ns, raw.odom_poses, stamps, f"{raw.source_path} odometry")
    if (~inside).any():
        dropped["outside the odometry time range"] += int((~inside).sum())
    usable = np.flatnonzero(inside)
    if len(usable) < 2:
        raise ConversionError(
            f"{raw.source_path}: fewer than 2 frames lie inside the odometry time range "
            f"({len(stamps)} frames, {len(usable)} usable). Check that frame and odometry stamps share a clock."
        )
    source_period = np.median(np.diff(stamps[usable])) / 1e9
    if 1.0 / source_period < settings.fps * 0.95:
        raise ConversionError(
            f"{raw.source_path}: --fps {settings.fps} is higher than the source frame rate "
            f"({1 / source_period:.2f} Hz); --fps can only subsample. Use --fps {int(1 / source_period)} or lower."
        )
    plans = []
    segments = resample(stamps[usable], settings.fps)
    on_grid = sum(len(seg) for seg in segments)
    if len(usable) > on_grid:
        dropped["not on the fps grid (subsampled or duplicate stamps)"] += len(usable) - on_grid
    for seg in segments:
        idx = usable[seg]
        if len(idx) < 2:
            dropped["segment shorter than 2 frames after splitting at a gap"] += len(idx)
            continue
        seg_ns = stamps[idx]
        body, _ = interpolate_poses(raw.odom_ns, raw.odom_poses, seg_ns, raw.source_path)
        camera = compose(body, raw.T_body_camera) if raw.T_body_camera is not None else body
        dt = np.diff(seg_ns) / 1e9  # (n-1,) actual stamp differences (seconds)
        if settings.action_from == "commands":
            if raw.cmd_ns is None:
                raise ConversionError(
                    f"{raw.source_path}: --action-from commands but the source has no commands "
                    "(robolog commands.csv / --cmd-topic). Use --action-from poses."
                )
            action = hold_commands(raw.cmd_ns, raw.cmds, seg_ns[:-1], settings.cmd_timeout_s)
        else:
            action = planar_actions(body, dt)
        plans.append({
            "indices": idx[:-1],
            "stamps": seg_ns[:-1],
            "state": relative_to_first(body)[:-1],
            "action": action,
            "delta_pose": body_motion(camera),
        })
        dropped["last frame of a segment (no t+1 for the action)"] += 1
    return plans, dropped


def write_segment(writer: W.EpisodeWriter, raw: RawEpisode, plan: dict, settings: ConvertSettings) -> None:
    size = settings.image_size
    for n, i in enumerate(plan["indices"]):
        rgb = raw.read_rgb(int(i))
        depth = raw.read_depth(int(i))
        if depth.shape[:2] != rgb.shape[:2]:
            raise ConversionError(
                f"{raw.source_path} frame {i} ({raw.frame_names[i]}): depth {depth.shape[1]}x{depth.shape[0]} does "
                f"not match RGB {rgb.shape[1]}x{rgb.shape[0]}."
            )
        writer.add_frame({
            W.RGB_KEY: depth_io.crop_resize_rgb(rgb, size),
            W.DEPTH_KEY: depth_io.crop_resize_depth(depth, size)[..., None],
            W.STATE_KEY: plan["state"][n],
            W.ACTION_KEY: plan["action"][n],
            W.DELTA_POSE_KEY: plan["delta_pose"][n],
            W.STAMP_KEY: np.array([plan["stamps"][n]], dtype=np.int64),
            "task": raw.task,
        })
    writer.save_episode()


def _episode_record(raw: RawEpisode, plan: dict, segment: int, settings: ConvertSettings, split: str) -> dict:
    k = raw.intrinsics
    return {
        "name": raw.name if segment == 0 else f"{raw.name}#{segment}",
        "source_path": raw.source_path,
        "split": split,
        "segment": segment,
        "frames": len(plan["indices"]),
        "first_stamp_ns": int(plan["stamps"][0]),
        "last_stamp_ns": int(plan["stamps"][-1]),
        "task": raw.task,
        "intrinsics": depth_io.resized_intrinsics(k.fx, k.fy, k.cx, k.cy, k.width, k.height, settings.image_size),
        "source_intrinsics": asdict(k),
        "depth_source": raw.depth_source,
        "T_body_camera": None if raw.T_body_camera is None else [float(v) for v in raw.T_body_camera],
    }


# ----------------------------------------------------------------------------------------------- one shard
_PROGRESS = None  # a multiprocessing queue inherited by worker processes


def _init_worker(progress_queue) -> None:
    global _PROGRESS
    _PROGRESS = progress_queue


def _start_worker(progress_queue) -> None:
    """Initializer of the worker processes."""
    import threading

    _init_worker(progress_queue)
    _die_with_parent()
    # tqdm's default lock is a multiprocessing RLock (a named semaphore): a worker stopped by a signal could not
    # release it and multiprocessing's resource tracker would warn about it. The workers draw no bars.
    tqdm.set_lock(threading.RLock())


def _die_with_parent() -> None:
    """Linux: SIGKILL this worker when the converting process dies (kill -9 included), so that no orphan
    keeps writing into a staging folder that the next run rebuilds."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the call
        os._exit(1)


def _report(n: int) -> None:
    if _PROGRESS is not None:
        _PROGRESS.put(n)


def convert_shard(specs: list[tuple[EpisodeSpec, str]], shard_root: Path, settings: ConvertSettings) -> dict:
    """Convert `(spec, split)` pairs into `shard_root/{train,val}`; returns records, dropped counts, skips."""
    reader = importlib.import_module(SOURCES[settings.source])
    writers = {split: W.EpisodeWriter(settings.repo_id, shard_root / split, settings.fps, settings.image_size,
                                      f"depth_wm_{settings.source}") for split in ("train", "val")}
    records = {"train": [], "val": []}
    dropped, skipped = Counter(), []
    with W.quiet_encoders(), W.closing_on_error(writers.values()):
        for spec, split in specs:
            raw = None
            try:
                raw = reader.open_episode(spec, settings.reader)
                plans, ep_dropped = episode_segments(raw, settings)
                if not plans:
                    raise ConversionError(f"{spec.path}: no segment of at least 2 frames ({dict(ep_dropped)}).")
                for s, plan in enumerate(plans):
                    write_segment(writers[split], raw, plan, settings)
                    records[split].append(_episode_record(raw, plan, s, settings, split))
                dropped.update(ep_dropped)
                _report(spec.frames_hint)
            except ConversionError as err:
                writers[split].discard_episode()
                if settings.on_error == "fail":
                    raise ConversionError(f"Episode {spec.name!r}: {err}") from None
                skipped.append((spec.name, str(err)))
                _report(spec.frames_hint)
            finally:
                if raw is not None:
                    raw.close()
        written = {split: w.finalize() for split, w in writers.items()}
    return {"records": records, "written": written, "dropped": dropped, "skipped": skipped}


# ----------------------------------------------------------------------------------------------- top level
def _val_indices(n: int, val: float) -> set[int]:
    """Episode indices held out: N episodes (val >= 1) or a fraction (0 < val < 1), spread evenly, never all."""
    if val <= 0:
        return set()
    k = max(int(val) if val >= 1 else int(round(val * n)), 1)  # val checked in check_arguments
    if k >= n:
        raise ConversionError(
            f"--val-episodes {val} would hold out {k} of {n} source episodes, leaving none for training. "
            "Use fewer validation episodes."
        )
    return {int(i) for i in np.linspace(0, n - 1, k + 2)[1:-1].round()} if k < n - 1 else set(range(1, n))


def check_arguments(repo_id: str, *, image_size: int, fps: int | None, val_episodes: float, on_error: str,
                    workers: int | None, action_from: str, cmd_timeout_s: float) -> None:
    """Every argument, before any file is read or written (the repo ids with the Hub's own rules, with or
    without --push-to-hub, so a later push cannot fail on the name)."""
    from lerobot_depth_wm.hub.access import check_repo_id

    if on_error not in ON_ERROR:
        raise ConversionError(f"--on-error {on_error!r}: use one of {ON_ERROR}.")
    if action_from not in ACTION_FROM:
        raise ConversionError(f"--action-from {action_from!r}: use one of {ACTION_FROM}.")
    if image_size < MIN_IMAGE_SIZE or image_size % 2:
        raise ConversionError(f"--image-size {image_size}: must be even (video chroma) and at least {MIN_IMAGE_SIZE}.")
    if fps is not None and fps <= 0:
        raise ConversionError(f"--fps {fps}: must be a positive number of frames per second.")
    if not math.isfinite(val_episodes) or val_episodes < 0:
        raise ConversionError(
            f"--val-episodes {val_episodes}: give a number of episodes (>= 1), a fraction (0 < f < 1) or 0 for none."
        )
    if val_episodes >= 1 and val_episodes != int(val_episodes):
        raise ConversionError(f"--val-episodes {val_episodes}: give a whole number of episodes or a fraction below 1.")
    if workers is not None and workers < 1:
        raise ConversionError(f"--workers {workers}: must be at least 1.")
    if not (math.isfinite(cmd_timeout_s) and cmd_timeout_s > 0):
        raise ConversionError(f"--cmd-timeout {cmd_timeout_s}: must be a positive number of seconds.")
    try:
        check_repo_id(repo_id)
        if val_episodes:
            check_repo_id(repo_id + "_val")
    except ConfigError as err:
        raise ConversionError(f"--repo-id: {err}") from None


def estimated_output_bytes(input_path: Path) -> int:
    """A low estimate of what converting `input_path` writes (checked as free space before any work).

    The output is smaller than the input for real logs (full-resolution PNG frames become small videos) and
    larger for the tiny built-in scenes, so only a small fraction of the input counts, with a floor: the
    check catches a nearly full disk before any work, a full disk later is caught where it happens."""
    return max(int(tree_bytes(input_path) * OUTPUT_FRACTION_OF_INPUT), MIN_OUTPUT_BYTES)


def _resolve_fps(specs: list[EpisodeSpec], fps: int | None) -> int:
    rates = [s.rate_hz for s in specs if s.rate_hz]
    if fps is not None:
        return int(fps)
    if not rates:
        problems = [s.rate_problem for s in specs if s.rate_problem]
        if problems:  # the real cause first (e.g. unsorted stamps), then what it prevents
            more = f" ({len(problems) - 1} more episodes alike)" if len(problems) > 1 else ""
            raise ConversionError(f"{problems[0]}{more} The source frame rate cannot be inferred until this is fixed.")
        raise ConversionError("Cannot infer the source frame rate (fewer than 2 frames per episode); pass --fps.")
    return max(1, int(round(float(np.median(rates)))))


def convert(
    source: str,
    input_path: str | Path | None,
    repo_id: str,
    root: str | Path,
    *,
    image_size: int = 224,
    fps: int | None = None,
    val_episodes: float = 0,
    on_error: str = "fail",
    workers: int | None = None,
    action_from: str = "poses",
    cmd_timeout_s: float = 0.5,
    reader_options: ReaderOptions | None = None,
    push_to_hub: bool = False,
    private: bool = False,
    progress: bool = True,
    synthetic: dict | None = None,
) -> ConversionSummary:
    """Convert a source log folder/bag into a LeRobotDataset v3.0 at `root` (and `<root>_val` if requested).

    Args:
        source: "tartanground", "robolog", "rosbag" or "synthetic".
        input_path: the source path (for "synthetic": the folder raw logs are rendered into; None ->
            `<root>_raw`).
        image_size: output side in pixels (square, centred crop).
        fps: dataset fps; None keeps the source rate. Only subsampling is allowed.
        val_episodes: N source episodes (>= 1) or a fraction (< 1) written to `<root>_val` (`<repo_id>_val`).
        on_error: "fail" stops at the first bad episode; "skip-episode" skips it and lists it in the summary.
        workers: parallel processes (None: one per 1000 source frames, at most one per core and per episode).
        action_from: "poses" (odometry-derived velocities) or "commands" (held commands).
        synthetic: for source "synthetic": keyword arguments of `sources.synthetic.render` (domain, n_episodes, ...).
    """
    t0 = time.perf_counter()
    check_arguments(repo_id, image_size=image_size, fps=fps, val_episodes=val_episodes, on_error=on_error,
                    workers=workers, action_from=action_from, cmd_timeout_s=cmd_timeout_s)
    root = Path(root).absolute()
    val_root = root.with_name(root.name + "_val") if val_episodes else None
    W.check_target(root)
    if val_root is not None:
        W.check_target(val_root, "validation output")
    reader_options = reader_options or ReaderOptions()
    # One writer per output (a second run on the same --root fails now, naming this one's pid); a full disk
    # and SIGTERM / SIGHUP end like Ctrl-C: staging removed, one line (lerobot_depth_wm/common/safe_write.py).
    with contextlib.ExitStack() as held:
        targets = [held.enter_context(writing(root, what="--root", staging=W.staging_dir(root)))]
        if val_root is not None:
            targets.append(held.enter_context(writing(val_root, what="validation output",
                                                      staging=W.staging_dir(val_root))))
        W.check_target(root)  # again, under the lock: another run may have published meanwhile
        if val_root is not None:
            W.check_target(val_root, "validation output")
        summary, outputs = _convert_locked(
            source, input_path, repo_id, root, val_root, targets, image_size=image_size, fps=fps, val_episodes=val_episodes,
            on_error=on_error, workers=workers, action_from=action_from, cmd_timeout_s=cmd_timeout_s,
            reader_options=reader_options, progress=progress, synthetic=synthetic)

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    for split, target, rid in outputs:
        ds_meta = LeRobotDataset(rid, root=target, video_backend=W.VIDEO_BACKEND).meta
        if split == "train":
            summary.episodes, summary.frames = ds_meta.total_episodes, ds_meta.total_frames
        else:
            summary.val_root, summary.val_repo_id = str(target), rid
            summary.val_episodes, summary.val_frames = ds_meta.total_episodes, ds_meta.total_frames
    if push_to_hub:  # lerobot_depth_wm.hub.datasets wraps LeRobot's own push_to_hub (and its Hub error messages)
        from lerobot_depth_wm.hub.datasets import push_dataset

        for _, target, rid in outputs:
            push_dataset(LeRobotDataset(rid, root=target, video_backend=W.VIDEO_BACKEND), rid, private=private)
    summary.seconds = time.perf_counter() - t0
    return summary


def _convert_locked(source, input_path, repo_id, root: Path, val_root: Path | None, targets, *, image_size, fps,
                    val_episodes, on_error, workers, action_from, cmd_timeout_s, reader_options, progress, synthetic):
    """The conversion proper, with the output locks held: render (synthetic), read, convert, merge, publish."""
    source_label = source
    if source == "synthetic":
        from dataset_conversion.sources import synthetic as synth

        options = dict(synthetic or {})
        raw_dir = Path(input_path) if input_path else root.with_name(root.name + "_raw")
        input_path = synth.render(out_dir=raw_dir, **options)
        domain = options.get("domain", "field")
        source, source_label = synth.READER_OF_DOMAIN[domain], f"synthetic:{domain}"
    if source not in SOURCES:
        raise ConversionError(f"Unknown source {source!r}; choose one of {sorted([*SOURCES, 'synthetic'])}.")
    if input_path is None:
        raise ConversionError(f"Source {source!r} needs an INPUT path.")
    input_path = Path(input_path)
    if not input_path.exists():
        raise ConversionError(f"{input_path}: INPUT does not exist.")

    reader = importlib.import_module(SOURCES[source])
    specs = reader.list_episodes(input_path, reader_options)
    fps = _resolve_fps(specs, fps)
    for target in targets:  # before any work: a nearly full disk is refused now
        target.require(estimated_output_bytes(input_path))
    settings = ConvertSettings(source, repo_id, image_size, fps, on_error, action_from, cmd_timeout_s, reader_options)
    held_out = _val_indices(len(specs), val_episodes)
    jobs = [(s, "val" if i in held_out else "train") for i, s in enumerate(specs)]
    if workers is None:  # a worker process costs ~5 s of start-up (imports): only worth it for big jobs
        workers = min(os.cpu_count() or 1, max(1, sum(s.frames_hint for s in specs) // FRAMES_PER_WORKER))
    n_workers = max(1, min(workers, len(jobs)))
    chunks = [list(c) for c in np.array_split(np.array(jobs, dtype=object), n_workers) if len(c)]
    chunks = [[tuple(j) for j in c] for c in chunks]

    stage = W.start_staging(root)
    try:
        results = _run_shards(chunks, stage, settings, progress, sum(s.frames_hint for s in specs))
        summary = ConversionSummary(root=str(root), repo_id=repo_id, source_episodes=len(specs))
        for r in results:
            summary.dropped.update({k: summary.dropped.get(k, 0) + v for k, v in r["dropped"].items()})
            summary.skipped.extend(r["skipped"])
        outputs = [("train", root, repo_id)] + ([("val", val_root, repo_id + "_val")] if val_root else [])
        built = {}
        for split, target, rid in outputs:
            shards = [stage / f"shard{k}" / split for k, r in enumerate(results) if r["written"][split]]
            records = [rec for r in results for rec in r["records"][split]]
            if not shards:
                reasons = "; ".join(f"{n}: {why.rstrip('.')}" for n, why in summary.skipped) or "no frames"
                raise ConversionError(f"No {split} episode could be converted from {input_path} ({reasons}).")
            out = stage / f"merged_{split}"
            W.merge_shards(shards, rid, out)
            for i, rec in enumerate(records):
                rec["episode_index"] = i
            W.write_conversion_metadata(out, {
                "source": source_label,
                "input": str(input_path),
                "split": split,
                "settings": {"image_size": image_size, "fps": fps, "crop": "centred square", "rgb_resize": "INTER_AREA",
                             "action_from": action_from, "cmd_timeout_s": cmd_timeout_s, "on_error": on_error,
                             "val_episodes": val_episodes, "reader": asdict(reader_options)},
                "conventions": {"frames": "REP-103 FLU bodies, z-up world", "state": "T_0^-1 T_t, x y z qx qy qz qw",
                                "action": "v_forward v_left yaw_rate (m/s, m/s, rad/s), t -> t+1",
                                "delta_pose": "T_t^-1 T_t+1 of the camera: dx dy dz droll dpitch dyaw (ZYX)",
                                "timestamp": "frame_index / fps; source_stamp_ns holds the sensor stamp"},
                "depth": depth_io.depth_convention(),
                "episodes": records,
            })
            write_manifest(out)  # last: the size and SHA-256 of every file, checked by every reader
            built[split] = (out, target, len(records))
        # Publish: validation first, so a complete training dataset implies its validation set is complete too.
        for split in ("val", "train"):
            if split in built:
                out, target, _ = built[split]
                if split == "val" and target.exists():
                    shutil.rmtree(target)  # ours: left by a run interrupted between the two renames
                W.publish(out, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    return summary, outputs


def _run_shards(chunks, stage: Path, settings: ConvertSettings, progress: bool, total: int) -> list[dict]:
    bar = tqdm(total=total, unit="frame", desc=f"convert {settings.source}", disable=not progress)
    try:
        if len(chunks) == 1:
            _init_worker(None)
            result = convert_shard(chunks[0], stage / "shard0", settings)
            bar.update(total - bar.n)
            return [result]
        ctx = multiprocessing.get_context("spawn")
        q = ctx.Queue()
        with concurrent.futures.ProcessPoolExecutor(len(chunks), mp_context=ctx, initializer=_start_worker,
                                                    initargs=(q,)) as pool:
            try:
                futures = [pool.submit(convert_shard, c, stage / f"shard{k}", settings) for k, c in enumerate(chunks)]
                while not all(f.done() for f in futures):
                    try:
                        bar.update(q.get(timeout=0.2))
                    except queue_mod.Empty:
                        pass
                    failed = [f for f in futures if f.done() and f.exception() is not None]
                    if failed:
                        raise failed[0].exception()
                bar.update(total - bar.n)
                return [f.result() for f in futures]
            except BaseException as err:
                _stop_workers(pool)  # before the staging folder they write into is removed
                if isinstance(err, concurrent.futures.BrokenExecutor):
                    raise ConversionError(
                        f"A conversion worker process died ({err}); nothing was published. Re-run, or pass "
                        "--workers 1 to convert in this process and see its own error."
                    ) from err
                raise
            finally:
                q.close()
                q.cancel_join_thread()  # a worker killed mid-put must not block or leak the queue's semaphores
    finally:
        bar.close()


def _stop_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (a worker may be in the middle of a long episode)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(WORKER_STOP_S)
            if p.is_alive():
                p.kill()
                p.join(WORKER_STOP_S)
    pool.shutdown(wait=True, cancel_futures=True)
