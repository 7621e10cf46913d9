"""results.json and report.md: the seed paper's Table 1 for any set of models and datasets.

The table has one row per metric (and dataset or domain pair) and one column per model; the best value of
each row (by the row's direction, ties included) is bold. Every cell is `value [ci_low, ci_high]`; n and the
interval method are in results.json next to each number.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from lerobot_depth_wm.eval import geometry, rollout, spread, stats, surprise, vo_probe

UP, DOWN = "↑", "↓"


@dataclass
class Row:
    """One table row: label, direction (UP, DOWN or None = not ranked), and {model: estimate dict | float}."""

    label: str
    direction: str | None
    cells: dict


def _value(cell) -> float | None:
    if cell is None:
        return None
    v = cell["value"] if isinstance(cell, dict) else cell
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _fmt(x: float) -> str:
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        return f"{x:.4f}" if abs(x) < 10 else f"{x:.2f}"
    return f"{x:.3g}"


def format_cell(cell) -> str:
    v = _value(cell)
    if v is None:
        return "–"
    text = _fmt(v)
    if isinstance(cell, dict) and cell.get("n_groups", 0) >= 2:
        text += f" [{_fmt(cell['ci_low'])}, {_fmt(cell['ci_high'])}]"
    return text


def best_models(row: Row) -> set[str]:
    """Models whose value is the best of the row (all of them on a tie); none for unranked rows."""
    values = {m: _value(c) for m, c in row.cells.items() if _value(c) is not None}
    if row.direction is None or len(values) < 2:
        return set()
    best = max(values.values()) if row.direction == UP else min(values.values())
    return {m for m, v in values.items() if v == best}


def _out_of_domain(vo: dict, d: str) -> bool:
    """Whether the probe tested on dataset d was fit on another dataset (then its mean motion differs)."""
    return any(per.get(d, {}).get("train_dataset") not in (None, d) for per in vo.values())


def table_rows(results: dict) -> list[Row]:
    """The Table-1-style rows present in `results` (see `evaluate` in eval/suite.py for its layout)."""
    models = list(results["models"])
    r = results["metrics"]
    rows: list[Row] = []
    datasets = list(results["datasets"])

    def cells(getter):
        out = {}
        for m in models:
            try:
                out[m] = getter(m)
            except (KeyError, TypeError):
                out[m] = None
        return out

    for d in datasets:
        if "vo" in r:
            rows.append(Row(f"VO probe planar MSE (dx, dy, dyaw) — {d}", DOWN, cells(lambda m: r["vo"][m][d]["planar_mse"])))
            rows.append(Row(f"VO probe MSE — {d}", DOWN, cells(lambda m: r["vo"][m][d]["mse"])))
            rows.append(Row(f"VO probe held-out skill — {d}", UP, cells(lambda m: r["vo"][m][d]["heldout_skill"])))
            if _out_of_domain(r["vo"], d):
                rows.append(Row(f"VO probe MSE, re-centred on {d}'s mean — {d}", DOWN,
                                cells(lambda m: r["vo"][m][d]["mse_recentred"])))
            rows.append(Row(f"VO probe MSE, raw units — {d}", DOWN, cells(lambda m: r["vo"][m][d]["mse_raw"])))
    for d in datasets:
        if "surprise" in r:
            for key, label in (("separation", "Surprise separation"), ("accuracy", "Surprise accuracy"), ("auroc", "Surprise AUROC")):
                rows.append(Row(f"{label} — {d}", UP, cells(lambda m, k=key: r["surprise"][m][d]["overall"][k])))
    for d in datasets:
        if "rollout" in r:
            for h in results["settings"]["rollout"]["horizons"]:
                for key, label in (("goal", "Rollout goal sim."), ("trajectory", "Rollout traj. sim.")):
                    rows.append(Row(f"{label} (h={h}) — {d}", UP, cells(lambda m, k=key, h=h: r["rollout"][m][d][f"h{h}"][k])))
    if "latent_spread" in r:
        for d in datasets:
            rows.append(Row(f"Latent effective rank (of D) — {d}", UP,
                            cells(lambda m: r["latent_spread"][m][d]["effective_rank"])))
            rows.append(Row(f"Latent variance share between episodes — {d}", None,
                            cells(lambda m: r["latent_spread"][m][d]["between_episode_share"])))
    if "geometry" in r:
        pairs = sorted({p for m in models for p in r["geometry"].get(m, {})})
        for p in pairs:
            for key, label, direction in (
                ("mean_overlap", "Subspace overlap, mean k=1..D/2", UP),
                ("mean_principal_angle_deg", "Mean principal angle (deg), mean k=1..D/2", DOWN),
                ("centroid_separation_sigma", "Centroid separation (pooled σ)", DOWN),
                ("silhouette", "Silhouette", DOWN),
                ("knn_accuracy", "kNN domain accuracy (held-out)", None),
                ("linear_accuracy", "Linear domain accuracy (held-out)", None),
            ):
                rows.append(Row(f"{label} — {p}", direction, cells(lambda m, k=key, p=p: r["geometry"][m][p][k])))
    return rows


def markdown_table(rows: list[Row], models: list[str]) -> str:
    lines = ["| Metric | " + " | ".join(models) + " |", "|---|" + "---|" * len(models)]
    for row in rows:
        best = best_models(row)
        arrow = f" {row.direction}" if row.direction else ""
        cells = [f"**{format_cell(row.cells[m])}**" if m in best else format_cell(row.cells[m]) for m in models]
        lines.append(f"| {row.label}{arrow} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _perturbation_tables(results: dict) -> str:
    models = list(results["models"])
    r = results["metrics"].get("surprise")
    if not r:
        return ""
    parts = ["## Surprise by perturbation", ""]
    for d in results["datasets"]:
        rows = []
        for t in surprise.PERTURBATIONS:
            for key, label in (("separation", "separation"), ("accuracy", "accuracy"), ("auroc", "AUROC")):
                cells = {}
                for m in models:
                    try:
                        cells[m] = r[m][d]["per_type"][t][key]
                    except KeyError:
                        cells[m] = None
                rows.append(Row(f"{t} {label}", UP, cells))
        n = {m: r.get(m, {}).get(d, {}).get("n_clips") for m in models}
        fb = {m: r.get(m, {}).get(d, {}).get("teleport_fallbacks") for m in models}
        parts += [f"### {d}", "", markdown_table(rows, models), "",
                  f"Clips per model: {n}; teleports closer than the minimum gap (episode too short): {fb}.", ""]
    return "\n".join(parts)


def _sanity_cell(result: dict | None, key: str) -> str:
    if not result or result.get(key) is None:
        return "–"
    return format_cell(result[key])


def vo_sanity_tables(results: dict) -> str:
    """The "VO probe sanity" tables: one per dataset, one row per feature set (see eval/vo_probe.py)."""
    sanity = results["metrics"].get("vo_sanity")
    if not sanity:
        return ""
    gap = results["settings"].get("vo_gap", 1)
    parts = ["## VO probe sanity", "",
             f"The same pairs (frames t and t+{gap}), splits, ridge and episode-grouped CV for every row: oracle = "
             "observation.state of t+k in the frame of t (skill ~1 proves pairing, splits, ridge and CV); raw pixels "
             f"= PCA of the frames; untrained = the same architecture randomly initialised; each model; a DINOv2 "
             "reference also on its frozen CLS token. MSE in training-standardised units; the planar MSE averages "
             "dx, dy, dyaw. Out of domain (probe fit on another dataset), the re-centred MSE removes each "
             "dimension's mean error on that dataset, i.e. target and prediction are both re-centred on the "
             "dataset's own mean, so a different mean speed does not count. The oracle out of domain is ~1 only when "
             "both datasets share the body-camera extrinsic. CV skill has no interval (it is a training-split "
             "statistic); the other cells carry 95% episode-bootstrap intervals.", ""]
    for d in results["datasets"]:
        rows = {name: per.get(d) for name, per in sanity.items() if per.get(d)}
        if not rows:
            continue
        dims = [n for n in vo_probe.DELTA_POSE_NAMES if any(n in (v.get("mse_per_dim") or {}) for v in rows.values())]
        ood = any(v.get("train_dataset") != d for v in rows.values())
        head = ["Features", "Feature dim", "CV skill ↑", "Held-out skill ↑", "Planar MSE ↓", "MSE ↓"]
        head += ["Planar MSE, re-centred ↓", "MSE, re-centred ↓"] if ood else []
        head += [f"{n} ↓" for n in dims]
        lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        for name, v in rows.items():
            cells = [name, str(v.get("feature_dim", "–")), f"{v['cv_skill']:.4f}", _sanity_cell(v, "heldout_skill"),
                     _sanity_cell(v, "planar_mse"), _sanity_cell(v, "mse")]
            if ood:
                cells += [_sanity_cell(v, "planar_mse_recentred"), _sanity_cell(v, "mse_recentred")]
            per_dim = v.get("mse_per_dim") or {}
            cells += [_fmt(per_dim[n]) if n in per_dim else "–" for n in dims]
            lines.append("| " + " | ".join(cells) + " |")
        first = next(iter(rows.values()))
        where = (f"probe fit on {first['train_dataset']} episodes {first['train_episodes']}, tested on {d} episodes "
                 f"{first['test_episodes']}")
        parts += [f"### {d}", "", "\n".join(lines), "", where + ".", ""]
    return "\n".join(parts)


def _sources_tables(results: dict) -> str:
    lines = ["## Models", "", "| Model | Source | Revision | Commit | Encoder | Params | Depth weight | Trained in |",
             "|---|---|---|---|---|---|---|---|"]
    for m, info in results["models"].items():
        cfg = info.get("config", {})
        lines.append(  # dtype: the precision lerobot-train ran in (`auto` is resolved and saved at construction)
            f"| {m} | {info['location']} | {info.get('revision') or '–'} | {info.get('commit') or '–'} | "
            f"{cfg.get('encoder_type', '–')} | {info.get('n_parameters', '–'):,} | {cfg.get('depth_weight', '–')} | "
            f"{cfg.get('dtype', '–')} |"
        )
    lines += ["", "## Datasets", "", "| Dataset | Source | Revision | Commit | Frames | Episodes | fps | Image |", "|---|---|---|---|---|---|---|---|"]
    for d, info in results["datasets"].items():
        lines.append(
            f"| {d} | {info['location']} | {info.get('revision') or '–'} | {info.get('commit') or '–'} | "
            f"{info['n_frames']} | {info['n_episodes']} | {info['fps']} | {info['image_shape']} |"
        )
    return "\n".join(lines)


def _definitions() -> str:
    parts = ["## Metric definitions", ""]
    for module in (vo_probe, surprise, rollout, geometry, spread, stats):
        parts += [f"### {module.__name__.rsplit('.', 1)[-1]}", "", "```", module.__doc__.strip(), "```", ""]
    return "\n".join(parts)


def render_markdown(results: dict, plots: list[str]) -> str:
    models = list(results["models"])
    parts = [
        "# depth-wm evaluation",
        "",
        f"Models: {', '.join(models)}. Datasets: {', '.join(results['datasets'])}. "
        f"Metrics: {', '.join(results['settings']['metrics'])}.",
        "",
        "## Main results",
        "",
        "Best value per row in **bold** (↑ higher is better, ↓ lower is better; unranked rows have no arrow). "
        "Cells: value [95% episode-bootstrap interval]; n per number in results.json.",
        "",
        markdown_table(table_rows(results), models),
        "",
    ]
    vo = results["metrics"].get("vo")
    if vo:
        parts += ["VO probe splits: " + "; ".join(
            f"{m}/{d}: train {v['train_dataset']} episodes {v['train_episodes']}, test {v['test_dataset']} episodes "
            f"{v['test_episodes']}, lambda={v['lambda']:g}, CV skill {v['cv_skill']:.3f}"
            for m, per in vo.items() for d, v in per.items() if "train_episodes" in v
        ) + ".", ""]
        parts += ["CV skill = 1 − (cross-validated MSE of the probe on its training split) / (the same for predicting "
                  "the training mean): 1 = ego-motion decoded exactly, ≤ 0 = no linear motion signal in the "
                  "embeddings, and then the probe MSE only measures how far held-out motion is from the training "
                  "mean.", ""]
    skipped = results.get("skipped", [])
    if skipped:
        parts += ["Not computed: " + "; ".join(skipped) + ".", ""]
    parts += [vo_sanity_tables(results), _perturbation_tables(results), _sources_tables(results), "", "## Settings", "", "```json",
              json.dumps(results["settings"], indent=2), "```", ""]
    if plots:
        parts += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    parts.append(_definitions())
    return "\n".join(parts)
