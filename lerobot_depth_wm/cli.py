"""`depth-wm`: the project's command line. Each subcommand lives in its own module.

A subcommand module exposes `configure_<name>_parser(parser)` and `run_<name>(args) -> int`; it is imported
only when its subcommand runs, so `depth-wm --help` stays fast.

Failures end the same way for every subcommand: a DepthWMError, a float flag outside its range
(lerobot_depth_wm/common/arg_types.py) and a signal each print one `ERROR: ...` line on a line of its own (open
progress bars are closed first), with exit status 1, 1 and 128 + the signal number (SIGINT, SIGTERM and
SIGHUP alike: lerobot_depth_wm/common/safe_write.py).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

from lerobot_depth_wm.common.errors import DepthWMError, end_progress_lines

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lerobot_depth_wm.demo", "render, convert, train, export and evaluate on built-in data"),
    "convert": ("dataset_conversion.cli", "convert robot logs / TartanGround / synthetic scenes to LeRobotDataset v3"),
    "export": ("lerobot_depth_wm.deploy.export", "merge RepLinear branches and write a deployable pretrained folder"),
    "eval": ("lerobot_depth_wm.eval.cli", "evaluate policies on datasets: VO probe, surprise, rollout, geometry"),
    "curves": ("lerobot_depth_wm.eval.curves", "learning curves of a training run: per-step terms and held-out VO / rank per checkpoint"),
    "compare": ("lerobot_depth_wm.eval.compare", "train variants, export them and evaluate them in one command"),
    "monitor": ("lerobot_depth_wm.monitor.cli", "online surprise over a bag / robolog / dataset stream: threshold, events, timeline"),
    "plan": ("lerobot_depth_wm.envs.closed_loop", "closed-loop goal reaching: policies vs random / zero / forward / oracle baselines"),
    "push": ("lerobot_depth_wm.hub.push_pull", "upload a merged export (or checkpoint, merged on the fly) to the Hub"),
    "pull": ("lerobot_depth_wm.hub.push_pull", "download a pretrained depth_lewm policy from the Hub"),
    "verify": ("dataset_conversion.integrity", "check a converted dataset against its manifest: every damaged file, "
               "non-finite value and undecodable video"),
}


class DepthWMParser(argparse.ArgumentParser):
    """argparse, with a float flag's bad value (arg_types.FlagValueError) reported as a usage line and one
    `ERROR: --flag VALUE: reason` line, exit status 1; argparse's other errors are unchanged."""

    def error(self, message):
        from lerobot_depth_wm.common.arg_types import FlagValueError

        err = sys.exc_info()[1]  # argparse calls error() while handling the ArgumentError it raised
        cause = getattr(err, "__context__", None)
        if isinstance(err, argparse.ArgumentError) and isinstance(cause, FlagValueError):
            print(f"usage: {self.prog} ... (`{self.prog} --help` lists every flag)", file=sys.stderr)
            print(f"ERROR: {err.argument_name} {cause.text}: {cause.reason}", file=sys.stderr)
            self.exit(1)
        super().error(message)


def _module_for(argv: list[str]):
    """Import only the module of the subcommand being run (others stay unimported)."""
    for arg in argv:
        if arg in SUBCOMMANDS:
            return arg, importlib.import_module(SUBCOMMANDS[arg][0])
    return None, None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = DepthWMParser(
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
    from lerobot_depth_wm.common import safe_write

    safe_write.COMMAND = f"depth-wm {args.command}"  # named to a second writer of the same output
    with safe_write.signals_as_interrupt():
        try:
            return int(getattr(module, f"run_{args.command}")(args) or 0)
        except DepthWMError as err:
            end_progress_lines()
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt as err:  # Ctrl-C, SIGTERM, SIGHUP (safe_write.Interrupted)
            return _report_interrupt(getattr(err, "signum", signal.SIGINT), getattr(err, "message", None))
        except Exception:
            if (signum := safe_write.signal_fired()) is None:
                raise
            # the signal's Interrupted was swallowed where it landed; this error is its echo
            return _report_interrupt(signum)


def _report_interrupt(signum: int, message: str | None = None) -> int:
    """Print why the command stopped and return the shell's exit status for that signal (128 + signum)."""
    end_progress_lines()
    print(f"ERROR: {message or f'interrupted by {signal.Signals(signum).name}.'}", file=sys.stderr)
    return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
