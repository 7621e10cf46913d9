"""Plot the recipe trials run on the study's data (F-I) against the study's vanilla seed 0.

    python scripts/plot_recipe_trials.py          # writes docs/results/recipe/curves_study_data.png

Each trial differs from the study's vanilla seed 0 (docs/results/study_cpu/) by one lever and is scored by the
same probe, so the four panels read directly against each other: the batch effective rank and between-episode
share logged at every training step (the trial's vanilla_curves.jsonl), and the held-out latent rank and VO
probe skill (gap 5) on field_val at every saved checkpoint (vanilla_heldout_curves.json). Trials whose folder is
missing are left out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

STUDY = Path("docs/results/study_cpu")
RECIPE = Path("docs/results/recipe")
TRIALS = {  # label -> the trial's folder in RECIPE (vanilla_curves.jsonl, vanilla_heldout_curves.json)
    "F: lr 3e-3": "f_study_lr3e-3",
    "G: 100 steps": "g_study_100steps",
    "H: 48 episodes": "h_study_48_episodes",
    "I: 12 episodes of 1000 frames": "i_study_12_long_episodes",
}
BASELINE = ("study vanilla seed 0 (lr 1e-3, 300 steps, 24 episodes)",
            STUDY / "runs/seed0/vanilla.jsonl", STUDY / "seed0/curves/vanilla/heldout_curves.json")
RUNS = [BASELINE] + [(label, RECIPE / folder / "vanilla_curves.jsonl", RECIPE / folder / "vanilla_heldout_curves.json")
                     for label, folder in TRIALS.items()]  # (label, per-step curves, held-out checkpoint curves)
PANELS = ["batch effective rank (training)", "batch between-episode share (training)",
          "latent effective rank, field_val (held out)", "VO probe skill at gap 5, field_val"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=RECIPE / "curves_study_data.png", help="the PNG to write")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    for label, steps_path, heldout_path in RUNS:
        if not steps_path.exists():
            continue
        steps = [r for r in map(json.loads, steps_path.read_text().splitlines()) if "effective_rank" in r]
        x = [r["step"] for r in steps]
        axes[0].plot(x, [r["effective_rank"] for r in steps], lw=1, label=label)
        axes[1].plot(x, [r["episode_share"] for r in steps], lw=1)
        held = json.loads(heldout_path.read_text())["rows"]
        hx = [h["step"] for h in held]
        axes[2].plot(hx, [h["effective_rank"]["field_val"] for h in held], "o-")
        axes[3].plot(hx, [h["vo_skill"]["field_val"] for h in held], "o-")
    reference = json.loads(BASELINE[2].read_text())["vo_reference_rows"]
    untrained = next(v for k, v in reference.items() if k.startswith("untrained"))
    axes[3].axhline(reference["raw pixels"]["field_val"], color="gray", ls="--", label="raw pixels")
    axes[3].axhline(untrained["field_val"], color="gray", ls=":", label="untrained")
    for ax, title in zip(axes, PANELS):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
