"""`depth-wm eval`: the paper's evaluation (Table 1, Figure 3) for any policies on any datasets."""

from __future__ import annotations

import argparse

from lerobot_depth_wm.common.arg_types import float_in
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval.geometry import GeometrySettings
from lerobot_depth_wm.eval.rollout import RolloutSettings
from lerobot_depth_wm.eval.suite import METRICS, EvalOptions, evaluate
from lerobot_depth_wm.eval.surprise import SurpriseSettings

DEFAULTS_S = SurpriseSettings()
DEFAULTS_R = RolloutSettings()
DEFAULTS_G = GeometrySettings()


def _int_list(text: str, flag: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: expected comma-separated integers, e.g. 10,20.") from None
    if not values:
        raise ConfigError(f"{flag}: empty list.")
    return values


def configure_eval_parser(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.description = (
        "Evaluate depth_lewm policies on LeRobot datasets: VO linear probe, predictor surprise, rollout "
        "fidelity and cross-domain geometry. Writes OUT/results.json (every number with n and a 95 percent "
        "episode-bootstrap interval), OUT/report.md (a Table-1-style table, best per row in bold) and PNG plots."
    )
    io = parser.add_argument_group("inputs and outputs")
    io.add_argument("--policy", action="append", required=True, metavar="NAME=PATH_OR_REPO[@REV]",
                    help="a policy to evaluate (repeatable): a pretrained folder (lerobot-train checkpoint or "
                         "`depth-wm export`) or a Hub model repo id, optionally @revision. NAME is its column.")
    io.add_argument("--dataset", action="append", required=True, metavar="NAME=PATH_OR_REPO[@REV]",
                    help="a dataset to evaluate on (repeatable): a LeRobotDataset folder or a Hub dataset repo id "
                         "following the dataset contract. The first is the in-domain set by convention.")
    io.add_argument("--revision", default=None, help="Hub revision (branch, tag or commit) for every repo id given "
                    "without @REV.")
    io.add_argument("--out", required=True, help="output folder (created; files appear only on success).")
    io.add_argument("--overwrite", action="store_true", help="replace an existing OUT/results.json.")
    io.add_argument("--image-key", default="observation.images.rgb", help="the datasets' RGB camera key.")
    io.add_argument("--cache-dir", default=None, help="latent cache folder (default OUT/cache); '' disables it.")
    io.add_argument("--device", default=None, help="torch device (default: cuda when available, else cpu).")
    io.add_argument("--batch-size", type=int, default=64, help="frames per encoder batch.")
    io.add_argument("--no-plots", action="store_true", help="skip the PNG figures.")

    what = parser.add_argument_group("metrics")
    what.add_argument("--metrics", default=",".join(METRICS), help=f"comma-separated subset of {','.join(METRICS)}.")
    what.add_argument("--probe-train", default=None, metavar="DATASET",
                      help="dataset NAME the VO probe is fit on (its training episodes); the probe is then tested on "
                           "that dataset's held-out episodes and on every other dataset. Default: each dataset's own "
                           "episode split.")
    what.add_argument("--probe-test-fraction", type=float_in(0, 1, low_open=True, high_open=True), default=0.2,
                      help="fraction of episodes held out from VO-probe training.")
    what.add_argument("--vo-gap", type=int, default=1, metavar="K",
                      help="VO probe pairs are frames t and t+K of one episode; the target is the camera motion "
                           "composed in SE(3) over the K steps.")
    what.add_argument("--horizons", default=",".join(map(str, DEFAULTS_R.horizons)),
                      help="rollout horizons h in model steps (comma-separated).")
    what.add_argument("--window-stride", type=int, default=DEFAULTS_R.stride, help="frames between rollout window starts.")
    what.add_argument("--max-windows", type=int, default=DEFAULTS_R.max_windows,
                      help="at most this many rollout windows per dataset and horizon (seeded subset; 0 = all).")
    what.add_argument("--clip-stride", type=int, default=DEFAULTS_S.stride, help="frames between surprise clip starts.")
    what.add_argument("--max-clips", type=int, default=DEFAULTS_S.max_clips,
                      help="at most this many surprise clips per dataset (seeded subset; 0 = all).")
    what.add_argument("--teleport-min-gap", type=int, default=DEFAULTS_S.teleport_min_gap,
                      help="teleportation: the substituted frame is at least this many frames away in the episode.")
    what.add_argument("--brightness-delta", type=float_in(0, 1, low_open=True), default=DEFAULTS_S.brightness_delta,
                      help="brightness jump added to (or, for bright frames, subtracted from) the target frame, in (0, 1].")
    what.add_argument("--color-permutation", default=",".join(map(str, DEFAULTS_S.color_permutation)),
                      help="colour swap: channel order of the target frame (a permutation moving every channel).")
    what.add_argument("--geometry-max-points", type=int, default=DEFAULTS_G.max_points,
                      help="per-domain subsample for silhouette and the domain classifiers.")
    what.add_argument("--knn-k", type=int, default=DEFAULTS_G.knn_k, help="neighbours of the kNN domain classifier.")
    what.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples per confidence interval.")
    what.add_argument("--seed", type=int, default=0, help="seed of splits, subsampling and teleport targets.")


def options_from_args(args: argparse.Namespace) -> EvalOptions:
    metrics = tuple(m.strip() for m in args.metrics.split(",") if m.strip())
    try:
        surprise = SurpriseSettings(
            teleport_min_gap=args.teleport_min_gap,
            brightness_delta=args.brightness_delta,
            color_permutation=_int_list(args.color_permutation, "--color-permutation"),
            stride=args.clip_stride,
            max_clips=args.max_clips or None,
            seed=args.seed,
        )
        rollout = RolloutSettings(horizons=_int_list(args.horizons, "--horizons"), stride=args.window_stride,
                                  max_windows=args.max_windows or None, seed=args.seed)
        geometry = GeometrySettings(max_points=args.geometry_max_points, knn_k=args.knn_k, seed=args.seed)
    except ValueError as err:
        raise ConfigError(str(err)) from err
    return EvalOptions(
        metrics=metrics,
        probe_train=args.probe_train,
        probe_test_fraction=args.probe_test_fraction,
        vo_gap=args.vo_gap,
        revision=args.revision,
        image_key=args.image_key,
        device=args.device,
        batch_size=args.batch_size,
        cache_dir=args.cache_dir,
        n_bootstrap=args.bootstrap,
        seed=args.seed,
        surprise=surprise,
        rollout=rollout,
        geometry=geometry,
        plots=not args.no_plots,
    )


def run_eval(args: argparse.Namespace) -> int:
    results = evaluate(args.policy, args.dataset, args.out, options_from_args(args), overwrite=args.overwrite)
    print(f"Wrote {args.out}/results.json, {args.out}/report.md and {len(results.get('plots', []))} plots "
          f"({results['elapsed_s']:.1f} s).")
    for note in results["skipped"]:
        print(f"  not computed: {note}")
    return 0
