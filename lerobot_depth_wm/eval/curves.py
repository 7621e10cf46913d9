"""`depth-wm curves`: learning curves of a training run, in training and on held-out data, as JSON and a plot.

Training side: `<train_dir>/curves.jsonl`, written by the policy at every step (train/curves.py): pred_loss,
sigreg_loss against sigreg_floor, the batch's effective_rank and episode_share. Held-out side: every saved
checkpoint (`checkpoints/<step>/pretrained_model`, one per `--save_freq`) evaluated with the frozen-embedding
VO probe and the latent spread (eval/spread.py: the same rank and share definitions as the log) in ONE
`evaluate` call, so the oracle, raw-pixel and untrained rows are computed once. A collapsed run shows a rank
of a few directions, a share near 1 and a VO skill near 0 at every checkpoint; a learning one climbs.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval.suite import EvalOptions, evaluate
from lerobot_depth_wm.common.json_default import json_default
from lerobot_depth_wm.train.curves import CURVES_FILE, read_curves

HELDOUT_FILE = "heldout_curves.json"
TRAIN_KEYS = ("pred_loss", "sigreg_loss", "effective_rank", "episode_share")


def checkpoint_steps(train_dir: Path) -> list[tuple[int, Path]]:
    """(step, pretrained folder) of every saved checkpoint of a lerobot-train output_dir, by step."""
    found = []
    for folder in sorted((Path(train_dir) / "checkpoints").glob("[0-9]*")):
        model = folder / "pretrained_model"
        if folder.name.isdigit() and (model / "model.safetensors").is_file():
            found.append((int(folder.name), model))
    return found


def heldout_curves(train_dir: Path, datasets: dict[str, str], out_dir: Path, options: EvalOptions) -> list[dict]:
    """Evaluate every checkpoint of `train_dir` (VO probe + spread); rows {step, vo_skill, effective_rank,
    episode_share} with one value per dataset, also written to `out_dir/heldout_curves.json`."""
    steps = checkpoint_steps(train_dir)
    if not steps:
        raise ConfigError(f"{train_dir} has no checkpoints/<step>/pretrained_model: train it first (lerobot-train "
                          "--output_dir), with --save_freq below --steps for more than one point.")
    options = replace(options, metrics=("vo",), plots=False)
    results = evaluate({f"step{s}": str(p) for s, p in steps}, datasets, out_dir, options, overwrite=True)
    metrics = results["metrics"]
    rows = []
    for step, _ in steps:
        name = f"step{step}"
        rows.append({
            "step": step,
            "vo_skill": {d: r["heldout_skill"]["value"] for d, r in metrics["vo"].get(name, {}).items()},
            "effective_rank": {d: s["effective_rank"] for d, s in metrics["latent_spread"][name].items()},
            "episode_share": {d: s["between_episode_share"] for d, s in metrics["latent_spread"][name].items()},
        })
    sanity = {row: {d: r["heldout_skill"]["value"] for d, r in per.items()}
              for row, per in metrics.get("vo_sanity", {}).items() if not row.startswith("step")}
    (Path(out_dir) / HELDOUT_FILE).write_text(
        json.dumps({"train_dir": str(train_dir), "rows": rows, "vo_reference_rows": sanity,
                    "settings": results["settings"]}, indent=2, default=json_default))
    return rows


def vo_references(heldout_file: Path, dataset: str | None) -> dict[str, float]:
    """{"raw pixels": skill, "untrained": skill} on `dataset` from a heldout_curves.json (empty when absent)."""
    try:
        rows = json.loads(Path(heldout_file).read_text()).get("vo_reference_rows", {})
    except (OSError, ValueError):
        return {}
    refs = {}
    for name, per_dataset in rows.items():
        label = "raw pixels" if name.startswith("raw pixels") else "untrained" if name.startswith("untrained") else None
        value = per_dataset.get(dataset) if dataset else next(iter(per_dataset.values()), None)
        if label and label not in refs and value is not None:
            refs[label] = value
    return refs


def plot_learning_curves(runs: dict[str, dict], path: Path, heldout_dataset: str | None = None,
                         references: dict[str, float] | None = None) -> Path:
    """One figure: training terms per step (top) and held-out checkpoints (bottom), one colour per run.

    Args:
        runs: {label: {"train": read_curves rows, "heldout": heldout_curves rows (may be empty)}}.
        heldout_dataset: which dataset's held-out values to draw (default: the first of each run's rows).
        references: VO skills drawn as dotted lines in the VO panel (`vo_references`: raw pixels, untrained).
    """
    from lerobot_depth_wm.eval.plots import _colors, _save, plt

    fig, axes = plt.subplots(2, 4, figsize=(17, 7))
    titles = ["pred_loss", "sigreg_loss (dashed: Gaussian floor)", "batch effective rank",
              "batch between-episode share", "held-out VO probe skill (dotted: references)", "held-out effective rank",
              "held-out between-episode share"]
    for color, (label, run) in zip(_colors(len(runs)), runs.items()):
        train = run.get("train") or []
        steps = [r["step"] for r in train]
        for ax, key in zip(axes[0], TRAIN_KEYS):
            values = [r.get(key) for r in train]
            ax.plot(steps, [float("nan") if v is None else v for v in values], color=color, alpha=0.35, lw=0.8)
            ax.plot(steps, _smooth(values), color=color, label=label, lw=1.6)
        if train and train[0].get("sigreg_floor") is not None:
            axes[0][1].axhline(train[0]["sigreg_floor"], color="grey", ls="--", lw=1)
        held = run.get("heldout") or []
        if held:
            dataset = heldout_dataset or next(iter(held[0]["effective_rank"]))
            hs = [r["step"] for r in held]
            for ax, key in zip(axes[1], ("vo_skill", "effective_rank", "episode_share")):
                ax.plot(hs, [r[key].get(dataset, float("nan")) for r in held], "o-", color=color, label=f"{label} ({dataset})")
    for ax, title in zip([*axes[0], *axes[1][:3]], titles):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0][1].set_yscale("log")
    axes[1][0].axhline(0, color="grey", lw=0.8)
    for (name, value), style in zip((references or {}).items(), (":", "-.")):
        axes[1][0].axhline(value, color="black", ls=style, lw=1)
        axes[1][0].annotate(name, (1.0, value), xycoords=("axes fraction", "data"), ha="right", va="bottom", fontsize=8)
    axes[1][2].set_ylim(0, 1)
    axes[0][3].set_ylim(0, 1)
    axes[1][3].axis("off")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        axes[1][3].legend(handles, labels, loc="center", fontsize=9, frameon=False)
    fig.tight_layout()
    return _save(fig, Path(path))


def _smooth(values: list, width: int = 20) -> list[float]:
    """Trailing mean over `width` steps (None skipped) so the per-step noise does not hide the trend."""
    out, window = [], []
    for v in values:
        if v is not None:
            window.append(v)
        window = window[-width:]
        out.append(sum(window) / len(window) if window else float("nan"))
    return out


# ------------------------------------------------------------------------------------------------ CLI
def configure_curves_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Learning curves of one lerobot-train run: its per-step training terms (curves.jsonl) and every saved "
        "checkpoint evaluated on held-out data (frozen-embedding VO probe skill, effective rank, between-episode "
        "share), written to OUT/heldout_curves.json and OUT/curves.png."
    )
    parser.add_argument("train_dir", type=Path, help="a lerobot-train --output_dir (holds curves.jsonl and checkpoints/).")
    parser.add_argument("--dataset", action="append", required=True, metavar="NAME=PATH_OR_REPO[@REV]",
                        help="a dataset to evaluate on (repeatable); the probe is fit on --probe-train's training episodes.")
    parser.add_argument("--probe-train", required=True, metavar="NAME",
                        help="the --dataset whose training episodes fit the VO probe (usually the training data).")
    parser.add_argument("--out", type=Path, required=True, help="output folder (heldout_curves.json, curves.png, cache/).")
    parser.add_argument("--vo-gap", type=int, default=1, metavar="K", help="VO probe pairs frames t and t+K (default 1).")
    parser.add_argument("--plot-dataset", default=None, metavar="NAME",
                        help="which --dataset the held-out panels show (default: the first).")


def run_curves(args: argparse.Namespace) -> int:
    train_file = args.train_dir / CURVES_FILE
    if not train_file.is_file():
        raise ConfigError(f"{train_file} does not exist: is {args.train_dir} a depth_lewm lerobot-train --output_dir?")
    options = EvalOptions(probe_train=args.probe_train, vo_gap=args.vo_gap)
    from lerobot_depth_wm.common.safe_write import writing

    with writing(args.out, what="--out"):  # one run per --out (its evaluate() re-enters the lock); full disk, signals
        rows = heldout_curves(args.train_dir, args.dataset, args.out, options)
        plot = plot_learning_curves({args.train_dir.name: {"train": read_curves(train_file), "heldout": rows}},
                                    args.out / "curves.png", args.plot_dataset,
                                    vo_references(args.out / HELDOUT_FILE, args.plot_dataset))
    for row in rows:
        print(f"step {row['step']:>6}: VO skill {json.dumps({k: round(v, 3) for k, v in row['vo_skill'].items()})}, "
              f"rank {json.dumps({k: round(v, 1) for k, v in row['effective_rank'].items()})}")
    print(f"wrote {args.out / HELDOUT_FILE} and {plot}")
    return 0
