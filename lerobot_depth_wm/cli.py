"""`depth-wm`: the project's command line. Each subcommand lives in its own module.

A subcommand module exposes `configure_<name>_parser(parser)` and `run_<name>(args) -> int`; it is imported
only when its subcommand runs, so `depth-wm --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lerobot_depth_wm.errors import DepthWMError

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lerobot_depth_wm.demo", "render, convert, train, export and evaluate on built-in data"),
    "convert": ("dataset_conversion.cli", "convert robot logs / TartanGround / synthetic scenes to LeRobotDataset v3"),
    "export": ("lerobot_depth_wm.export", "merge RepLinear branches and write a deployable pretrained folder"),
    "eval": ("lerobot_depth_wm.eval.cli", "evaluate policies on datasets: VO probe, surprise, rollout, geometry"),
    "curves": ("lerobot_depth_wm.eval.curves", "learning curves of a training run: per-step terms and held-out VO / rank per checkpoint"),
    "compare": ("lerobot_depth_wm.eval.compare", "train variants, export them and evaluate them in one command"),
    "monitor": ("lerobot_depth_wm.monitor.cli", "online surprise over a bag / robolog / dataset stream: threshold, events, timeline"),
    "plan": ("lerobot_depth_wm.envs.closed_loop", "closed-loop goal reaching: policies vs random / zero / forward / oracle baselines"),
    "push": ("lerobot_depth_wm.hub", "upload a merged export (or checkpoint, merged on the fly) to the Hub"),
    "pull": ("lerobot_depth_wm.hub", "download a pretrained depth_lewm policy from the Hub"),
}


def _module_for(argv: list[str]):
    """Import only the module of the subcommand being run (others stay unimported)."""
    for arg in argv:
        if arg in SUBCOMMANDS:
            return arg, importlib.import_module(SUBCOMMANDS[arg][0])
    return None, None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="depth-wm",
        description="Depth-regularized JEPA world models for LeRobot. Run `depth-wm SUBCOMMAND --help` for details.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    chosen, module = _module_for(argv or [])
    for name, (_, help_text) in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            getattr(module, f"configure_{name}_parser")(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    try:
        return int(getattr(module, f"run_{args.command}")(args) or 0)
    except DepthWMError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("Interrupted.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
