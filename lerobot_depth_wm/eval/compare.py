"""`depth-wm compare`: from raw logs (or converted datasets) to the paper's Table 1 in one command.

Steps, each skipped when its output already exists (re-running a finished comparison only re-evaluates):
  1. convert: datasets with a `convert:` block and no folder yet are converted (`dataset_conversion.convert`);
  2. train: one `lerobot-train` subprocess per variant (vanilla, depth-regularized, DINOv2 reference,
     ablations), all with the same base config and training arguments plus the variant's own arguments;
  3. export: each variant's last checkpoint is merged (`lerobot_depth_wm.export.merge_policy`: RepLinear
     branches folded into the base weights) and written with its processors to `<output_dir>/export/<variant>`;
  4. evaluate: `eval.suite.evaluate` on the in-domain validation and out-of-domain datasets.

Config (YAML; relative paths are relative to the working directory):
    output_dir: outputs/compare_cpu
    datasets:                       # name -> {root | repo_id [+ revision]} [+ convert]
      field: {root: ..., repo_id: local/field, convert: {source: synthetic, val_episodes: 2, image_size: 64,
              synthetic: {domain: field, n_episodes: 8, n_frames: 80, image_size: 64, seed: 0}}}
      field_val: {root: ..._val}    # written by field's conversion (val_episodes)
    train: {dataset: field, config_path: configs/depth_lewm_cpu.json, args: [--steps=100]}
    variants:                       # name -> {args: [...lerobot-train overrides], dinov2_random: {...}}
      vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
      depth_reg: {args: []}
    evaluate: {datasets: [field_val, offroad], options: {metrics: [...], rollout: {horizons: [10, 20]}}}
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import yaml

from lerobot_depth_wm.errors import ConfigError, DepthWMError
from lerobot_depth_wm.eval.suite import evaluate, options_from_dict

class CompareError(DepthWMError):
    """A step of `depth-wm compare` failed (training subprocess, export, missing dataset)."""


# ------------------------------------------------------------------------------------------------ config
def load_config(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--config {path}: no such file. See configs/compare/*.yaml for examples.")
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from err
    return validate_config(config, str(path))


def validate_config(config: dict, where: str = "compare config") -> dict:
    if not isinstance(config, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level.")
    for key in ("output_dir", "datasets", "train", "variants", "evaluate"):
        if key not in config:
            raise ConfigError(f"{where}: missing `{key}` (see the docstring of lerobot_depth_wm/eval/compare.py).")
    datasets = config["datasets"]
    for name, spec in datasets.items():
        if not isinstance(spec, dict) or not ({"root", "repo_id"} & set(spec)):
            raise ConfigError(f"{where}: datasets.{name} needs `root` (a folder) and/or `repo_id` (Hub).")
    train = config["train"]
    if train.get("dataset") not in datasets:
        raise ConfigError(f"{where}: train.dataset {train.get('dataset')!r} is not one of datasets {sorted(datasets)}.")
    if not config["variants"]:
        raise ConfigError(f"{where}: `variants` is empty; list at least one (e.g. vanilla, depth_reg).")
    for name in config["evaluate"].get("datasets", []):
        if name not in datasets:
            raise ConfigError(f"{where}: evaluate.datasets entry {name!r} is not one of datasets {sorted(datasets)}.")
    if len(config["evaluate"].get("datasets", [])) < 1:
        raise ConfigError(f"{where}: evaluate.datasets must name at least one dataset.")
    return config


def _dataset_source(spec: dict) -> str:
    """The `PATH_OR_REPO[@REV]` of a dataset entry for `evaluate` (a local folder wins when it exists)."""
    if spec.get("root") and Path(spec["root"]).exists():
        return str(Path(spec["root"]).absolute())
    if spec.get("repo_id"):
        return spec["repo_id"] + (f"@{spec['revision']}" if spec.get("revision") else "")
    raise CompareError(f"Dataset folder {spec['root']} does not exist and the entry has no repo_id.")


# ------------------------------------------------------------------------------------------------ steps
def convert_datasets(config: dict, log=print) -> None:
    """Convert every dataset that has a `convert:` block and no folder yet."""
    for name, spec in config["datasets"].items():
        conv = spec.get("convert")
        if not conv or Path(spec["root"]).exists():
            continue
        from dataset_conversion.convert import convert

        conv = dict(conv)
        source = conv.pop("source")
        input_path = conv.pop("input", None)
        log(f"[compare] converting {name}: {source} -> {spec['root']}")
        convert(source, input_path, spec.get("repo_id", f"local/{name}"), spec["root"], **conv)


def lerobot_train_command(config: dict, variant: str, output_dir: Path) -> list[str]:
    """The `lerobot-train` argv of one variant (base config + shared args + the variant's args)."""
    train = config["train"]
    spec = config["datasets"][train["dataset"]]
    exe = Path(sys.executable).with_name("lerobot-train")
    cmd = [str(exe) if exe.exists() else "lerobot-train"]
    if train.get("config_path"):
        cmd.append(f"--config_path={train['config_path']}")
    if spec.get("root") and (Path(spec["root"]).exists() or spec.get("convert")):
        root = Path(spec["root"]).absolute()
        cmd += [f"--dataset.repo_id={spec.get('repo_id', 'local/' + train['dataset'])}", f"--dataset.root={root}"]
    else:
        cmd.append(f"--dataset.repo_id={spec['repo_id']}")
        if spec.get("revision"):
            cmd.append(f"--dataset.revision={spec['revision']}")
    cmd += ["--dataset.video_backend=pyav", "--policy.push_to_hub=false", f"--output_dir={output_dir}",
            f"--job_name={variant}"]
    cmd += [str(a) for a in train.get("args", [])]
    cmd += [str(a) for a in (config["variants"][variant] or {}).get("args", [])]
    dinov2 = (config["variants"][variant] or {}).get("dinov2_random")
    if dinov2 is not None:
        cmd.append(f"--policy.dinov2_path={_random_dinov2_path(config, variant)}")
    return cmd


def _random_dinov2_path(config: dict, variant: str) -> Path:
    return Path(config["output_dir"]).absolute() / "dinov2_random" / variant


def _write_random_dinov2(path: Path, settings: dict) -> None:
    """A randomly initialised DINOv2 (CPU smoke runs without the pretrained weights); same code path."""
    if (path / "config.json").is_file():
        return
    from transformers import Dinov2Config, Dinov2Model

    Dinov2Model(Dinov2Config(**settings)).save_pretrained(path)


def last_checkpoint(train_dir: Path) -> Path | None:
    folder = train_dir / "checkpoints" / "last" / "pretrained_model"
    return folder if (folder / "model.safetensors").is_file() else None


def train_variant(config: dict, variant: str, log=print, dry_run: bool = False) -> Path:
    """Run lerobot-train for `variant` unless its last checkpoint exists; returns the pretrained folder."""
    train_dir = Path(config["output_dir"]).absolute() / "train" / variant
    done = last_checkpoint(train_dir)
    if done is not None:
        log(f"[compare] {variant}: reusing {done}")
        return done
    if train_dir.exists():
        raise CompareError(
            f"{train_dir} exists without a finished checkpoint (an interrupted run?). Delete it to retrain, or "
            f"resume it with `lerobot-train --resume=true --config_path={train_dir}/checkpoints/last/pretrained_model/"
            "train_config.json` and re-run compare."
        )
    settings = (config["variants"][variant] or {}).get("dinov2_random")
    if settings is not None and not dry_run:
        _write_random_dinov2(_random_dinov2_path(config, variant), settings)
    cmd = lerobot_train_command(config, variant, train_dir)
    log(f"[compare] training {variant}: {shlex.join(cmd)}")
    if dry_run:
        return train_dir / "checkpoints" / "last" / "pretrained_model"
    train_dir.parent.mkdir(parents=True, exist_ok=True)
    log_file = train_dir.parent / f"{variant}.log"
    returncode, tail = _run_streaming(cmd, log_file, prefix=f"[{variant}] ")
    if returncode != 0:
        raise CompareError(f"lerobot-train for variant {variant!r} failed (exit {returncode}); full log {log_file}:\n{tail}")
    done = last_checkpoint(train_dir)
    if done is None:
        raise CompareError(f"lerobot-train for {variant!r} finished but wrote no checkpoint under {train_dir}; set save_freq.")
    return done


def _run_streaming(cmd: list[str], log_file: Path, prefix: str, tail_lines: int = 15) -> tuple[int, str]:
    """Run `cmd`, writing its combined output to `log_file` and echoing LeRobot's progress lines live.

    lerobot-train logs one line per `log_freq` steps (loss terms, step time); those, and errors, are what a
    person watching wants to see. Returns the exit code and the last `tail_lines` lines.
    """
    lines: list[str] = []
    with log_file.open("w") as sink, subprocess.Popen(
        cmd, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    ) as proc:
        for line in proc.stdout:
            sink.write(line)
            lines.append(line.rstrip("\n"))
            if any(word in line for word in ("step:", "Error", "ERROR", "Traceback", "Checkpoint")):
                print(prefix + line.rstrip("\n"), flush=True)
    return proc.returncode, "\n".join(lines[-tail_lines:])


def export_variant(checkpoint: Path, out: Path, log=print) -> Path:
    """Merged export of a variant (`lerobot_depth_wm.export.export_checkpoint`), reused when present."""
    if (out / "model.safetensors").is_file() and (out / "policy_preprocessor.json").is_file():
        return out
    from lerobot_depth_wm.export import export_checkpoint

    export_checkpoint(checkpoint, out, overwrite=True)
    log(f"[compare] exported {checkpoint} -> {out} (merged)")
    return out


def run_comparison(
    config: dict | str | Path,
    *,
    overwrite: bool = True,
    dry_run: bool = False,
    log=print,
    timings: dict[str, float] | None = None,
) -> dict | None:
    """Convert, train, export and evaluate every variant of a compare config; returns the eval results.

    Args:
        config: a parsed config mapping or the path of a YAML file (configs/compare/*.yaml).
        overwrite: replace `<output_dir>/eval/results.json` from an earlier run.
        dry_run: print the lerobot-train commands and stop (nothing is written).
        timings: when given, filled with the wall time of each stage in seconds, in order; a stage whose
            output an earlier run left is labelled "(reused from an earlier run)".
    """
    config = load_config(config) if isinstance(config, (str, Path)) else validate_config(config)
    out = Path(config["output_dir"]).absolute()
    timings = {} if timings is None else timings

    def stage(name: str, reused: bool, fn):
        t = time.perf_counter()
        value = fn()
        timings[name + (" (reused from an earlier run)" if reused else "")] = time.perf_counter() - t
        return value

    if not dry_run:
        converted = all(Path(spec["root"]).exists() for spec in config["datasets"].values() if spec.get("root"))
        stage("render + convert datasets", converted, lambda: convert_datasets(config, log))
    checkpoints = {
        v: stage(f"train {v} (lerobot-train)", last_checkpoint(out / "train" / v) is not None,
                 lambda v=v: train_variant(config, v, log, dry_run))
        for v in config["variants"]
    }
    if dry_run:
        return None
    exports = stage("export merged", False,
                    lambda: {v: export_variant(c, out / "export" / v, log) for v, c in checkpoints.items()})
    return stage("evaluate", False, lambda: evaluate_exports(config, exports, log, overwrite=overwrite))


def evaluate_exports(config: dict, exports: dict[str, Path], log=print, *, overwrite: bool = True) -> dict:
    """Evaluate the exported variants on the config's `evaluate.datasets`; writes `<output_dir>/eval/`."""
    out = Path(config["output_dir"]).absolute()
    ev = config["evaluate"]
    datasets = {name: _dataset_source(config["datasets"][name]) for name in ev["datasets"]}
    options = options_from_dict(ev.get("options", {}))
    log(f"[compare] evaluating {list(exports)} on {list(datasets)}")
    results = evaluate({v: str(p) for v, p in exports.items()}, datasets, out / "eval", options, overwrite=overwrite)
    log(f"[compare] wrote {out / 'eval' / 'report.md'}")
    return results


# ------------------------------------------------------------------------------------------------ CLI
def configure_compare_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Train the variants of a comparison (vanilla LeWM, depth-regularized, DINOv2 reference, ablations) with "
        "lerobot-train, export them merged, and evaluate them in-domain and out-of-domain: one command from "
        "logs to the paper's Table 1. Finished steps are reused when re-run."
    )
    parser.add_argument("--config", required=True, help="compare config YAML (see configs/compare/).")
    parser.add_argument("--dry-run", action="store_true", help="print the lerobot-train commands and exit.")


def run_compare(args: argparse.Namespace) -> int:
    run_comparison(args.config, dry_run=args.dry_run)
    return 0
