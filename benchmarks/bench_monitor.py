"""Monitor speed: real-time factor of `depth-wm monitor` (stream seconds per wall second) at 64 and 224 px.

    python benchmarks/bench_monitor.py [--frames 100] [--sizes 64,224] [--device cpu] [--modes eager,compiled,package]

For each size, renders one synthetic `field` robolog episode (10 Hz) at that size and runs the full monitor
(robolog reader, resampling, odometry actions, encode + predict per frame, outputs) with a randomly
initialised policy of the matching shipped configuration: configs/depth_lewm_cpu.json at 64 px,
configs/depth_lewm_paper.json at 224 px (speed does not depend on the weights). Prints the real-time factor
(> 1: faster than the robot produces frames) and the milliseconds per frame, for the eager monitor, for
`--compile` (one graph per model step compiled in the process, CPU; its one-off compile time is printed, not
counted) and for `--compile` on a folder holding `export --aoti-monitor`'s package (built first, its build time
and the monitor's start-up printed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CONFIG_OF_SIZE = {64: "configs/depth_lewm_cpu.json", 224: "configs/depth_lewm_paper.json"}


def random_policy(size: int, out: Path, device: str) -> Path:
    """A pretrained folder (config, random weights, processors) of the shipped configuration for `size` px."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_depth_wm import DepthLewmConfig, DepthLewmPolicy

    settings = json.loads((REPO / CONFIG_OF_SIZE[size]).read_text())["policy"]
    settings = {k: v for k, v in settings.items() if k != "type"} | {"device": device, "depth_weight": 0.0, "replinear_rank": 0}
    cfg = DepthLewmConfig(**settings)
    cfg.input_features = {"observation.images.rgb": PolicyFeature(FeatureType.VISUAL, (3, size, size))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
    stats = {"action": {"mean": np.array([0.7, 0.0, 0.0]), "std": np.array([0.1, 0.01, 0.1]),
                        "min": np.array([0.4, -0.05, -0.2]), "max": np.array([1.0, 0.05, 0.2])}}
    policy = DepthLewmPolicy(cfg, dataset_stats=stats)
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    for part in (policy, pre, post):
        part.save_pretrained(out)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--sizes", default="64,224")
    p.add_argument("--device", default="cpu")
    p.add_argument("--modes", default="eager,compiled,package",
                   help="any of eager, compiled (--compile) and package (--compile with an --aoti-monitor package); "
                        "the last two are CPU only")
    args = p.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    if not set(modes) <= {"eager", "compiled", "package"}:
        p.error(f"--modes {args.modes}: pick from eager,compiled,package")
    from dataset_conversion.sources import synthetic
    from lerobot_depth_wm.monitor.cli import monitor_source

    print(f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads, device {args.device}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in (int(s) for s in args.sizes.split(",")):
            logs = synthetic.render("field", Path(tmp) / f"logs{size}", 1, args.frames, size, seed=0)
            policy = random_policy(size, Path(tmp) / f"policy{size}", args.device)
            for mode in modes:
                folder, note = policy, ""
                if mode == "package":  # `depth-wm export POLICY OUT --aoti-monitor`
                    from lerobot_depth_wm.deploy.aoti_export import package_files
                    from lerobot_depth_wm.deploy.export import export_checkpoint
                    from lerobot_depth_wm.monitor.online import SurpriseStep

                    folder = export_checkpoint(policy, Path(tmp) / f"package{size}", aoti_monitor=True)
                    meta = json.loads((folder / package_files(SurpriseStep)[1]).read_text())
                    note = f"; package built in {meta['compile_s']:.0f} s"
                said: list[str] = []
                start = time.perf_counter()
                s = monitor_source(str(folder), str(logs), Path(tmp) / f"out{size}{mode}", calibrate_seconds=2.0,
                                   device=args.device, compile=mode != "eager", log=lambda *a: said.extend(a))
                overhead = time.perf_counter() - start - s["wall_seconds"]  # loading (+ compiling), outputs
                step = [line for line in said if line.startswith("Monitor step")]
                print(f"{size:>4} px, {mode:>8}: real-time factor {s['real_time_factor']:.1f} "
                      f"({s['stream_seconds']:.1f} s of 10 Hz stream in {s['wall_seconds']:.1f} s, "
                      f"{1000 * s['wall_seconds'] / s['n_frames']:.1f} ms/frame); {overhead:.1f} s besides the stream"
                      f"{'; ' + step[0] if step else ''}{note}")


if __name__ == "__main__":
    main()
