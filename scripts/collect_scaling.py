"""The compute-scaling study's table: one row per trained model and budget, and its plot against training steps.

    python scripts/collect_scaling.py --budget 300=docs/results/study_cpu --budget 900=docs/results/scaling/steps900 \
        --budget 2700=docs/results/scaling/steps2700 --out docs/results/scaling

Each --budget STEPS[:DTYPE]=FOLDER is a study folder written by scripts/collect_study.py (seed<k>/results.json,
seed<k>/plan/results.json, runs/seed<k>/<variant>.jsonl, runs/machines.json) whose runs trained STEPS steps
(checked against their curves); DTYPE names what they trained in where their results.json does not record it
(evaluations before it did). Several folders may share a budget (e.g. 300 steps in float32 and in bf16).
Writes OUT/results.json:

    {"runs": [{"variant", "steps", "seed", "dtype", "train_minutes", "cpu", "source",
               "field_val": {"rank", "share", "vo_skill", "vo_skill_ci", "teleport_auroc", "reversal_auroc",
                             "rollout_goal_h10", "rollout_goal_h20", "surprise_separation"},
               "field_dusk": {...}, "offroad": {...}, "closed_loop_success"}],
     "differences": [{"steps", "dtype", "variant", "baseline": "vanilla", "seeds",
                      "field_val": {metric: {"mean", "ci_low", "ci_high", "values", ...}}, ..., "closed_loop_success"}],
     "references": {"<source>": {"raw pixels" | "oracle" | "untrained (...)": {dataset: vo_skill},
                                 "forward_controller_success", ...}}}

where "differences" holds each variant's paired difference from vanilla at each budget (variant - vanilla within a
seed, the same data, then the Student-t interval over those seeds: lerobot_depth_wm/eval/seeds.py), also written as
OUT/differences.md. Also writes OUT/across_seeds/<steps>_<dtype>/{report.md,results.json}, the compare run's
across-seed report (every metric, the paper's Table-1 directions) of each budget where vanilla and depth_reg have two
or more seeds, pooled per seed from models evaluated one at a time (their settings must agree); and OUT/scaling.png,
each metric on field_val against training steps (log axis), one line per variant (the mean over seeds, every seed as
a dot; the supervised ceiling in the VO panel alone; the ablations dashed, their seeds named in the legend), the raw-pixel and
untrained VO rows and the forward controller drawn in. The lines and seed counts are the runs of the dtype most runs
trained in; a run in another dtype (the 300-step bf16 runs repeat seed 0) is a cross beside them, not one more seed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from collect_study import training_minutes  # noqa: E402  (the study's own minutes rule)

from lerobot_depth_wm.eval.seeds import paired_difference, write_aggregate  # noqa: E402

DATASETS = ("field_val", "field_dusk", "offroad")
BASELINE = "vanilla"
ABLATIONS = ("capacity_only", "depth_only", "grayscale_teacher")  # depth_reg's parts and its non-geometric control
VARIANTS = (BASELINE, "depth_reg", *ABLATIONS, "supervised")
PAPER_DOMAINS = {"in": ["field_val"], "out": ["field_dusk", "offroad"]}  # study_cpu.yaml's paper_table
COMPARED = ("vo_skill", "rank", "share", "teleport_auroc", "reversal_auroc", "rollout_goal_h10", "rollout_goal_h20",
            "surprise_separation")  # the row metrics whose paired difference from vanilla is written
PLOTTED = (("vo_skill", "VO held-out skill (gap 5)"), ("rank", "latent effective rank"),
           ("reversal_auroc", "reversal AUROC"), ("closed_loop_success", "closed-loop success"))


def _value(entry: dict | None, *path):
    for key in path:
        if not isinstance(entry, dict) or key not in entry:
            return None
        entry = entry[key]
    return entry.get("value") if isinstance(entry, dict) and "value" in entry else entry


def dataset_row(metrics: dict, variant: str, dataset: str) -> dict:
    """The scaling study's numbers of one model on one dataset, from an evaluation's results.json metrics."""
    vo = metrics.get("vo", {}).get(variant, {}).get(dataset, {})
    surprise = metrics.get("surprise", {}).get(variant, {}).get(dataset, {})
    spread = metrics.get("latent_spread", {}).get(variant, {}).get(dataset, {})
    rollout = metrics.get("rollout", {}).get(variant, {}).get(dataset, {})
    skill = vo.get("heldout_skill") or {}
    return {
        "rank": spread.get("effective_rank"),
        "share": spread.get("between_episode_share"),
        "vo_skill": skill.get("value"),
        "vo_skill_ci": [skill.get("ci_low"), skill.get("ci_high")] if skill else None,
        "teleport_auroc": _value(surprise, "per_type", "teleport", "auroc"),
        "reversal_auroc": _value(surprise, "per_type", "reversal", "auroc"),
        "rollout_goal_h10": _value(rollout, "h10", "goal"),
        "rollout_goal_h20": _value(rollout, "h20", "goal"),
        "surprise_separation": _value(surprise, "overall", "separation"),
    }


def collect_folder(steps: int, folder: Path, dtype: str | None = None) -> tuple[list[dict], dict]:
    """(runs, references) of one study folder whose models trained `steps` steps (in `dtype` if not recorded)."""
    machines = json.loads((folder / "runs" / "machines.json").read_text()) if (folder / "runs" / "machines.json").is_file() else {}
    runs, references = [], {}
    for seed_dir in sorted(folder.glob("seed*")):
        results_file = seed_dir / "results.json"
        if not results_file.is_file():
            continue
        seed = int(seed_dir.name.removeprefix("seed"))
        results = json.loads(results_file.read_text())
        plan_file = seed_dir / "plan" / "results.json"
        plan = json.loads(plan_file.read_text())["controllers"] if plan_file.is_file() else {}
        metrics = results["metrics"]
        for variant in VARIANTS:
            if variant not in results["models"]:
                continue
            curves = folder / "runs" / seed_dir.name / f"{variant}.jsonl"
            minutes, trained, _ = training_minutes(curves) if curves.is_file() else (None, None, None)
            if trained is not None and trained != steps:
                raise SystemExit(f"{curves}: {trained} steps trained, but --budget says {steps}.")
            runs.append({
                "variant": variant, "steps": steps, "seed": seed,
                "dtype": results["models"][variant].get("config", {}).get("dtype") or dtype,
                "train_minutes": round(minutes, 1) if minutes is not None else None,
                "cpu": machines.get(f"{seed_dir.name}/{variant}"),
                "source": str(seed_dir),
                **{d: dataset_row(metrics, variant, d) for d in DATASETS},
                "closed_loop_success": _value(plan.get(variant), "success"),
            })
        sanity = metrics.get("vo_sanity", {})
        references[str(seed_dir)] = {
            **{row: {d: _value(sanity[row].get(d), "heldout_skill") for d in DATASETS}
               for row in sanity if row in ("oracle", "raw pixels") or row.startswith("untrained")},
            **{f"{c}_controller_success": _value(plan.get(c), "success") for c in ("forward", "random", "zero", "oracle")},
        }
    return runs, references


def differences(runs: list[dict]) -> list[dict]:
    """Each variant's paired difference from vanilla at each (steps, dtype), over the seeds that have both; the
    supervised ceiling is left out (it trains no predictor: only its VO row is comparable, and it is a reference)."""
    by_key = defaultdict(dict)
    for run in runs:
        by_key[(run["steps"], str(run["dtype"]), run["variant"])][run["seed"]] = run
    out = []
    for (steps, dtype, variant), seeds in sorted(by_key.items(), key=lambda kv: (*kv[0][:2], VARIANTS.index(kv[0][2]))):
        baseline = by_key.get((steps, dtype, BASELINE), {})
        paired = sorted(set(seeds) & set(baseline))
        if variant in (BASELINE, "supervised") or not paired:
            continue

        def diff(get) -> dict:
            return paired_difference({s: get(seeds[s]) for s in paired}, {s: get(baseline[s]) for s in paired}).to_dict()

        out.append({
            "steps": steps, "dtype": dtype, "variant": variant, "baseline": BASELINE, "seeds": paired,
            **{d: {m: diff(lambda r, d=d, m=m: r[d][m]) for m in COMPARED} for d in DATASETS},
            "closed_loop_success": diff(lambda r: r["closed_loop_success"]),
        })
    return out


def pooled_results(sources: list[Path], models: list[str]) -> dict:
    """One seed's evaluations of `models`, run alone or beside others (the same settings and datasets: a model
    evaluated alone has the numbers it has beside the others), as one results.json for the across-seed report."""
    merged = None
    for source in sources:
        results = json.loads((source / "results.json").read_text())
        if merged is None:
            merged = {"settings": results["settings"], "datasets": results["datasets"], "models": {}, "metrics": {}}
        elif (results["settings"], results["datasets"]) != (merged["settings"], merged["datasets"]):
            raise SystemExit(f"{source / 'results.json'}: evaluated with other settings or datasets than "
                             f"{sources[0] / 'results.json'}, so their models cannot be pooled; evaluate them alike.")
        for metric, entries in results["metrics"].items():
            merged["metrics"].setdefault(metric, {}).update(entries)  # keyed by model (and the reference rows)
        merged["models"].update({m: results["models"][m] for m in models if m in results["models"]})
    merged["models"] = {m: merged["models"][m] for m in models}
    return merged


def write_across_seeds(runs: list[dict], out: Path) -> list[Path]:
    """The across-seed report of each budget where vanilla and depth_reg both have >= 2 seeds, with the variants
    (not the supervised ceiling) that every one of those seeds has."""
    written = []
    for steps, dtype in sorted({(r["steps"], str(r["dtype"])) for r in runs}):
        budget = [r for r in runs if (r["steps"], str(r["dtype"])) == (steps, dtype) and r["variant"] != "supervised"]
        seeds = sorted({r["seed"] for r in budget if r["variant"] == BASELINE}
                       & {r["seed"] for r in budget if r["variant"] == "depth_reg"})
        if len(seeds) < 2:
            continue
        models = [v for v in VARIANTS if all(any(r["variant"] == v and r["seed"] == s for r in budget) for s in seeds)]
        sources = {s: sorted({Path(r["source"]) for r in budget if r["seed"] == s and r["variant"] in models}) for s in seeds}
        folder = out / "across_seeds" / f"{steps}_{dtype}"
        write_aggregate(folder, {s: pooled_results(sources[s], models) for s in seeds}, baseline=BASELINE,
                        paper_model="depth_reg", domains=PAPER_DOMAINS,
                        seed_sources={s: ", ".join(map(str, sources[s])) for s in seeds})
        written.append(folder)
    return written


DIFFERENCE_ROWS = (("field_val", "vo_skill", "field_val VO held-out skill", 3), ("field_val", "rank", "field_val rank", 2),
                   ("field_val", "reversal_auroc", "field_val reversal AUROC", 3),
                   ("field_val", "rollout_goal_h20", "field_val rollout goal h=20", 3),
                   ("offroad", "rank", "offroad rank", 2), ("offroad", "surprise_separation", "offroad surprise separation", 1))


def differences_markdown(diffs: list[dict]) -> str:
    """The paired differences as a table: mean [95 % t interval] (the per-seed differences)."""
    def cell(e: dict, digits: int) -> str:
        if e["mean"] is None:
            return "-"
        values = ", ".join(f"{v:+.{digits}f}" for v in e["values"])
        interval = f" [{e['ci_low']:+.{digits}f}, {e['ci_high']:+.{digits}f}]" if e["ci_low"] is not None else ""
        return f"{e['mean']:+.{digits}f}{interval} ({values})"

    head = ["| steps, dtype | variant - vanilla | seeds | " + " | ".join(r[2] for r in DIFFERENCE_ROWS) + " |",
            "|---|---|---|" + "---|" * len(DIFFERENCE_ROWS)]
    rows = [f"| {d['steps']}, {d['dtype']} | {d['variant']} | {', '.join(map(str, d['seeds']))} | "
            + " | ".join(cell(d[dataset][metric], digits) for dataset, metric, _, digits in DIFFERENCE_ROWS) + " |"
            for d in diffs]
    return ("# Paired differences from vanilla, by budget\n\nWritten by scripts/collect_scaling.py from results.json: "
            "variant - vanilla within each seed, then the mean and its two-sided 95 % Student-t interval over the "
            "seeds (none with one seed; t = 12.7 with 2 seeds, 4.30 with 3), the per-seed differences in brackets.\n\n"
            + "\n".join(head + rows) + "\n")


def line_dtype(runs: list[dict]) -> str:
    """The dtype the plot's lines are drawn in: that of most runs (the study's); runs in another are marked apart."""
    return Counter(str(run["dtype"]) for run in runs).most_common(1)[0][0]


def plotted_points(runs: list[dict], key: str, variant: str) -> tuple[dict[int, list[float]], list[tuple[int, float, str]]]:
    """({steps: values}, [(steps, value, dtype)]): `variant`'s field_val `key` per budget in the line's dtype (one value
    per seed), and its runs in any other dtype, which repeat a seed at another precision and so are not more seeds."""
    dtype = line_dtype(runs)
    points, others = defaultdict(list), []
    for run in runs:
        value = run[key] if key == "closed_loop_success" else run["field_val"][key]
        if run["variant"] != variant or value is None:
            continue
        if str(run["dtype"]) == dtype:
            points[run["steps"]].append(value)
        else:
            others.append((run["steps"], value, str(run["dtype"])))
    return dict(points), others


def plot(runs: list[dict], references: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PLOTTED), figsize=(4.2 * len(PLOTTED), 3.6))
    colours = {"vanilla": "tab:blue", "depth_reg": "tab:orange", "supervised": "tab:green", "capacity_only": "tab:purple",
               "depth_only": "tab:brown", "grayscale_teacher": "tab:grey"}
    for ax, (key, title) in zip(axes, PLOTTED):
        for variant in VARIANTS:
            if variant == "supervised" and key != "vo_skill":
                continue  # the ceiling trains no predictor: only its VO row means something
            points, others = plotted_points(runs, key, variant)
            for dtype in sorted({d for _, _, d in others}):  # the same seeds at another precision: crosses, no line
                marked = [(s, v) for s, v, d in others if d == dtype]
                ax.scatter(*zip(*marked), marker="x", s=28, color=colours[variant], label=f"{variant}, {dtype}")
            if not points:
                continue
            steps = sorted(points)
            label = variant if variant not in ABLATIONS else (  # their seeds in the legend, not beside each point
                f"{variant} (seeds: " + ", ".join(f"{len(points[s])} at {s}" for s in steps) + ")")
            ax.plot(steps, [sum(points[s]) / len(points[s]) for s in steps], "--o" if variant in ABLATIONS else "-o",
                    color=colours[variant], label=label, linewidth=0.8 if variant in ABLATIONS else 1.5)
            for s in steps if variant not in ABLATIONS else ():  # the ablations' lines alone, to keep it legible
                ax.scatter([s] * len(points[s]), points[s], color=colours[variant], s=10, alpha=0.5)
                ax.annotate(f"{len(points[s])} seed{'s' if len(points[s]) > 1 else ''}", (s, sum(points[s]) / len(points[s])),
                            textcoords="offset points", xytext=(4, -9), fontsize=6, color=colours[variant])
        if key == "vo_skill":
            for row, style in (("raw pixels", ":"), ("untrained", "--")):
                values = [v.get("field_val") for ref in references.values() for name, v in ref.items()
                          if isinstance(v, dict) and name.startswith(row) and v.get("field_val") is not None]
                if values:
                    ax.axhline(sum(values) / len(values), color="grey", linestyle=style, label=row)
        if key == "closed_loop_success":
            values = [ref["forward_controller_success"] for ref in references.values()
                      if ref.get("forward_controller_success") is not None]
            if values:
                ax.axhline(sum(values) / len(values), color="grey", linestyle=":", label="forward controller")
        ax.set_xscale("log")
        budgets = sorted({run["steps"] for run in runs})
        ax.set_xticks(budgets, [str(b) for b in budgets])
        ax.minorticks_off()
        ax.set_xlabel("training steps (batch 128)")
        ax.set_title(f"{title}, field_val" if key != "closed_loop_success" else title, fontsize=9)
    legend = {}  # one legend below the panels, so that none covers a point
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--budget", action="append", required=True, metavar="STEPS[:DTYPE]=FOLDER",
                        help="a collected study folder whose models trained STEPS steps, in DTYPE where its results "
                             "do not say (repeat)")
    parser.add_argument("--out", type=Path, required=True, help="folder for results.json and scaling.png")
    args = parser.parse_args()
    runs, references = [], {}
    for spec in args.budget:
        budget, _, folder = spec.partition("=")
        steps, _, dtype = budget.partition(":")
        if not steps.isdigit() or not Path(folder).is_dir():
            parser.error(f"--budget {spec!r}: expected STEPS[:DTYPE]=FOLDER with an existing folder")
        got, refs = collect_folder(int(steps), Path(folder), dtype or None)
        runs += got
        references.update(refs)
    runs.sort(key=lambda r: (r["steps"], r["variant"], r["seed"], str(r["dtype"])))
    args.out.mkdir(parents=True, exist_ok=True)
    diffs = differences(runs)
    (args.out / "results.json").write_text(
        json.dumps({"runs": runs, "differences": diffs, "references": references}, indent=1) + "\n")
    (args.out / "differences.md").write_text(differences_markdown(diffs))
    across = write_across_seeds(runs, args.out)
    plot(runs, references, args.out / "scaling.png")
    print(f"{len(runs)} runs, {len(diffs)} paired differences -> {args.out / 'results.json'}, "
          f"{args.out / 'differences.md'}, {args.out / 'scaling.png'}; across-seed reports: "
          + ", ".join(str(f) for f in across))


if __name__ == "__main__":
    main()
