"""`depth-wm demo`: the whole system on the built-in synthetic domains, in one command.

Render `field` (the in-domain stand-in for the Aigen field robot, written as robolog logs), `field_dusk`
(an appearance shift of field, same geometry) and `offroad` (a geometry shift, the out-of-domain stand-in for
TartanGround, written in the TartanGround layout), convert them with the real converters (field split into
train + validation episodes), train vanilla and depth-regularized LeWM with `lerobot-train` (the CPU
recipe that learns, configs/depth_lewm_cpu_study.json: the CPU study's seed 0), export both merged, evaluate them in-domain and under both shifts, run them in closed loop
(`plan:`), and write `outputs/demo/report.md`: the Table-1-style comparison, the plots, and the wall time of
every stage.

Everything it runs is `depth-wm compare` on configs/compare/demo.yaml (`--quick` applies that file's
`quick:` overrides for a ~4-minute smoke run). Each stage shows a progress bar with its ETA. Finished stages
are reused when the demo is re-run and an interrupted training resumes from its last checkpoint; `--fresh`
starts over.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import shutil
import time
from pathlib import Path

import torch
import yaml

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.common.precision import cpu_description

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "compare" / "demo.yaml"


def deep_update(base: dict, overrides: dict) -> dict:
    """`base` with `overrides` merged in, recursively for mappings (lists and scalars are replaced)."""
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_update(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def demo_config(path: Path, quick: bool, output_dir: Path | None) -> dict:
    """The compare config of the demo: the YAML file, its `quick:` block applied when asked, paths rebased."""
    if not path.is_file():
        raise ConfigError(
            f"Demo config {path} not found. The demo runs from a checkout of lerobot-depth-wm "
            "(configs/compare/demo.yaml); pass --config to use another file."
        )
    config = yaml.safe_load(path.read_text())
    quick_overrides = config.pop("quick", {}) or {}
    base_output_dir = Path(config["output_dir"])
    if quick:  # the quick run has its own output_dir, so its results never mix with the full demo's
        config = deep_update(config, quick_overrides)
    return rebase_output_dir(config, base_output_dir, Path(output_dir or config["output_dir"]))


def rebase_output_dir(config: dict, old: Path, new: Path) -> dict:
    """Move `output_dir` and every dataset root below `old` to `new` (keeps the relative layout)."""
    config = copy.deepcopy(config)
    config["output_dir"] = str(new)
    for spec in config["datasets"].values():
        root = Path(spec["root"])
        if root.is_relative_to(old):
            spec["root"] = str(new / root.relative_to(old))
    return config


def _link_plots(markdown: str, prefix: str) -> str:
    """Point the eval report's relative image links at their folder, seen from the demo report."""
    return markdown.replace("](", f"]({prefix}").replace(f"]({prefix}http", "](http")


def _training_dtypes(output_dir: Path) -> str:
    """The dtype each model trained in (`dtype: auto` resolved), as the evaluation recorded it: "bfloat16"."""
    results = output_dir / "eval" / "results.json"
    models = json.loads(results.read_text()).get("models", {}) if results.is_file() else {}
    dtypes = sorted({m.get("config", {}).get("dtype", "?") for m in models.values()})
    return " / ".join(dtypes) or "an unrecorded dtype"


def write_demo_report(output_dir: Path, stage_seconds: dict[str, float], total_seconds: float, quick: bool) -> Path:
    eval_report = (output_dir / "eval" / "report.md").read_text()
    stages = "\n".join(f"| {name} | {seconds:.0f} s |" for name, seconds in stage_seconds.items())
    header = f"""# lerobot-depth-wm demo report

Vanilla LeWM vs depth-regularized LeWM, trained on the built-in synthetic `field` domain (in-domain, stand-in
for the Aigen field robot) and evaluated on held-out `field` episodes, on `field_dusk` (appearance shift: the
same geometry, other textures, light and sky) and on `offroad` (geometry shift, stand-in for TartanGround).
Produced by `depth-wm demo{' --quick' if quick else ''}` with
configs/compare/demo.yaml. These are CPU-sized models trained for minutes on procedural scenes: the numbers
show that the pipeline measures what the paper measures, they are not the paper's results.

**Wall time of this run: {total_seconds / 60:.1f} min** on {cpu_description()}, {torch.get_num_threads()} torch threads,
training in {_training_dtypes(output_dir)} ({platform.platform()}).

| stage | wall time |
|---|---|
{stages}

"""
    body = _link_plots(eval_report.split("\n", 1)[1] if eval_report.startswith("# ") else eval_report, "eval/")
    path = output_dir / "report.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(header + body)
    tmp.replace(path)
    return path


def run_demo_pipeline(config: dict, quick: bool = False, log=print) -> Path:
    """Run the comparison (`depth-wm compare`), timing each stage; returns the demo report's path."""
    from lerobot_depth_wm.eval.compare import run_comparison

    t_start = time.perf_counter()
    stages: dict[str, float] = {}
    run_comparison(config, log=log, timings=stages)
    report = write_demo_report(Path(config["output_dir"]).absolute(), stages, time.perf_counter() - t_start, quick)
    log(f"[demo] done in {(time.perf_counter() - t_start) / 60:.1f} min: {report}")
    return report


# ------------------------------------------------------------------------------------------------ CLI
def configure_demo_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = __doc__.split("\n\n")[1].replace("\n", " ")
    parser.add_argument("--quick", action="store_true",
                        help="a ~4-minute smoke run: fewer, shorter episodes and training steps (the config's `quick:` block).")
    parser.add_argument("--output-dir", type=Path, default=None,
                        help="where everything is written (default: the config's output_dir, outputs/demo).")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                        help=f"the demo's compare config (default: {DEFAULT_CONFIG.relative_to(REPO_ROOT)}).")
    parser.add_argument("--fresh", action="store_true",
                        help="delete the output folder first instead of reusing finished stages.")


def run_demo(args: argparse.Namespace) -> int:
    from lerobot_depth_wm.common.safe_write import output_lock

    config = demo_config(args.config, args.quick, args.output_dir)
    output_dir = Path(config["output_dir"])
    with output_lock(output_dir, "--output-dir"):  # one demo per output folder at a time
        if args.fresh and output_dir.exists():
            print(f"[demo] --fresh: removing {output_dir}")
            shutil.rmtree(output_dir)
        run_demo_pipeline(config, quick=args.quick)
    return 0
