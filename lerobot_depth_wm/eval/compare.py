"""`depth-wm compare`: from raw logs (or converted datasets) to the paper's Table 1 in one command.

Steps, each skipped when its output already exists, so an interrupted comparison continues where it stopped:
  1. convert: datasets with a `convert:` block and no folder yet are converted (`dataset_conversion.convert`);
  2. train: one `lerobot-train` subprocess per variant (vanilla, depth-regularized, DINOv2 reference,
     ablations) and seed, all with the same base config and training arguments plus the variant's own
     arguments (and `--seed=<k>`); a run that reached its last step is reused, one interrupted after a
     checkpoint continues with `lerobot-train --resume=true`, one interrupted before any is started again;
  2b. with `curves:`, every saved checkpoint of each run is evaluated on held-out data (eval/curves.py) and
     `eval/<seed>/curves.png` (and `curves.png` at the root) plot them with the per-step training terms;
  3. export: each variant's last checkpoint is merged (`lerobot_depth_wm.deploy.export.merge_policy`: RepLinear
     branches folded into the base weights) and written with its processors to `<output_dir>/export/<variant>`;
  4. evaluate: `eval.suite.evaluate` on the in-domain validation and out-of-domain datasets; reused when an
     earlier run evaluated the same exports with the same settings (`eval/<seed>/compare_inputs.json`).
  5. with `seeds:`, aggregate (`eval.seeds`): across-seed means, t-intervals, paired differences against the
     baseline and the paper's-direction column, in `<output_dir>/report.md` and `<output_dir>/results.json`.

Without `seeds:` a run trains each variant once (the base config's seed) into `train/<variant>`, `export/
<variant>` and `eval/`. With `seeds: [0, 1, 2]` every seed k has its own `train/seed<k>/<variant>`,
`export/seed<k>/<variant>` and `eval/seed<k>/` (a full per-seed report), and the aggregate sits at the root.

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
    seeds: [0, 1, 2]                # optional: train + evaluate every variant once per seed, then aggregate
    extends: study_cpu.yaml         # optional: that config's sections, this file's replacing them whole
    paper_table:                    # optional: which datasets play the paper's Table 1 domains (eval/paper.py)
      in_domain: [field_val]        # the paper's Aigen-val rows
      out_of_domain: [offroad]      # the paper's TartanGround rows, repeated per dataset
      baseline: vanilla             # paired differences are taken against it (default vanilla)
      model: depth_reg              # the paper's model (default depth_reg)
    plan: {episodes: 20}            # optional: closed-loop goal reaching per variant (eval/plan_metric.py)
    curves:                         # optional: held-out learning curves from every checkpoint (--save_freq)
      datasets: [field_heldout, field_val]   # evaluate.datasets-style names
      probe_train: field_heldout    # the VO probe is fit on this dataset's training episodes
      vo_gap: 5                     # optional: the probe pairs frames t and t+5 (default 1)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

from lerobot_depth_wm.common.errors import ConfigError, DepthWMError
from lerobot_depth_wm.eval import seeds as seeds_mod
from lerobot_depth_wm.eval.suite import evaluate, options_from_dict

class CompareError(DepthWMError):
    """A step of `depth-wm compare` failed (training subprocess, export, missing dataset)."""


# ------------------------------------------------------------------------------------------------ config
def _read_yaml(path: Path, what: str) -> dict:
    if not path.is_file():
        raise ConfigError(f"{what} {path}: no such file. See configs/compare/*.yaml for examples.")
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from err
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level.")
    return config


def load_config(path: str | Path) -> dict:
    """A compare config; with `extends: OTHER.yaml` (relative to this file), OTHER's top-level sections with
    this file's replacing them whole (a study at another budget keeps its base's datasets and evaluation)."""
    path = Path(path)
    config = _read_yaml(path, "--config")
    base = config.pop("extends", None)
    if base is not None:
        parent = _read_yaml(path.parent / str(base), f"{path}: extends")
        if "extends" in parent:
            raise ConfigError(f"{path}: extends {base}, which extends another config; extend the base itself.")
        config = {**parent, **config}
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
    if "seeds" in config:
        seeds = config["seeds"]
        if (not isinstance(seeds, list) or not seeds or not all(isinstance(x, int) and not isinstance(x, bool) for x in seeds)
                or len(set(seeds)) != len(seeds)):
            raise ConfigError(f"{where}: `seeds` must be a non-empty list of distinct integers (e.g. [0, 1, 2]); got {seeds!r}.")
    curves = config.get("curves")
    if curves is not None:
        if not isinstance(curves, dict) or not curves.get("datasets") or curves.get("probe_train") not in curves["datasets"]:
            raise ConfigError(f"{where}: `curves` needs `datasets` (a list of dataset names) and `probe_train`, one "
                              f"of them; got {curves!r}.")
        for name in curves["datasets"]:
            if name not in datasets:
                raise ConfigError(f"{where}: curves.datasets entry {name!r} is not one of datasets {sorted(datasets)}.")
    table = config.get("paper_table")
    if table is not None:
        unknown = sorted(set(table) - set(PAPER_TABLE_KEYS))
        if unknown:
            raise ConfigError(f"{where}: paper_table has unknown key(s) {unknown}; known: {list(PAPER_TABLE_KEYS)}.")
        for key in ("in_domain", "out_of_domain"):
            for name in table.get(key, []):
                if name not in config["evaluate"]["datasets"]:
                    raise ConfigError(f"{where}: paper_table.{key} entry {name!r} is not one of evaluate.datasets "
                                      f"{config['evaluate']['datasets']}.")
        for key, default in (("baseline", "vanilla"), ("model", "depth_reg")):
            if table.get(key, default) not in config["variants"]:
                raise ConfigError(f"{where}: paper_table.{key} {table.get(key, default)!r} is not one of the variants "
                                  f"{sorted(config['variants'])}.")
    return config


PAPER_TABLE_KEYS = ("in_domain", "out_of_domain", "baseline", "model")


def seed_runs(config: dict) -> list[tuple[int | None, str]]:
    """(seed, sub-folder) of every training run of a variant: [(None, "")] without `seeds:`."""
    if "seeds" not in config:
        return [(None, "")]
    return [(s, f"seed{s}") for s in config["seeds"]]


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


def _lerobot_train() -> str:
    exe = Path(sys.executable).with_name("lerobot-train")
    return str(exe) if exe.exists() else "lerobot-train"


def lerobot_train_command(config: dict, variant: str, output_dir: Path, seed: int | None = None) -> list[str]:
    """The `lerobot-train` argv of one variant (base config + shared args + the variant's args [+ --seed])."""
    train = config["train"]
    spec = config["datasets"][train["dataset"]]
    cmd = [_lerobot_train()]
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
        cmd.append(f"--policy.dinov2_path={_random_dinov2_path(config, variant, seed)}")
    if seed is not None:
        cmd.append(f"--seed={seed}")
    return cmd


def _random_dinov2_path(config: dict, variant: str, seed: int | None = None) -> Path:
    return Path(config["output_dir"]).absolute() / "dinov2_random" / (f"seed{seed}" if seed is not None else "") / variant


def _write_random_dinov2(path: Path, settings: dict, seed: int | None) -> None:
    """A randomly initialised DINOv2 (CPU smoke runs without the pretrained weights); same code path.

    Its random weights come from the run's seed (0 without `seeds:`), so each seed has its own stand-in.
    """
    if (path / "config.json").is_file():
        return
    import torch
    from transformers import Dinov2Config, Dinov2Model

    torch.manual_seed(0 if seed is None else seed)
    Dinov2Model(Dinov2Config(**settings)).save_pretrained(path)


def last_checkpoint(train_dir: Path) -> Path | None:
    folder = train_dir / "checkpoints" / "last" / "pretrained_model"
    return folder if (folder / "model.safetensors").is_file() else None


def training_progress(train_dir: Path) -> tuple[int, int] | None:
    """(steps done at the last checkpoint, steps asked for) of a lerobot-train output_dir; None without one."""
    last = train_dir / "checkpoints" / "last"
    try:
        done = json.loads((last / "training_state" / "training_step.json").read_text())["step"]
        total = json.loads((last / "pretrained_model" / "train_config.json").read_text())["steps"]
    except (OSError, ValueError, KeyError):
        return None
    return int(done), int(total)


def finished_checkpoint(train_dir: Path) -> Path | None:
    """The last checkpoint when the run reached its final step, else None."""
    progress = training_progress(train_dir)
    return last_checkpoint(train_dir) if progress is not None and progress[0] >= progress[1] else None


def train_dir_of(config: dict, variant: str, seed: int | None = None) -> Path:
    return Path(config["output_dir"]).absolute() / "train" / (f"seed{seed}" if seed is not None else "") / variant


def train_variant(config: dict, variant: str, log=print, dry_run: bool = False, seed: int | None = None) -> Path:
    """Run lerobot-train for `variant` (at `seed`) to its last step; returns the final pretrained folder.

    A run that finished is reused; one interrupted after a checkpoint resumes from it (`--resume=true`, the
    checkpoint's own train_config.json); one interrupted before its first checkpoint starts again.
    """
    train_dir = train_dir_of(config, variant, seed)
    name = variant if seed is None else f"{variant} seed {seed}"
    done = finished_checkpoint(train_dir)
    if done is not None:
        log(f"[compare] {name}: reusing {done}")
        return done
    progress = training_progress(train_dir)
    if progress is not None:
        train_config = train_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
        cmd = [_lerobot_train(), "--resume=true", f"--config_path={train_config}"]
        log(f"[compare] resuming {name} at step {progress[0]} of {progress[1]}: {shlex.join(cmd)}")
    else:
        if train_dir.exists() and not dry_run:
            log(f"[compare] {name}: {train_dir} holds no checkpoint (interrupted before its first save): starting again")
            shutil.rmtree(train_dir)
        settings = (config["variants"][variant] or {}).get("dinov2_random")
        if settings is not None and not dry_run:
            _write_random_dinov2(_random_dinov2_path(config, variant, seed), settings, seed)
        cmd = lerobot_train_command(config, variant, train_dir, seed)
        log(f"[compare] training {name}: {shlex.join(cmd)}")
    if dry_run:
        return train_dir / "checkpoints" / "last" / "pretrained_model"
    train_dir.parent.mkdir(parents=True, exist_ok=True)
    log_file = train_dir.parent / f"{variant}.log"
    returncode, tail = _run_streaming(cmd, log_file, prefix=f"[{name}] ", append=progress is not None)
    if returncode != 0:
        raise CompareError(f"lerobot-train for variant {name!r} failed (exit {returncode}); full log {log_file}:\n{tail}")
    done = finished_checkpoint(train_dir)
    if done is None:
        raise CompareError(f"lerobot-train for {name!r} finished but wrote no final checkpoint under {train_dir}; "
                           "set save_freq.")
    return done


def _run_streaming(cmd: list[str], log_file: Path, prefix: str, tail_lines: int = 15, append: bool = False) -> tuple[int, str]:
    """Run `cmd`, writing its combined output to `log_file` and echoing LeRobot's progress lines live.

    lerobot-train logs one line per `log_freq` steps (loss terms, step time); those, and errors, are what a
    person watching wants to see. Returns the exit code and the last `tail_lines` lines.
    """
    lines: list[str] = []
    with log_file.open("a" if append else "w") as sink, subprocess.Popen(
        cmd, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
    ) as proc:
        try:
            for line in proc.stdout:
                sink.write(line)
                lines.append(line.rstrip("\n"))
                if any(word in line for word in ("step:", "Error", "ERROR", "Traceback", "Checkpoint")):
                    print(prefix + line.rstrip("\n"), flush=True)
        except BaseException:  # SIGTERM / Ctrl-C of compare: the training run stops too (its checkpoints stay)
            proc.terminate()
            raise
    return proc.returncode, "\n".join(lines[-tail_lines:])


def export_variant(checkpoint: Path, out: Path, log=print) -> Path:
    """Merged export of a variant (`lerobot_depth_wm.deploy.export.export_checkpoint`), reused when present."""
    if (out / "model.safetensors").is_file() and (out / "policy_preprocessor.json").is_file():
        return out
    from lerobot_depth_wm.deploy.export import export_checkpoint

    export_checkpoint(checkpoint, out, overwrite=True)
    log(f"[compare] exported {checkpoint} -> {out} (merged)")
    return out


def run_comparison(
    config: dict | str | Path,
    *,
    overwrite: bool = False,
    dry_run: bool = False,
    log=print,
    timings: dict[str, float] | None = None,
    only_variants: list[str] | None = None,
) -> dict | None:
    """Convert, train, export and evaluate every variant (per seed) of a compare config.

    Args:
        config: a parsed config mapping or the path of a YAML file (configs/compare/*.yaml).
        overwrite: evaluate again even where an earlier run evaluated the same exports with the same settings.
        dry_run: print the lerobot-train commands and stop (nothing is written).
        timings: when given, filled with the wall time of each stage in seconds, in order; a stage whose
            output an earlier run left is labelled "(reused from an earlier run)".
        only_variants: train and evaluate these variants alone (each seed's eval/ covers them; no across-seed
            report, whose paired differences need every variant).
    Returns:
        without `seeds:`, the evaluation results (eval/results.json); with `seeds:`, the across-seed
        aggregate (results.json at the output root, `eval.seeds.aggregate`).
    """
    config = load_config(config) if isinstance(config, (str, Path)) else validate_config(config)
    if only_variants is not None:
        config = dict(config, variants={v: s for v, s in config["variants"].items() if v in only_variants})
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
    per_seed: dict[int, dict] = {}
    results = None
    for seed, sub in seed_runs(config):
        label = "" if seed is None else f" seed {seed}"
        checkpoints = {
            v: stage(f"train {v}{label} (lerobot-train)", finished_checkpoint(train_dir_of(config, v, seed)) is not None,
                     lambda v=v: train_variant(config, v, log, dry_run, seed))
            for v in config["variants"]
        }
        if dry_run:
            continue
        eval_dir = out / "eval" / sub
        if config.get("curves"):
            stage(f"learning curves{label}", False, lambda: run_curves_of(config, seed, eval_dir, log))
        exports = stage(f"export merged{label}", False,
                        lambda: {v: export_variant(c, out / "export" / sub / v, log) for v, c in checkpoints.items()})
        inputs = evaluation_inputs(config, exports)
        results = None if overwrite else reusable_results(eval_dir, inputs)
        if results is not None:
            log(f"[compare] {eval_dir}: reusing the evaluation of these exports ({EVAL_INPUTS})")
            timings[f"evaluate{label} (reused from an earlier run)"] = 0.0
        else:
            results = stage(f"evaluate{label}", False,
                            lambda: evaluate_exports(config, exports, log, overwrite=True, eval_dir=eval_dir))
            if config.get("plan"):
                from lerobot_depth_wm.eval.plan_metric import run_plan_metric

                results["plan"] = stage(f"plan (closed loop){label}", False,
                                        lambda: run_plan_metric(config, exports, log, eval_dir=eval_dir))
            if config.get("curves"):
                _append_curves_to_report(eval_dir / "report.md", "curves.png")
            (eval_dir / EVAL_INPUTS).write_text(json.dumps(inputs, indent=2))  # last: marks the evaluation complete
        if seed is not None:
            per_seed[seed] = results
    if dry_run or not per_seed:
        return results
    if only_variants is not None:  # no paired differences without every variant
        log(f"[compare] trained and evaluated {list(config['variants'])} only: each seed's report is in "
            f"{out / 'eval'}; the across-seed report waits for a run with every variant")
        return per_seed
    agg = stage("aggregate seeds", False, lambda: aggregate_seeds(config, per_seed, log))
    if config.get("curves"):
        plot_all_curves(config, out / "curves.png", [s for s, _ in seed_runs(config)])
        _append_curves_to_report(out / "report.md", "curves.png")
    return agg


EVAL_INPUTS = "compare_inputs.json"
CURVES_INPUTS = "curves_inputs.json"


def evaluation_inputs(config: dict, exports: dict[str, Path]) -> dict:
    """What an evaluation's numbers depend on: the exported weights (SHA-256), the datasets and the settings."""
    from dataset_conversion.integrity import sha256_file

    return {
        "exports": {v: sha256_file(Path(p) / "model.safetensors") for v, p in exports.items()},
        "datasets": {n: _dataset_source(config["datasets"][n]) for n in config["evaluate"]["datasets"]},
        "evaluate": config["evaluate"],
        "plan": config.get("plan"),
    }


def reusable_results(eval_dir: Path, inputs: dict) -> dict | None:
    """An earlier run's results for the same inputs (with its plan results), or None."""
    try:
        if json.loads((eval_dir / EVAL_INPUTS).read_text()) != json.loads(json.dumps(inputs)):
            return None
        return read_results(eval_dir, bool(inputs.get("plan")))
    except (OSError, ValueError):
        return None


def read_results(eval_dir: Path, with_plan: bool) -> dict:
    """An evaluation folder's results.json, with its plan/results.json under "plan" when the study plans."""
    results = json.loads((eval_dir / "results.json").read_text())
    if with_plan:
        results["plan"] = json.loads((eval_dir / "plan" / "results.json").read_text())
    return results


def run_curves_of(config: dict, seed: int | None, eval_dir: Path, log=print) -> None:
    """Held-out learning curves of every variant at `seed` (eval/curves.py), skipped where already computed;
    then `eval_dir/curves.png`."""
    from lerobot_depth_wm.eval.curves import HELDOUT_FILE, checkpoint_steps, heldout_curves

    spec = config["curves"]
    datasets = {n: _dataset_source(config["datasets"][n]) for n in spec["datasets"]}
    options = options_from_dict({"probe_train": spec["probe_train"], "n_bootstrap": spec.get("n_bootstrap", 200),
                                 "vo_gap": spec.get("vo_gap", 1)})
    inputs = {"datasets": datasets, "probe_train": spec["probe_train"], "vo_gap": options.vo_gap,
              "n_bootstrap": options.n_bootstrap}
    for variant in config["variants"]:
        train_dir, out = train_dir_of(config, variant, seed), eval_dir / "curves" / variant
        steps = [s for s, _ in checkpoint_steps(train_dir)]
        try:  # reused only for the same checkpoints AND the same curves settings
            done = [r["step"] for r in json.loads((out / HELDOUT_FILE).read_text())["rows"]]
            same = json.loads((out / CURVES_INPUTS).read_text()) == json.loads(json.dumps(inputs))
        except (OSError, ValueError, KeyError):
            done, same = None, False
        if done == steps and same:
            continue
        log(f"[compare] learning curves of {variant}: checkpoints {steps} on {list(datasets)}")
        heldout_curves(train_dir, datasets, out, options)
        (out / CURVES_INPUTS).write_text(json.dumps(inputs, indent=2))  # last: marks these curves complete
    plot_all_curves(config, eval_dir / "curves.png", [seed])


def plot_all_curves(config: dict, path: Path, seeds: list[int | None], seeds_from: dict[int, Path] | None = None) -> Path:
    """curves.png: every variant (and seed) of the comparison, training terms and held-out checkpoints.

    `seeds_from` maps a seed to its collected folder (`<dir>/seed<k>`, scripts/collect_study.py's layout: held-out
    curves in `<dir>/seed<k>/curves/`, training curves in `<dir>/runs/seed<k>/`) where its output_dir is gone."""
    from lerobot_depth_wm.eval.curves import HELDOUT_FILE, plot_learning_curves, vo_references
    from lerobot_depth_wm.train.curves import CURVES_FILE, read_curves

    out = Path(config["output_dir"]).absolute()

    def files(seed: int | None, variant: str) -> tuple[Path, Path]:  # (training curves, held-out curves)
        if seed in (seeds_from or {}):
            folder = Path(seeds_from[seed])
            return folder.parent / "runs" / folder.name / f"{variant}.jsonl", folder / "curves" / variant / HELDOUT_FILE
        sub = "" if seed is None else f"seed{seed}"
        return train_dir_of(config, variant, seed) / CURVES_FILE, out / "eval" / sub / "curves" / variant / HELDOUT_FILE

    runs = {}
    for seed in seeds:
        for variant in config["variants"]:
            train_file, held = files(seed, variant)
            runs[variant + ("" if seed is None else f" s{seed}")] = {
                "train": read_curves(train_file) if train_file.is_file() else [],
                "heldout": json.loads(held.read_text())["rows"] if held.is_file() else [],
            }
    plot_dataset = [d for d in config["curves"]["datasets"] if d != config["curves"]["probe_train"]]
    dataset = plot_dataset[0] if plot_dataset else None
    heldout_files = [files(s, v)[1] for s in seeds for v in config["variants"]]
    refs = next((r for r in (vo_references(f, dataset) for f in heldout_files) if r), {})
    return plot_learning_curves(runs, path, dataset, refs)


def _append_curves_to_report(report: Path, image: str) -> None:
    if report.is_file() and f"]({image})" not in report.read_text():
        report.write_text(report.read_text().rstrip("\n") + f"\n\n## Learning curves\n\nTraining terms per step "
                          f"(curves.jsonl of each run) and every checkpoint on held-out data (eval/curves.py):\n\n"
                          f"![learning curves]({image})\n")


def aggregate_seeds(config: dict, per_seed: dict[int, dict], log=print,
                    seed_sources: dict[int, str] | None = None) -> dict:
    """The across-seed report (`eval.seeds`) at the output root: report.md + results.json."""
    table = config.get("paper_table") or {}
    out = Path(config["output_dir"]).absolute()
    agg = seeds_mod.write_aggregate(
        out, per_seed, baseline=table.get("baseline", "vanilla"), paper_model=table.get("model", "depth_reg"),
        domains={"in": list(table.get("in_domain", [])), "out": list(table.get("out_of_domain", []))},
        planned_seeds=list(config.get("seeds", sorted(per_seed))), seed_sources=seed_sources,
    )
    log(f"[compare] wrote {out / 'report.md'} (across seeds {sorted(per_seed)})")
    return agg


SEED_RECORD = "study_inputs.json"


def study_definition(config: dict) -> dict:
    """What a seed's numbers depend on apart from the seed itself: the datasets it is trained, evaluated and
    curved on, the training recipe (the config_path file's content) and arguments, the variants, and the
    evaluation, planning and curves settings. Two seeds with equal definitions belong to one study."""
    curves = config.get("curves") or {}
    used = sorted({config["train"]["dataset"], *config["evaluate"]["datasets"], *curves.get("datasets", [])})
    recipe = config["train"].get("config_path")
    return json.loads(json.dumps({
        "datasets": {name: config["datasets"][name] for name in used},
        "train": config["train"],
        "recipe": json.loads(Path(recipe).read_text()) if recipe else None,
        "variants": config["variants"],
        "evaluate": config["evaluate"],
        "plan": config.get("plan"),
        "curves": config.get("curves"),
    }))


def collected_seed(config: dict, folder: Path) -> dict | None:
    """A seed's results from a collected study folder (scripts/collect_study.py: `<folder>/study_inputs.json`,
    results.json and plan/results.json), or None where the folder holds no finished seed. Raises CompareError
    when the seed was run with another study definition: its numbers cannot be pooled with this config's."""
    record_file = folder / SEED_RECORD
    if not record_file.is_file():
        return None
    try:
        record = json.loads(record_file.read_text())
        study = record["study"]
        results = read_results(folder, bool(config.get("plan")))
    except (OSError, ValueError, KeyError) as exc:
        raise CompareError(f"{folder}: a collected seed needs {SEED_RECORD} (with `study`), results.json and, with "
                           f"`plan:`, plan/results.json; reading them failed: {exc}. Collect the seed again with "
                           "scripts/collect_study.py, or remove the folder.") from exc
    current = study_definition(config)
    differ = sorted(k for k in set(study) | set(current) if study.get(k) != current.get(k))
    if differ:
        raise CompareError(f"{record_file}: this seed was run with another study definition than the config's "
                           f"({', '.join(differ)} differ), so its numbers cannot be pooled with the others. Train it "
                           "again with this config, or point --seeds-from at a folder of the same study.")
    return results | {"collected": {k: v for k, v in record.items() if k != "study"}}


def _collected_source(folder: Path, results: dict) -> str:
    """How the report names a seed read from a collected folder: its results.json and the machine it trained on."""
    machine = results["collected"].get("machine")
    return str(folder / "results.json") + (f" (trained on {machine})" if machine else "")


def report_finished_seeds(config: dict, log=print, seeds_from: Path | None = None) -> dict:
    """The across-seed report of the seeds whose evaluation has finished; trains, exports and evaluates nothing.

    For a long study that is still running (or was interrupted): a seed counts when every variant's export is
    present and its evaluation is complete for those exact exports, datasets and settings (`reusable_results`).
    With `seeds_from` (a folder written by scripts/collect_study.py), a seed not finished under the output_dir
    is read from `<seeds_from>/seed<k>/` when it was run with the same study definition (`collected_seed`): a
    study longer than the life of one machine's outputs pools seeds trained at different times.
    The report names the seeds still missing. Writes only report.md, results.json and curves.png at the output
    root, each atomically, so it may run beside the `depth-wm compare` that is training the other seeds.
    """
    if "seeds" not in config:
        raise CompareError("--report-only aggregates seeds, and this compare config has no `seeds:`; "
                           f"its report is {Path(config['output_dir']) / 'eval' / 'report.md'}")
    out = Path(config["output_dir"]).absolute()
    per_seed: dict[int, dict] = {}
    collected: dict[int, Path] = {}  # seed -> its folder under seeds_from, for the seeds read from there
    for seed, sub in seed_runs(config):
        exports = {v: out / "export" / sub / v for v in config["variants"]}
        if all((p / "model.safetensors").is_file() for p in exports.values()):
            results = reusable_results(out / "eval" / sub, evaluation_inputs(config, exports))
            if results is not None:
                per_seed[seed] = results
                continue
        if seeds_from is not None and (results := collected_seed(config, Path(seeds_from) / sub)) is not None:
            per_seed[seed], collected[seed] = results, Path(seeds_from) / sub
    if not per_seed:
        where = out / "eval" if seeds_from is None else f"{out / 'eval'} or {seeds_from}"
        raise CompareError(f"no seed of {config['seeds']} has a finished evaluation under {where}; "
                           "run `depth-wm compare` with this config first (it resumes where it stopped)")
    sources = {seed: _collected_source(folder, per_seed[seed]) for seed, folder in collected.items()}
    log(f"[compare] seeds with a finished evaluation: {sorted(per_seed)} of {config['seeds']}"
        + (f" ({', '.join(f'seed {s} from {src}' for s, src in sources.items())})" if sources else ""))
    agg = aggregate_seeds(config, per_seed, log, seed_sources=sources)
    if config.get("curves"):
        plot_all_curves(config, out / "curves.png", sorted(per_seed), collected)
        _append_curves_to_report(out / "report.md", "curves.png")
    return agg


def evaluate_exports(config: dict, exports: dict[str, Path], log=print, *, overwrite: bool = True,
                     eval_dir: Path | None = None) -> dict:
    """Evaluate the exported variants on the config's `evaluate.datasets`; writes `eval_dir` (`<output_dir>/eval/`)."""
    out = Path(config["output_dir"]).absolute()
    eval_dir = eval_dir or out / "eval"
    ev = config["evaluate"]
    datasets = {name: _dataset_source(config["datasets"][name]) for name in ev["datasets"]}
    options = options_from_dict(ev.get("options", {}))
    log(f"[compare] evaluating {list(exports)} on {list(datasets)}")
    results = evaluate({v: str(p) for v, p in exports.items()}, datasets, eval_dir, options, overwrite=overwrite)
    log(f"[compare] wrote {eval_dir / 'report.md'}")
    return results


# ------------------------------------------------------------------------------------------------ CLI
def configure_compare_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Train the variants of a comparison (vanilla LeWM, depth-regularized, DINOv2 reference, ablations) with "
        "lerobot-train, export them merged, and evaluate them in-domain and out-of-domain: one command from "
        "logs to the paper's Table 1. Finished steps are reused when re-run: a finished training, its export "
        "and its evaluation (same weights, datasets and settings); an interrupted training resumes from its last "
        "checkpoint. With `seeds: [0, 1, 2]` in the "
        "config every variant is trained and evaluated once per seed (lerobot-train --seed; train/, export/ "
        "and eval/ get a seed<k>/ level each) and report.md + results.json at the output root give, per "
        "variant, the across-seed mean with a Student-t interval over seeds, the paired (by seed) difference "
        "to the baseline with its interval, and for each row of the paper's Table 1 whether the paper's "
        "direction is reproduced (yes: the interval excludes 0 on the paper's side; no: on the other side; "
        "else inconclusive). `paper_table:` maps the paper's in-domain / out-of-domain rows to datasets."
    )
    parser.add_argument("--config", required=True, help="compare config YAML (see configs/compare/).")
    parser.add_argument("--dry-run", action="store_true", help="print the lerobot-train commands and exit.")
    parser.add_argument("--re-evaluate", action="store_true",
                        help="evaluate again even where an earlier run evaluated the same exports with the same "
                             "settings (finished trainings are still reused).")
    parser.add_argument("--report-only", action="store_true",
                        help="write the across-seed report.md / results.json / curves.png from the seeds whose "
                             "evaluation has finished, naming the seeds still missing; trains and evaluates "
                             "nothing, so it can run while another `depth-wm compare` trains the other seeds.")
    parser.add_argument("--only-seeds", type=int, nargs="+", metavar="K",
                        help="train and evaluate only these of the config's seeds (e.g. the one a collected study "
                             "still lacks); its report then covers them alone, and --report-only --seeds-from "
                             "pools them with the others.")
    parser.add_argument("--seeds-from", type=Path, metavar="DIR",
                        help="with --report-only: a study folder written by scripts/collect_study.py (e.g. "
                             "docs/results/study_cpu); a seed not finished under the output_dir is read from "
                             "DIR/seed<k>/ if it was run with the same study definition (DIR/seed<k>/"
                             f"{SEED_RECORD}), so seeds trained on other machines or in other sessions are pooled.")
    parser.add_argument("--only-variants", nargs="+", metavar="NAME",
                        help="train and evaluate only these of the config's variants (e.g. the baseline of a long "
                             "budget first, so that its evaluation lands before the other trainings); each seed's "
                             "eval/ then covers them alone, the across-seed report at the root is not written, and "
                             "a later run with every variant reuses their trainings.")


def run_compare(args: argparse.Namespace) -> int:
    from lerobot_depth_wm.common.safe_write import output_lock

    config = load_config(args.config)
    if args.only_seeds is not None:
        if "seeds" not in config or not set(args.only_seeds) <= set(config["seeds"]):
            raise CompareError(f"--only-seeds {' '.join(map(str, args.only_seeds))}: {args.config} plans seeds "
                               f"{config.get('seeds', 'none (no `seeds:`)')}; name some of those.")
        if args.report_only:
            raise CompareError("--only-seeds picks seeds to train; --report-only reports every planned seed that finished.")
        config = dict(config, seeds=[s for s in config["seeds"] if s in args.only_seeds])
    if args.only_variants is not None:
        unknown = [v for v in args.only_variants if v not in config["variants"]]
        if unknown:
            raise CompareError(f"--only-variants {' '.join(unknown)}: {args.config} plans variants "
                               f"{sorted(config['variants'])}; name some of those.")
        if args.report_only:
            raise CompareError("--only-variants picks variants to train; --report-only reports every variant.")
    if args.seeds_from is not None and not args.report_only:
        raise CompareError("--seeds-from only pools finished seeds into a report: use it with --report-only.")
    if args.report_only:  # a reader: it writes only the root report files, atomically, and takes no lock
        report_finished_seeds(config, seeds_from=args.seeds_from)
        return 0
    with contextlib.nullcontext() if args.dry_run else output_lock(config["output_dir"], "output_dir"):  # one per output_dir
        run_comparison(config, dry_run=args.dry_run, overwrite=args.re_evaluate, only_variants=args.only_variants)
    return 0
