"""`depth-wm convert SOURCE [INPUT] --repo-id ID --root OUT [options]`: thin CLI over convert.convert()."""

from __future__ import annotations

import argparse

from dataset_conversion.errors import ConversionError
from dataset_conversion.sources.base import ReaderOptions
from lerobot_depth_wm.common.arg_types import float_in

SOURCE_CHOICES = ("tartanground", "robolog", "rosbag", "synthetic")

EPILOG = """examples:
  depth-wm convert robolog logs/aigen --repo-id me/aigen --root data/aigen --val-episodes 0.1
  depth-wm convert tartanground TartanGround/ForestEnv --repo-id me/tg_forest --root data/tg_forest --fps 5
  depth-wm convert rosbag run1.bag --topics spot --repo-id me/spot --root data/spot
  depth-wm convert rosbag run2_ros2/ --rgb-topic /cam/color --depth-topic /cam/depth --odom-topic /odom \\
      --repo-id me/run2 --root data/run2
  depth-wm convert synthetic --domain field --episodes 8 --frames 100 --image-size 64 \\
      --repo-id local/field --root data/field        # renders raw logs into data/field_raw first
"""


def configure_convert_parser(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("source", choices=SOURCE_CHOICES, help="input format (see docs/conversion.md)")
    parser.add_argument("input", nargs="?", default=None,
                        help="source path: robolog folder, TartanGround trajectory/Data_*/environment/root, bag file "
                             "or folder; for `synthetic`: the folder to render raw logs into (default <root>_raw)")
    parser.add_argument("--repo-id", required=True, help="dataset repo id, e.g. me/aigen_rows (also the Hub name)")
    parser.add_argument("--root", required=True, help="output folder; must not hold a dataset yet")
    g = parser.add_argument_group("output")
    g.add_argument("--image-size", type=int, default=224, help="square output side in pixels (centred crop, then "
                   "INTER_AREA for RGB, nearest for depth). Default 224")
    g.add_argument("--fps", type=int, default=None, help="dataset fps; default the source rate. Lower values subsample")
    g.add_argument("--val-episodes", type=float_in(0), default=0, help="hold out N source episodes (>= 1) or a fraction "
                   "(< 1) into <root>_val (repo id <repo-id>_val), spread evenly over the episodes. Default 0")
    g.add_argument("--action-from", choices=("poses", "commands"), default="poses",
                   help="`action` from consecutive poses (default) or from held velocity commands")
    g.add_argument("--cmd-timeout", type=float_in(0, low_open=True), default=0.5,
                   help="seconds a command stays valid under zero-order hold (then 0). Default 0.5")
    g.add_argument("--task", default=None, help="task string for every episode (default: from the source)")
    g = parser.add_argument_group("behaviour")
    g.add_argument("--on-error", choices=("fail", "skip-episode"), default="fail",
                   help="stop at the first bad episode (default) or skip it and list it in the summary")
    g.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per 1000 frames, up to one per CPU core)")
    g.add_argument("--push-to-hub", action="store_true", help="push the dataset(s) with LeRobotDataset.push_to_hub")
    g.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    g.add_argument("--no-progress", action="store_true", help="no progress bars")
    g = parser.add_argument_group("tartanground")
    g.add_argument("--camera", default=None, help="camera folder suffix, e.g. lcam_left (default lcam_front)")
    g = parser.add_argument_group("rosbag")
    g.add_argument("--topics", default=None, help="YAML topic map: a name in configs/topics/ (e.g. spot) or a path")
    g.add_argument("--rgb-topic", default=None, help="sensor_msgs/Image or CompressedImage (master clock)")
    g.add_argument("--depth-topic", default=None, help="Image 16UC1/32FC1 or CompressedImage (png, compressedDepth)")
    g.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry or geometry_msgs/PoseStamped")
    g.add_argument("--cmd-topic", default=None, help="geometry_msgs/Twist or TwistStamped (optional)")
    g.add_argument("--camera-info-topic", default=None, help="sensor_msgs/CameraInfo for the intrinsics (optional)")
    g = parser.add_argument_group("synthetic")
    g.add_argument("--domain", choices=("field", "field_dusk", "offroad"), default="field",
                   help="field: crop rows, written as robolog; field_dusk: the same rows and motion at dusk "
                   "(appearance shift), robolog; offroad: rocks, trees and mounds seen lower and flatter by a "
                   "legged base (geometry shift), written as TartanGround")
    g.add_argument("--episodes", type=int, default=4, help="episodes to render. Default 4")
    g.add_argument("--frames", type=int, default=60, help="frames per episode (10 Hz). Default 60")
    g.add_argument("--render-size", type=int, default=None, help="rendered image side (default --image-size)")
    g.add_argument("--seed", type=int, default=0, help="scene and motion seed. Default 0")


def run_convert(args: argparse.Namespace) -> int:
    from dataset_conversion.convert import convert

    if args.source != "synthetic" and args.input is None:
        raise ConversionError(f"`depth-wm convert {args.source}` needs an INPUT path (see --help).")
    options = ReaderOptions(
        camera=args.camera, rgb_topic=args.rgb_topic, depth_topic=args.depth_topic, odom_topic=args.odom_topic,
        cmd_topic=args.cmd_topic, camera_info_topic=args.camera_info_topic, topic_map=args.topics, task=args.task,
    )
    synthetic = None
    if args.source == "synthetic":
        synthetic = {"domain": args.domain, "n_episodes": args.episodes, "n_frames": args.frames,
                     "image_size": args.render_size or args.image_size, "seed": args.seed}
    summary = convert(
        args.source, args.input, args.repo_id, args.root,
        image_size=args.image_size, fps=args.fps, val_episodes=args.val_episodes, on_error=args.on_error,
        workers=args.workers, action_from=args.action_from, cmd_timeout_s=args.cmd_timeout,
        reader_options=options, push_to_hub=args.push_to_hub, private=args.private,
        progress=not args.no_progress, synthetic=synthetic,
    )
    print(summary)
    return 0
