"""Teacher agreement of trained models on held-out datasets (lerobot_depth_wm/eval/teacher_agreement.py).

    python scripts/teacher_agreement.py --policy vanilla=outputs/scaling/steps900/export/seed0/vanilla \
        --policy depth_reg=outputs/scaling/steps900/export/seed0/depth_reg \
        --dataset field_val=outputs/study_cpu/data/field_val --out docs/results/scaling/teacher_agreement

For every (model, dataset): the mean cos of each frame's RGB latent and its depth teacher's latent (1 - the
training's depth_loss), the same for mismatched frames, each latent's rank, between-episode share and VO skill,
and how much the teacher's input (each model's own depth rendering) changes from frame to frame. Writes
OUT/teacher_agreement.json and OUT/teacher_agreement.md. A model trained without the depth term (vanilla) is
measured with its config's depth rendering all the same: what the teacher would say to it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from tqdm import tqdm

from lerobot_depth_wm.common.errors import DepthWMError
from lerobot_depth_wm.common.precision import cpu_description
from lerobot_depth_wm.eval import teacher_agreement as ta
from lerobot_depth_wm.eval import vo_probe
from lerobot_depth_wm.eval.data import load_dataset, load_policy, parse_source


def _fmt(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def table(results: dict) -> str:
    lines = ["| model | dataset | cos(RGB, teacher) | cos, mismatched frames | rank RGB / teacher | share RGB / teacher "
             "| VO skill RGB / teacher | view std RGB / teacher |", "|---|---|---|---|---|---|---|---|"]
    for model, per_dataset in results["models"].items():
        for name, r in per_dataset.items():
            views = results["views"][name]
            lines.append(
                f"| {model} | {name} | {_fmt(r['cos'])} | {_fmt(r['cos_shuffled'])} "
                f"| {_fmt(r['rgb']['rank'], 2)} / {_fmt(r['teacher']['rank'], 2)} "
                f"| {_fmt(r['rgb']['share'])} / {_fmt(r['teacher']['share'])} "
                f"| {_fmt(r['rgb']['vo_skill'].get('value'))} / {_fmt(r['teacher']['vo_skill'].get('value'))} "
                f"| {_fmt(views['rgb_std'])} / {_fmt(r['teacher_view']['std'])} "
                f"({r['teacher_view']['cutoff_m']:g} m) |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", action="append", required=True, metavar="NAME=PATH",
                        help="a pretrained folder (depth-wm export, or a lerobot-train checkpoint step) (repeat)")
    parser.add_argument("--dataset", action="append", required=True, metavar="NAME=PATH",
                        help="a LeRobotDataset folder with the depth map (repeat)")
    parser.add_argument("--train-data", metavar="NAME",
                        help="the --dataset the models trained on (the study's: field): both views' BatchNorm "
                             "statistics come from it, and the VO probes are fit on its training episodes and "
                             "scored on the others; default: each dataset its own statistics and probe")
    parser.add_argument("--depth-cutoff-m", type=float, metavar="M",
                        help="render the teacher's depth view at this cutoff instead of each model's own (what the "
                             "teacher would hold at another cutoff; the models still saw their own in training)")
    parser.add_argument("--gap", type=int, default=5, help="VO probe frame gap (the study's: 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the frame mismatch and the probe's episode split")
    parser.add_argument("--out", type=Path, required=True, help="folder for teacher_agreement.json / .md")
    args = parser.parse_args(argv)
    if args.depth_cutoff_m is not None and not args.depth_cutoff_m > 0:
        parser.error(f"--depth-cutoff-m {args.depth_cutoff_m}: a cutoff is a distance in metres > 0")
    names = [spec.partition("=")[0] for spec in args.dataset]
    if args.train_data and args.train_data not in names:
        parser.error(f"--train-data {args.train_data!r} is not one of the --dataset names {names}")
    models = [load_policy(parse_source(spec, what="--policy"), device="cpu") for spec in args.policy]
    if args.depth_cutoff_m is not None:
        for model in models:
            model.policy.config.depth_cutoff_m = args.depth_cutoff_m
    datasets = [load_dataset(parse_source(spec, what="--dataset")) for spec in args.dataset]
    datasets.sort(key=lambda d: d.name != args.train_data)  # the training data first: its statistics serve the rest
    results = {"cpu": cpu_description(), "gap": args.gap, "train_data": args.train_data, "seed": args.seed,
               "depth_cutoff_m": args.depth_cutoff_m or "each model's own",
               "models": {m.name: {} for m in models}, "views": {}}
    splits = {m.name: {"rgb": {}, "teacher": {}} for m in models}
    stats: dict[str, dict | None] = {m.name: None for m in models}
    for data in datasets:
        views = {}  # each depth rendering (key, cutoff, unit, polarity) read once per dataset
        for model in tqdm(models, desc=f"teacher agreement on {data.name}", unit="model"):
            cfg = model.policy.config
            rendering = (cfg.depth_key, cfg.depth_cutoff_m, cfg.depth_unit, cfg.depth_polarity)
            if rendering not in views:
                rgb, teacher = ta.read_views(data, cfg)
                views[rendering] = rgb, teacher, ta.view_std(rgb), ta.view_std(teacher)
            rgb, teacher, rgb_std, teacher_std = views[rendering]
            results["views"][data.name] = {"rgb_std": rgb_std}
            z_rgb, z_teacher, own = ta.encode_as_in_training(model.policy, rgb, teacher, stats[model.name])
            if data.name == args.train_data:
                stats[model.name] = own
            row = ta.agreement(z_rgb, z_teacher, data.episode_index, args.seed)
            row["teacher_view"] = {"cutoff_m": cfg.depth_cutoff_m, "std": teacher_std}  # the model's own
            results["models"][model.name][data.name] = row
            if data.delta_pose is not None:
                for view, z in (("rgb", z_rgb), ("teacher", z_teacher)):
                    splits[model.name][view][data.name] = vo_probe.ProbeSplit(z, data.delta_pose, data.episode_index,
                                                                              data.name)
        del views
    for model in models:
        for view, view_splits in splits[model.name].items():
            skills = vo_probe.heldout_skills(view_splits, args.train_data, gap=args.gap, seed=args.seed) if view_splits else {}
            for name, row in results["models"][model.name].items():
                row[view]["vo_skill"] = skills.get(name, {"error": "the dataset has no delta_pose"})
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "teacher_agreement.json").write_text(json.dumps(results, indent=1) + "\n")
    (args.out / "teacher_agreement.md").write_text(table(results))
    print(table(results))


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    try:
        main()
    except DepthWMError as err:  # a bad folder, a dataset without depth: one line saying what and where
        sys.exit(f"teacher_agreement: {err}")
