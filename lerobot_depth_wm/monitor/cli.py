"""`depth-wm monitor POLICY SOURCE`: online surprise over a stream, a calibrated threshold, events.

Outputs in `--out`: `surprise.csv` (stamp_ns, time_s, episode, frame, surprise, threshold, flag),
`events.json` (threshold and how it was calibrated, the events, the real-time factor) and `timeline.png`
(surprise over time, threshold, events shaded, thumbnails of the frames at the top events' peaks). Frames
are processed one at a time and never stored, except for a bounded set of small thumbnails of the most
surprising frames; the per-frame numbers are kept for the outputs.
"""

from __future__ import annotations

import argparse
import csv
import heapq
import json
import math
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from lerobot_depth_wm.common.arg_types import float_in
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.common.json_default import json_default
from lerobot_depth_wm.monitor.events import calibrate, find_events
from lerobot_depth_wm.monitor.online import SurpriseMonitor
from lerobot_depth_wm.monitor.streams import SOURCES, StreamError, detect_source, open_stream
from lerobot_depth_wm.common.safe_write import writing

THUMBNAIL_PX = 96
KEPT_THUMBNAILS = 64  # the most surprising frames kept as thumbnails (bounded memory)


def monitor_stream(monitor: SurpriseMonitor, stream, desc: str = "monitor") -> dict:
    """Run `monitor` over `stream` -> per-frame arrays, thumbnails of the top frames, wall seconds."""
    stamps, surprise, episodes = [], [], []
    top: list[tuple[float, int, np.ndarray]] = []  # min-heap of (surprise, frame, thumbnail)
    last_episode = None
    t0 = time.perf_counter()
    for item in tqdm(stream.frames, total=stream.n_frames, desc=desc, unit="frame"):
        if item.episode != last_episode:
            monitor.reset()
            last_episode = item.episode
        s = monitor.step(item.frame, item.action)
        value = np.nan if s is None else s
        stamps.append(item.stamp_ns), surprise.append(value), episodes.append(item.episode)
        if s is not None and (len(top) < KEPT_THUMBNAILS or s > top[0][0]):
            thumb = cv2.resize(item.frame, (THUMBNAIL_PX, THUMBNAIL_PX), interpolation=cv2.INTER_AREA)
            entry = (s, item.index, thumb)
            heapq.heappush(top, entry) if len(top) < KEPT_THUMBNAILS else heapq.heappushpop(top, entry)
    wall = time.perf_counter() - t0
    return {"stamps": np.asarray(stamps, dtype=np.int64), "surprise": np.asarray(surprise, dtype=np.float64),
            "episodes": episodes, "thumbnails": {i: t for _, i, t in top}, "wall_s": wall, "fps": stream.fps}


def stream_seconds(stamps: np.ndarray, fps: float) -> float:
    return float((stamps[-1] - stamps[0]) / 1e9 + 1.0 / fps) if len(stamps) else 0.0


def plot_timeline(path: Path, run: dict, threshold: float, events: list, n_thumbnails: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = (run["stamps"] - run["stamps"][0]) / 1e9
    top = sorted(events, key=lambda e: -e.peak_surprise)[:n_thumbnails]
    shown = [e for e in top if e.peak_frame in run["thumbnails"]]
    fig = plt.figure(figsize=(12, 5))
    grid = fig.add_gridspec(2, max(1, len(shown)), height_ratios=[1, 2])
    for k, e in enumerate(shown):
        ax = fig.add_subplot(grid[0, k])
        ax.imshow(run["thumbnails"][e.peak_frame])
        ax.set_title(f"t={t[e.peak_frame]:.1f} s\n{e.peak_surprise:.3g}", fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(grid[1, :])
    ax.plot(t, run["surprise"], lw=0.8, label="surprise")
    ax.axhline(threshold, color="r", ls="--", lw=1, label=f"threshold {threshold:.3g}")
    for e in events:
        ax.axvspan(t[e.start_frame], t[e.end_frame] + 1.0 / run["fps"], color="orange", alpha=0.3)
    ax.set_xlabel("stream time (s)")
    ax.set_ylabel("surprise (latent MSE)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def monitor_source(
    policy: str,
    source: str,
    out_dir: str | Path,
    *,
    source_type: str | None = None,
    reference: str | None = None,
    reference_episodes: list[int] | None = None,
    episodes: list[int] | None = None,
    percentile: float = 99.0,
    scale: float = 1.0,
    calibrate_seconds: float = 10.0,
    merge_gap: int = 2,
    top_events: int = 6,
    fps: int | None = None,
    reader_options=None,
    action_from: str = "poses",
    device: str | None = None,
    compile: bool = False,
    precision: str = "auto",
    max_autotune: bool = True,
    log=print,
) -> dict:
    """Monitor `source` with `policy`; writes the outputs to `out_dir` and returns the events.json content.

    The outputs are written into a hidden `.OUT.partial/` and moved into `out_dir` when all three are
    complete; one monitor run per `out_dir` at a time (lerobot_depth_wm/common/safe_write.py)."""
    finite = all(math.isfinite(v) for v in (percentile, scale, calibrate_seconds))
    if not finite or not 0 < percentile <= 100 or scale <= 0 or calibrate_seconds <= 0:
        raise ConfigError(f"--percentile must be in (0, 100], --scale and --calibrate-seconds finite and > 0; got "
                          f"{percentile}, {scale}, {calibrate_seconds}.")
    out = Path(out_dir)
    stage = out.absolute().parent / f".{out.name}.partial"
    with writing(out, what="--out", staging=stage):
        return _monitor_locked(policy, source, out, stage, source_type=source_type, reference=reference,
                               reference_episodes=reference_episodes, episodes=episodes, percentile=percentile,
                               scale=scale, calibrate_seconds=calibrate_seconds, merge_gap=merge_gap,
                               top_events=top_events, fps=fps, reader_options=reader_options, action_from=action_from,
                               device=device, compile=compile, precision=precision, max_autotune=max_autotune, log=log)


def _monitor_locked(policy, source, out: Path, stage: Path, *, source_type, reference, reference_episodes, episodes,
                    percentile, scale, calibrate_seconds, merge_gap, top_events, fps, reader_options, action_from,
                    device, compile, precision, max_autotune, log) -> dict:
    monitor = SurpriseMonitor(policy, device, compile=compile, precision=precision, max_autotune=max_autotune)
    if monitor.compiled_step is not None:
        step = monitor.compiled_step
        how = {"inductor": f"compiled in {step.compile_s:.0f} s", "aoti": "the folder's AOTInductor package (surprise_step.pt2)",
               "eager": "not compiled"}[step.backend]
        log(f"Monitor step: {step.backend}, {step.precision}, {how}")
    calibration: dict = {"percentile": percentile, "scale": scale}
    if reference is not None:
        ref = monitor_stream(monitor, open_stream("dataset", reference, episodes=reference_episodes), "reference")
        threshold = calibrate(ref["surprise"], percentile, scale)
        calibration |= {"on": "reference", "reference": reference, "n_values": int(np.isfinite(ref["surprise"]).sum())}
    kind = source_type or detect_source(source)
    run = monitor_stream(monitor, open_stream(kind, source, fps=fps, options=reader_options, action_from=action_from,
                                              episodes=episodes))
    stamps, surprise = run["stamps"], run["surprise"]
    if len(stamps) == 0:
        raise StreamError(f"SOURCE {source}: the stream has no frames.")
    calibrating = np.zeros(len(stamps), dtype=bool)
    if reference is None:
        calibrating = (stamps - stamps[0]) / 1e9 < calibrate_seconds
        try:
            threshold = calibrate(surprise[calibrating], percentile, scale)
        except ValueError as err:
            raise ConfigError(f"--calibrate-seconds {calibrate_seconds}: {err} Pass a longer window or --reference.") from err
        calibration |= {"on": "stream start", "seconds": calibrate_seconds, "n_values": int(np.isfinite(surprise[calibrating]).sum())}
    flags = np.isfinite(surprise) & (surprise > threshold) & ~calibrating
    events = find_events(surprise, flags, stamps, merge_gap)
    seconds = stream_seconds(stamps, run["fps"])
    rtf = seconds / max(run["wall_s"], 1e-9)

    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    with (stage / "surprise.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["stamp_ns", "time_s", "episode", "frame", "surprise", "threshold", "flag"])
        for i, (st, s) in enumerate(zip(stamps, surprise)):
            w.writerow([int(st), f"{(st - stamps[0]) / 1e9:.6f}", run["episodes"][i], i,
                        "" if not np.isfinite(s) else f"{s:.6g}", f"{threshold:.6g}", int(flags[i])])
    summary = {
        "policy": str(policy), "source": str(source), "source_type": kind, "threshold": threshold,
        "calibration": calibration, "merge_gap": merge_gap, "n_frames": len(stamps),
        "n_flagged": int(flags.sum()), "stream_seconds": seconds, "wall_seconds": run["wall_s"],
        "real_time_factor": rtf, "events": [e.to_dict() for e in events],
    }
    (stage / "events.json").write_text(json.dumps(summary, indent=2, default=json_default))
    plot_timeline(stage / "timeline.png", run, threshold, events, top_events)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("surprise.csv", "events.json", "timeline.png"):
        os.replace(stage / name, out / name)
    stage.rmdir()
    log(f"{len(events)} events ({int(flags.sum())} of {len(stamps)} frames above the threshold {threshold:.4g}) -> {out}")
    log(f"Real-time factor: {rtf:.1f} ({seconds:.1f} s of stream in {run['wall_s']:.1f} s)")
    return summary


# ------------------------------------------------------------------------------------------------ CLI
def configure_monitor_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Online surprise of a world model over a stream, frame by frame as a robot receives it: every new frame's "
        "latent against the prediction from the history and the executed actions. A threshold calibrated on a "
        "reference dataset (or the stream's first seconds) turns it into events."
    )
    parser.add_argument("policy", metavar="POLICY", help="depth_lewm pretrained folder (export or checkpoint) or Hub repo id.")
    parser.add_argument("source", metavar="SOURCE",
                        help="ROS 1 bag / ROS 2 bag folder / .mcap, robolog folder, or LeRobotDataset folder / Hub repo id.")
    parser.add_argument("--source-type", choices=SOURCES, default=None, help="override the detected source type.")
    parser.add_argument("--episodes", default=None, help="dataset source: comma-separated episode indices (default all).")
    parser.add_argument("--reference", default=None, metavar="DATASET",
                        help="LeRobotDataset (folder or repo id) of plausible data to calibrate the threshold on.")
    parser.add_argument("--reference-episodes", default=None, help="comma-separated episodes of the reference (default all).")
    parser.add_argument("--percentile", type=float_in(0, 100, low_open=True), default=99.0, help="threshold percentile of plausible surprise (default 99).")
    parser.add_argument("--scale", type=float_in(0, low_open=True), default=1.0, help="threshold = scale x percentile (default 1.0).")
    parser.add_argument("--calibrate-seconds", type=float_in(0, low_open=True), default=10.0,
                        help="without --reference: calibrate on the stream's first seconds, never flagged (default 10).")
    parser.add_argument("--merge-gap", type=int, default=2, help="flagged frames at most this many frames apart form one event.")
    parser.add_argument("--top-events", type=int, default=6, help="thumbnails of the top events in timeline.png (default 6).")
    parser.add_argument("--fps", type=int, default=None, help="bag / robolog: resample to this rate (default: the source's).")
    parser.add_argument("--action-from", choices=["poses", "commands"], default="poses",
                        help="bag / robolog: actions from odometry (default) or held commands, as in convert.")
    parser.add_argument("--topics", default=None, help="bag: YAML topic map (a name under configs/topics/ or a path).")
    for role in ("rgb", "depth", "odom", "cmd", "camera-info"):
        parser.add_argument(f"--{role}-topic", default=None, help=f"bag: the {role.replace('-', ' ')} topic.")
    parser.add_argument("--device", default=None, help="torch device (default: cuda when available).")
    parser.add_argument("--compile", action="store_true",
                        help="CPU: run each model step as one compiled graph: the policy folder's surprise_step.pt2 if "
                             "`depth-wm export ... --aoti-monitor` wrote one for this CPU (loads in ~3 s), else compiled by "
                             "torch.compile now (1-2.5 min on 2 cores). On a 2-core AVX2 CPU the step then ran 1.4x (224 px) "
                             "to 2.2x (64 px) faster (docs/planning_and_monitoring.md, Monitoring).")
    parser.add_argument("--precision", choices=["auto", "bf16", "fp32"], default=None,
                        help="with --compile: the step's precision (default auto: bf16 on CPUs with AMX, fp32 elsewhere).")
    parser.add_argument("--no-autotune", action="store_true",
                        help="with --compile: skip timing inductor's GEMM kernels: compiles 2-2.6x sooner, but the step ran "
                             "15-45%% slower (2-core AVX2 CPU, fp32).")
    parser.add_argument("--out", default="outputs/monitor", help="output folder (default outputs/monitor).")


def _indices(text: str | None, flag: str) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError as err:
        raise ConfigError(f"{flag} {text!r}: expected comma-separated episode indices, e.g. 0,3,4.") from err


def run_monitor(args: argparse.Namespace) -> int:
    from dataset_conversion.sources.base import ReaderOptions

    if (args.precision is not None or args.no_autotune) and not args.compile:
        flag = "--precision" if args.precision is not None else "--no-autotune"
        raise ConfigError(f"{flag} sets how the monitor's step is compiled; add --compile (CPU) or drop {flag}.")

    options = ReaderOptions(rgb_topic=args.rgb_topic, depth_topic=args.depth_topic, odom_topic=args.odom_topic,
                            cmd_topic=args.cmd_topic, camera_info_topic=args.camera_info_topic, topic_map=args.topics)
    monitor_source(
        args.policy, args.source, args.out, source_type=args.source_type, reference=args.reference,
        reference_episodes=_indices(args.reference_episodes, "--reference-episodes"),
        episodes=_indices(args.episodes, "--episodes"), percentile=args.percentile, scale=args.scale,
        calibrate_seconds=args.calibrate_seconds, merge_gap=args.merge_gap, top_events=args.top_events,
        fps=args.fps, reader_options=options, action_from=args.action_from, device=args.device,
        compile=args.compile, precision=args.precision or "auto", max_autotune=not args.no_autotune,
    )
    return 0

