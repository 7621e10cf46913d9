"""Motion trace of training runs: at every saved checkpoint, where the ego-motion sits
(lerobot_depth_wm/eval/motion_trace.py).

    python scripts/motion_trace.py --run vanilla=outputs/scaling/steps2700/train/seed0/vanilla \
        --dataset field=outputs/study_cpu/data/field --dataset field_val=outputs/study_cpu/data/field_val \
        --probe-train field --gap 5 --cache outputs/scaling/steps2700/eval/seed0/curves/vanilla/cache \
        --out docs/results/scaling/motion_trace

For every checkpoint of every run, on every dataset: the held-out VO skill of the projected latent z (the
suite's probe: the same number as the run's heldout_curves.json) and of the encoder's CLS token before the
projector, each one's effective rank and relative step, and the predictor's action gain. Writes
OUT/motion_trace.json, OUT/motion_trace.md and OUT/motion_trace.png. Latents already encoded by `depth-wm
curves` / `compare` are read from the --cache folders (the key is the checkpoint's and the dataset's
fingerprint, so a stale one is never used); new ones are written to OUT/cache.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from lerobot_depth_wm.common.errors import DepthWMError
from lerobot_depth_wm.common.precision import cpu_description
from lerobot_depth_wm.eval import motion_trace as mt
from lerobot_depth_wm.eval import spread, vo_probe
from lerobot_depth_wm.eval.curves import checkpoint_steps
from lerobot_depth_wm.eval.data import LatentCache, encode_dataset, load_dataset, load_policy, parse_source

ENCODE_BATCH = 256  # frames per encoder call (memory only: eval mode treats frames one by one)
MEASURES = (  # (key, label, digits) of the markdown table, per checkpoint
    ("vo_skill", "VO skill, z", 3), ("vo_skill_cls", "VO skill, CLS", 3), ("rank", "rank, z", 2),
    ("rank_cls", "rank, CLS", 2), ("relative_step", "relative step, z", 3),
    ("relative_step_cls", "relative step, CLS", 3), ("action_gain", "action gain", 3),
)


class Caches:
    """Latents looked up in every --cache folder, new ones written to the first (OUT/cache)."""

    def __init__(self, write: Path, read: list[Path]):
        self.caches = [LatentCache(write), *(LatentCache(p) for p in read)]

    def get(self, key: str) -> np.ndarray | None:
        return next((z for c in self.caches if (z := c.get(key)) is not None), None)

    def put(self, key: str, value: np.ndarray) -> None:
        self.caches[0].put(key, value)


def trace_checkpoint(model, data: dict, caches: Caches, probe_train: str | None, gap: int, seed: int) -> dict:
    """{dataset: measures} of one checkpoint (see lerobot_depth_wm/eval/motion_trace.py)."""
    encoded = {d: encode_dataset(model, ds, caches, None, ENCODE_BATCH) for d, ds in data.items()}
    view = model.backbone_view()
    cls = {d: encode_dataset(view, ds, caches, None, ENCODE_BATCH).latents["rgb"] for d, ds in data.items()}
    skills = {}
    for kind, latents in (("z", {d: e.latents["rgb"] for d, e in encoded.items()}), ("cls", cls)):
        splits = {d: vo_probe.ProbeSplit(z, data[d].delta_pose, data[d].episode_index, d)
                  for d, z in latents.items() if data[d].delta_pose is not None}
        skills[kind] = vo_probe.heldout_skills(splits, probe_train, gap=gap, seed=seed) if splits else {}
    out = {}
    for d, e in encoded.items():
        z, episodes = e.latents["rgb"], e.episode_index
        gain = mt.action_gain(e, model, seed=seed)
        out[d] = {
            "vo_skill": skills["z"].get(d, {}).get("value"),
            "vo_skill_cls": skills["cls"].get(d, {}).get("value"),
            "vo_skill_ci": skills["z"].get(d, {}).get("ci"),
            "vo_skill_cls_ci": skills["cls"].get(d, {}).get("ci"),
            "rank": spread.effective_rank(z),
            "rank_cls": spread.effective_rank(cls[d]),
            "relative_step": mt.relative_step(z, episodes, model.frameskip),
            "relative_step_cls": mt.relative_step(cls[d], episodes, model.frameskip),
            "action_gain": gain.value,
            "action_gain_ci": [gain.ci_low, gain.ci_high],
        }
    return out


def table(results: dict, dataset: str) -> str:
    """One markdown table per run: the measures (rows) at each checkpoint (columns), on `dataset`."""
    parts = []
    for run, rows in results["runs"].items():
        rows = [r for r in rows if dataset in r["datasets"]]
        if not rows:
            continue
        lines = [f"**{run}** on {dataset}", "", "| checkpoint | " + " | ".join(str(r["step"]) for r in rows) + " |",
                 "|---|" + "---|" * len(rows)]
        for key, label, digits in MEASURES:
            cells = [r["datasets"][dataset].get(key) for r in rows]
            lines.append(f"| {label} | " + " | ".join("-" if v is None else f"{v:.{digits}f}" for v in cells) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def plot(results: dict, dataset: str, path: Path) -> None:
    from lerobot_depth_wm.eval.plots import _colors, _save, plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    panels = [("VO held-out skill (solid: z, dashed: CLS)", "vo_skill"), ("effective rank", "rank"),
              ("relative step", "relative_step"), ("action gain", "action_gain")]
    runs = results["runs"]
    for color, (run, rows) in zip(_colors(len(runs)), runs.items()):
        rows = [r for r in rows if dataset in r["datasets"]]
        steps = [r["step"] for r in rows]
        for ax, (_, key) in zip(axes, panels):
            ax.plot(steps, [r["datasets"][dataset][key] for r in rows], "o-", color=color, label=run)
            if key != "action_gain":
                ax.plot(steps, [r["datasets"][dataset][f"{key}_cls"] for r in rows], "s--", color=color, alpha=0.6)
    for ax, (title, _) in zip(axes, panels):
        ax.set_title(f"{title}, {dataset}", fontsize=9)
        ax.set_xlabel("checkpoint step")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", action="append", required=True, metavar="NAME=TRAIN_DIR",
                        help="a lerobot-train --output_dir whose checkpoints/<step>/pretrained_model are traced (repeat)")
    parser.add_argument("--dataset", action="append", required=True, metavar="NAME=PATH",
                        help="a LeRobotDataset folder with delta_pose (repeat); the first is the table's and plot's "
                             "unless --show names another")
    parser.add_argument("--probe-train", metavar="NAME",
                        help="the --dataset whose training episodes fit the VO probes (the study's: field); "
                             "default: each dataset its own probe")
    parser.add_argument("--show", metavar="NAME", help="the --dataset of the markdown table and the plot")
    parser.add_argument("--steps", type=lambda s: {int(x) for x in s.split(",")}, metavar="S1,S2,...",
                        help="trace only these checkpoint steps (default: every saved one)")
    parser.add_argument("--gap", type=int, default=5, help="VO probe frame gap (the study's: 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the probe's episode split and the action swap")
    parser.add_argument("--cache", action="append", type=Path, default=[], metavar="DIR",
                        help="a latent cache folder to read from, e.g. a compare run's eval/seed<k>/curves/<variant>/cache (repeat)")
    parser.add_argument("--out", type=Path, required=True, help="folder for motion_trace.json / .md / .png (and cache/)")
    args = parser.parse_args(argv)
    runs = [spec.partition("=") for spec in args.run]
    if any(not name or not sep or not path for name, sep, path in runs):
        parser.error(f"--run takes NAME=TRAIN_DIR (got {args.run})")
    names = [spec.partition("=")[0] for spec in args.dataset]
    for flag, value in (("--probe-train", args.probe_train), ("--show", args.show)):
        if value and value not in names:
            parser.error(f"{flag} {value!r} is not one of the --dataset names {names}")
    show = args.show or names[0]
    checkpoints = {}
    for name, _, path in runs:
        checkpoints[name] = [(s, p) for s, p in checkpoint_steps(Path(path)) if not args.steps or s in args.steps]
        if not checkpoints[name]:
            parser.error(f"--run {name}={path}: no checkpoints/<step>/pretrained_model there"
                         f"{' at steps ' + str(sorted(args.steps)) if args.steps else ''}; is it a lerobot-train "
                         "--output_dir with --save_freq below its --steps?")
    data = {d.name: d for d in (load_dataset(parse_source(spec, what="--dataset")) for spec in args.dataset)}
    caches = Caches(args.out / "cache", args.cache)
    results = {"cpu": cpu_description(), "gap": args.gap, "probe_train": args.probe_train, "seed": args.seed,
               "runs": {name: [] for name in checkpoints}}
    todo = [(name, step, path) for name, steps in checkpoints.items() for step, path in steps]
    for name, step, path in tqdm(todo, desc="motion trace", unit="checkpoint"):
        model = load_policy(parse_source(f"{name}-step{step}={path}", what="--run"), device="cpu")
        row = trace_checkpoint(model, data, caches, args.probe_train, args.gap, args.seed)
        results["runs"][name].append({"step": step, "path": str(path), "datasets": row})
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "motion_trace.json").write_text(json.dumps(results, indent=1) + "\n")
    (args.out / "motion_trace.md").write_text(table(results, show))
    plot(results, show, args.out / "motion_trace.png")
    print(table(results, show))


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    try:
        main()
    except DepthWMError as err:  # a bad folder, a dataset without delta_pose: one line saying what and where
        sys.exit(f"motion_trace: {err}")
