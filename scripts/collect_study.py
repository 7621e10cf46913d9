"""Copy a `depth-wm compare` study's reports, curves and timings from its output_dir into a docs folder.

    python scripts/collect_study.py --config configs/compare/study_cpu.yaml outputs/study_cpu docs/results/study_cpu
    python scripts/collect_study.py --config configs/compare/scaling_900.yaml outputs/scaling/steps900 \
        docs/results/scaling/steps900_depth_reg --only-seeds 0 --only-variants depth_reg

What is copied (weights, datasets and checkpoints are not):
  - report.md, results.json, curves.png at the root (the across-seed report; `--report-only` writes a partial one);
  - per seed: eval/seed<k>/report.md, results.json, curves.png, plan/results.json, every variant's held-out
    learning curves (curves/<variant>/heldout_curves.json), and the PNG plots of the first seed only;
  - per finished seed (its evaluation complete): seed<k>/study_inputs.json, the config's study definition
    (`eval.compare.study_definition`), the exports' SHA-256, the machine and the code's commit, so that
    `depth-wm compare --report-only --seeds-from <dest>` can pool the seed once the output_dir is gone;
  - per seed and variant: the training curves (train/seed<k>/<variant>/curves.jsonl -> runs/seed<k>/<variant>.jsonl),
    and the machine each was trained on (runs/machines.json; runs collected earlier keep theirs);
  - with --only-seeds / --only-variants (what `depth-wm compare` was run with), only those seeds' evaluations and
    those variants' curves and training runs, and not the across-seed report at the root: an output_dir that
    trains a budget one model per session also holds the other models' runs, finished or not;
  - timings.md: the minutes each training in <dest>/runs took, from the wall clock of its curves.jsonl
    (a pause longer than MAX_STEP_S between two logged steps, or a step logged again, is an interruption: the
    pause is not counted, and steps trained twice count once), with its machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
from pathlib import Path

from lerobot_depth_wm.eval.compare import EVAL_INPUTS, SEED_RECORD, load_config, study_definition
from lerobot_depth_wm.common.precision import cpu_description

MAX_STEP_S = 300.0  # longer than any step: a gap this long is the run being stopped and resumed later


def training_minutes(curves: Path) -> tuple[float, int, int]:
    """(minutes of training, steps, interruptions) from a curves.jsonl's wall clock.

    A resumed run logs the steps after its checkpoint again; each step's time is that of its last logging
    (the run whose weights were kept), the first step after a resume (start-up included) counts at the median.
    """
    rows = [json.loads(line) for line in curves.read_text().splitlines() if line.strip()]
    step_s: dict[int, float | None] = {}
    stops = 0
    for prev, row in zip([None, *rows], rows):
        gap = None if prev is None else row["wall_s"] - prev["wall_s"]
        resumed = prev is not None and (row["step"] != prev["step"] + 1 or gap > MAX_STEP_S)
        stops += resumed
        step_s[row["step"]] = None if prev is None or resumed else gap
    known = sorted(v for v in step_s.values() if v is not None)
    median = known[len(known) // 2] if known else 0.0
    return sum(median if v is None else v for v in step_s.values()) / 60.0, len(step_s), stops


def copy(src: Path, dst: Path) -> None:
    if src.is_file():
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)


def this_machine() -> str:
    return cpu_description()


def code_commit() -> str | None:
    proc = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).parent)
    return proc.stdout.strip() if proc.returncode == 0 and proc.stdout.strip() else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", required=True, type=Path,
                        help="the compare config that made the study: its study definition is recorded with every "
                             "finished seed (seed<k>/study_inputs.json)")
    parser.add_argument("study", type=Path, help="the compare config's output_dir (e.g. outputs/study_cpu)")
    parser.add_argument("dest", type=Path, help="where the copies go (e.g. docs/results/study_cpu)")
    parser.add_argument("--only-seeds", type=int, nargs="+", metavar="K",
                        help="collect only these seeds (as `depth-wm compare --only-seeds`)")
    parser.add_argument("--only-variants", nargs="+", metavar="NAME",
                        help="collect only these variants' held-out curves and training runs (as `depth-wm compare "
                             "--only-variants`)")
    args = parser.parse_args()
    if not (args.study / "train").is_dir():
        parser.error(f"{args.study} holds no train/ folder: is it a `depth-wm compare` output_dir?")
    study = study_definition(load_config(args.config))
    unknown = sorted(set(args.only_variants or []) - set(study["variants"]))
    if unknown:
        parser.error(f"--only-variants {unknown}: not variants of {args.config} ({sorted(study['variants'])})")
    wanted_seed = (lambda name: True) if not args.only_seeds else (lambda name: name in {f"seed{k}" for k in args.only_seeds})
    wanted_variant = (lambda name: True) if not args.only_variants else (lambda name: name in args.only_variants)
    machine = this_machine()
    seeds = sorted(p.name for p in (args.study / "eval").glob("seed*") if p.is_dir() and wanted_seed(p.name)) \
        if (args.study / "eval").is_dir() else []
    for seed in seeds:  # refuse before copying anything: a narrower evaluation must not replace a wider one
        src, dst = args.study / "eval" / seed / "results.json", args.dest / seed / "results.json"
        if src.is_file() and dst.is_file():
            lost = sorted(set(json.loads(dst.read_text())["models"]) - set(json.loads(src.read_text())["models"]))
            if lost:
                parser.error(f"{dst} holds models {lost} that {src} lacks (an evaluation of fewer variants, e.g. "
                             f"`compare --only-variants`); collecting it there would drop them. Collect it into "
                             f"another folder: collect_scaling.py reads several folders per budget.")
    if not (args.only_seeds or args.only_variants):  # the across-seed report is the whole study's
        for name in ("report.md", "results.json", "curves.png"):
            copy(args.study / name, args.dest / name)
    for i, seed in enumerate(seeds):
        src, dst = args.study / "eval" / seed, args.dest / seed
        for name in ("report.md", "results.json", "curves.png", "plan/results.json"):
            copy(src / name, dst / name)
        for held in sorted(src.glob("curves/*/heldout_curves.json")):
            if wanted_variant(held.parent.name):
                copy(held, dst / "curves" / held.parent.name / held.name)
        if i == 0:
            for png in sorted(src.glob("*.png")):
                copy(png, dst / png.name)
        if (src / EVAL_INPUTS).is_file():  # written last by compare: this seed's evaluation is complete
            exports = json.loads((src / EVAL_INPUTS).read_text())["exports"]
            missing = sorted(set(study["variants"]) - set(exports))
            if missing:  # a `compare --only-variants` evaluation: not a whole seed of this study, so not poolable
                print(f"{src}: evaluated {sorted(exports)} only (not {missing}); {dst / SEED_RECORD} not written, "
                      f"so this seed is not pooled with whole ones")
                (dst / SEED_RECORD).unlink(missing_ok=True)
            else:
                record = {"study": study, "exports": exports, "machine": machine, "commit": code_commit()}
                (dst / SEED_RECORD).write_text(json.dumps(record, indent=2) + "\n")
    machines_file = args.dest / "runs" / "machines.json"
    machines = json.loads(machines_file.read_text()) if machines_file.is_file() else {}
    for run in sorted((args.study / "train").glob("seed*/*/curves.jsonl")):
        seed, variant = run.parent.parent.name, run.parent.name
        if not (wanted_seed(seed) and wanted_variant(variant)):
            continue
        copy(run, args.dest / "runs" / seed / f"{variant}.jsonl")
        machines[f"{seed}/{variant}"] = machine
    if machines:
        machines_file.parent.mkdir(parents=True, exist_ok=True)
        machines_file.write_text(json.dumps(dict(sorted(machines.items())), indent=2) + "\n")
    rows = []
    for run in sorted((args.dest / "runs").glob("seed*/*.jsonl")):
        seed, variant = run.parent.name, run.stem
        minutes, steps, stops = training_minutes(run)
        rows.append(f"| {seed} | {variant} | {steps} | {minutes:.1f} | {stops} | {machines.get(f'{seed}/{variant}', '?')} |")
    timings = ["# Training time per model", "",
               "Minutes from each run's curves.jsonl wall clock; where the study was stopped and resumed "
               "(interruptions), the pause is not counted and steps trained twice count once. No GPU.", "",
               "| seed | variant | steps | minutes | interruptions | machine |", "|---|---|---|---|---|---|", *rows, ""]
    args.dest.mkdir(parents=True, exist_ok=True)
    (args.dest / "timings.md").write_text("\n".join(timings))
    print(f"copied {args.study} -> {args.dest} ({len(seeds)} evaluated seeds, {len(rows)} training runs)")


if __name__ == "__main__":
    main()
