"""Across-seed aggregation of a compare run: means, t-intervals, paired differences, the paper's directions.

Every variant is trained once per seed (`seeds:` in the compare config) and every seed is evaluated on the
same data with the same evaluation settings, so the seed is the only thing that varies. For each metric:
  - per variant, the mean over seeds and its two-sided Student-t interval over seeds,
    mean +- t_{(1+c)/2, n-1} * sd / sqrt(n) (sd with n - 1 in the denominator, c = 0.95);
  - per variant other than the baseline, the PAIRED difference variant - baseline: the difference is taken
    within each seed (same seed, same data), then the same t-interval is computed over those differences;
  - on every row of the seed paper's Table 1 (eval/paper.py), "paper's direction reproduced":
    yes when the paired-difference interval excludes 0 on the paper's side, no when it excludes 0 on the
    other side, inconclusive otherwise (including fewer than 2 seeds, where no interval exists).
The t-interval assumes the per-seed values are roughly normal; with 3 seeds it is wide (t = 4.30 at 2 degrees
of freedom), which is the honest width of 3 training runs. Episode-bootstrap intervals of each single run
stay in the per-seed reports (`eval/seed<k>/report.md`).
"""

from __future__ import annotations

import json
import functools
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_depth_wm.eval import report
from lerobot_depth_wm.eval.paper import PAPER_TABLE1, PaperRow
from lerobot_depth_wm.common.json_default import json_default

CONFIDENCE = 0.95
YES, NO, INCONCLUSIVE = "yes", "no", "inconclusive"


# ------------------------------------------------------------------------------------------------ statistics
def _t_cdf(x: float, df: int, n_steps: int = 1000) -> float:
    """Student-t CDF for x >= 0 (Simpson's rule on the density from 0 to x; quantiles match the tables to 1e-6)."""
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    pdf = lambda t: math.exp(log_c - (df + 1) / 2 * math.log1p(t * t / df))  # noqa: E731
    if x <= 0:
        return 0.5
    # substitute t = tan(u) so that the heavy tail of df = 1 is integrated on a bounded interval
    hi = math.atan(x)
    h = hi / n_steps
    total = 0.0
    for i in range(n_steps + 1):
        u = i * h
        weight = 1 if i in (0, n_steps) else (4 if i % 2 else 2)
        total += weight * pdf(math.tan(u)) / math.cos(u) ** 2
    return 0.5 + total * h / 3


@functools.lru_cache(maxsize=None)
def t_quantile(p: float, df: int) -> float:
    """The p-quantile (p >= 0.5) of Student's t with `df` degrees of freedom (bisection on the CDF)."""
    lo, hi = 0.0, 1.0
    while _t_cdf(hi, df) < p:
        hi *= 2
    for _ in range(45):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_cdf(mid, df) < p else (lo, mid)
    return (lo + hi) / 2


@dataclass(frozen=True)
class SeedEstimate:
    """Mean over seeds and its t-interval (ci_low / ci_high are None with fewer than 2 seeds)."""

    mean: float | None
    ci_low: float | None
    ci_high: float | None
    sd: float | None
    n_seeds: int
    seeds: list[int]
    values: list[float]
    ci: str = f"two-sided {CONFIDENCE:.0%} Student-t interval over seeds (n - 1 degrees of freedom)"

    def to_dict(self) -> dict:
        return asdict(self)


def t_interval(values: dict[int, float], confidence: float = CONFIDENCE) -> SeedEstimate:
    """Mean and t-interval of {seed: value}; NaN / None values are left out (their seed is not counted)."""
    kept = {s: float(v) for s, v in sorted(values.items()) if v is not None and not math.isnan(float(v))}
    xs = list(kept.values())
    n = len(xs)
    if n == 0:
        return SeedEstimate(None, None, None, None, 0, [], [])
    mean = sum(xs) / n
    if n < 2:
        return SeedEstimate(mean, None, None, None, 1, list(kept), xs)
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    half = t_quantile((1 + confidence) / 2, n - 1) * sd / math.sqrt(n)
    return SeedEstimate(mean, mean - half, mean + half, sd, n, list(kept), xs)


def paired_difference(variant: dict[int, float], baseline: dict[int, float]) -> SeedEstimate:
    """t-interval of variant[s] - baseline[s] over the seeds where both have a value."""
    def ok(v):
        return v is not None and not math.isnan(float(v))

    return t_interval({s: variant[s] - baseline[s] for s in variant if s in baseline and ok(variant[s]) and ok(baseline[s])})


def direction_reproduced(difference: SeedEstimate, paper_sign: int) -> str:
    """yes / no / inconclusive: does the interval of (variant - baseline) exclude 0 on the paper's side?"""
    if difference.ci_low is None:
        return INCONCLUSIVE
    if (paper_sign > 0 and difference.ci_low > 0) or (paper_sign < 0 and difference.ci_high < 0):
        return YES
    if (paper_sign > 0 and difference.ci_high < 0) or (paper_sign < 0 and difference.ci_low > 0):
        return NO
    return INCONCLUSIVE


# ------------------------------------------------------------------------------------------------ aggregation
def _lookup(results: dict, path: tuple[str, ...], model: str, dataset: str) -> float | None:
    node = results["metrics"]
    try:
        for key in path:
            node = node[key.format(model=model, dataset=dataset)]
    except (KeyError, TypeError):
        return None
    return report._value(node)


def aggregate(
    per_seed: dict[int, dict],
    *,
    baseline: str = "vanilla",
    paper_model: str = "depth_reg",
    domains: dict[str, list[str]] | None = None,
    planned_seeds: list[int] | None = None,
    seed_sources: dict[int, str] | None = None,
) -> dict:
    """Aggregate per-seed results.json dictionaries ({seed: results}) into the across-seed results.

    Args:
        baseline: the variant every paired difference is taken against (vanilla LeWM).
        paper_model: the variant that stands for the paper's model in the Table 1 section.
        domains: {"in": [datasets], "out": [datasets]}: which evaluated datasets play the paper's in-domain
            validation (Aigen-val) and out-of-domain (TartanGround) roles; each paper row is repeated per dataset.
        planned_seeds: every seed the study asked for; those missing from `per_seed` are listed as not finished.
        seed_sources: where each seed's results.json was read when not from `eval/seed<k>/` (a collected study
            folder), with the machine that trained it; named in the report.
    """
    seeds = sorted(per_seed)
    first = per_seed[seeds[0]]
    models = list(first["models"])
    others = [m for m in models if m != baseline]
    rows = []
    per_seed_rows = {s: {row.label: row for row in report.table_rows(r)} for s, r in per_seed.items()}
    for row in report.table_rows(first):
        values = {m: {s: report._value(per_seed_rows[s].get(row.label, report.Row("", None, {})).cells.get(m))
                      for s in seeds} for m in models}
        rows.append({
            "label": row.label,
            "direction": row.direction,
            "per_model": {m: t_interval(values[m]).to_dict() for m in models},
            "vs_baseline": {m: paired_difference(values[m], values[baseline]).to_dict()
                            for m in others if baseline in models},
        })
    paper_rows, not_evaluated = [], []
    for prow in PAPER_TABLE1:
        for dataset in (domains or {}).get(prow.domain, []):
            values = {m: {s: _lookup(per_seed[s], prow.path, m, dataset) for s in seeds} for m in models}
            if all(v is None for per_model in values.values() for v in per_model.values()):
                not_evaluated.append(f"{prow.label} — {dataset}")
                continue
            diffs = {m: paired_difference(values[m], values[baseline]) for m in others if baseline in models}
            paper_rows.append({
                "label": f"{prow.label} — {dataset}",
                "paper": _paper_dict(prow),
                "dataset": dataset,
                "per_model": {m: t_interval(values[m]).to_dict() for m in models},
                "vs_baseline": {m: d.to_dict() for m, d in diffs.items()},
                "paper_direction_reproduced": {m: direction_reproduced(d, prow.paper_sign) for m, d in diffs.items()},
            })
    return {
        "seeds": seeds,
        "seeds_not_finished": [s for s in planned_seeds or seeds if s not in per_seed],
        "models": models,
        "baseline": baseline,
        "paper_model": paper_model,
        "domains": domains or {},
        "confidence": CONFIDENCE,
        "interval": SeedEstimate.ci,
        "rule": "paper's direction reproduced: yes when the paired-difference interval (variant - baseline) "
                "excludes 0 on the paper's side, no when it excludes 0 on the other side, else inconclusive",
        "rows": rows,
        "paper_table1": paper_rows,
        "paper_rows_not_evaluated": not_evaluated,
        "per_seed_results": {str(s): (seed_sources or {}).get(s, f"eval/seed{s}/results.json") for s in seeds},
    }


def _paper_dict(row: PaperRow) -> dict:
    return {"vanilla": row.vanilla, "depth_reg": row.depth_reg, "dinov2": row.dinov2, "domain": row.domain,
            "higher_is_better": row.higher_is_better, "sign_depth_reg_minus_vanilla": row.paper_sign}


# ------------------------------------------------------------------------------------------------ report
def _fmt(x: float | None) -> str:
    return "–" if x is None else report._fmt(x)


def format_estimate(e: dict) -> str:
    if e["mean"] is None:
        return "–"
    if e["ci_low"] is None:
        return f"{_fmt(e['mean'])} (1 seed)"
    return f"{_fmt(e['mean'])} [{_fmt(e['ci_low'])}, {_fmt(e['ci_high'])}]"


def render_markdown(agg: dict) -> str:
    models, base, star = agg["models"], agg["baseline"], agg["paper_model"]
    others = [m for m in models if m != base]
    n = len(agg["seeds"])
    parts = [
        "# depth-wm comparison across seeds",
        "",
        f"Variants: {', '.join(models)}. Seeds: {', '.join(map(str, agg['seeds']))} (each variant trained once per "
        f"seed; every seed evaluated with the same data and settings). Cells: mean over seeds [{agg['interval']}]. "
        f"Differences are PAIRED by seed: variant − {base} within each seed, then the interval over seeds. "
        f"Per-seed reports with episode-bootstrap intervals: eval/seed<k>/report.md.",
        "",
    ]
    if agg.get("seeds_not_finished"):
        missing = agg["seeds_not_finished"]
        parts += [f"**Partial report**: {'seed' if len(missing) == 1 else 'seeds'} {', '.join(map(str, missing))} "
                  f"{'has' if len(missing) == 1 else 'have'} not finished training and evaluation yet; re-run "
                  "`depth-wm compare` with the same config to continue.", ""]
    collected = {s: src for s, src in agg["per_seed_results"].items() if not src.startswith("eval/")}
    if collected:
        parts += ["Seeds read from a collected study folder (trained and evaluated by an earlier run of the same "
                  "study definition): " + "; ".join(f"seed {s}: {src}" for s, src in collected.items())
                  + ".", ""]
    if n < 2:
        parts += [f"Only {n} seed: no across-seed interval exists, every direction is inconclusive.", ""]
    if agg["paper_table1"]:
        parts += ["## The paper's Table 1: direction reproduced?", "",
                  f"Rule: {agg['rule']}. The paper's direction is the sign of its depth-reg − vanilla value. "
                  f"Domains: in-domain = {', '.join(agg['domains'].get('in', [])) or '–'}; out-of-domain = "
                  f"{', '.join(agg['domains'].get('out', [])) or '–'}.", ""]
        if star in others:
            parts += [f"| Paper row | paper: vanilla → depth-reg | {base} | {star} | Δ {star} − {base} | "
                      "paper's direction reproduced |", "|---|---|---|---|---|---|"]
            for row in agg["paper_table1"]:
                p = row["paper"]
                arrow = report.UP if p["higher_is_better"] else report.DOWN
                parts.append(
                    f"| {row['label']} {arrow} | {p['vanilla']:g} → {p['depth_reg']:g} | "
                    f"{format_estimate(row['per_model'][base])} | {format_estimate(row['per_model'][star])} | "
                    f"{format_estimate(row['vs_baseline'][star])} | **{row['paper_direction_reproduced'][star]}** |")
            parts.append("")
        if agg["paper_rows_not_evaluated"]:
            parts += ["Paper rows this run did not evaluate (metric or horizon not asked for): "
                      + "; ".join(agg["paper_rows_not_evaluated"]) + ".", ""]
        ablations = [m for m in others if m != star]
        if ablations:
            parts += [f"### Every variant against {base} on the paper's rows", "",
                      "Each cell: Δ variant − " + base + " [interval] and whether it moves the metric the way the "
                      "paper's depth regularisation did. A control (capacity only, grayscale teacher) that "
                      "reproduces the direction as well as depth does means the effect is not depth's.", "",
                      "| Paper row | paper sign | " + " | ".join(others) + " |", "|---|---|" + "---|" * len(others)]
            for row in agg["paper_table1"]:
                sign = "+" if row["paper"]["sign_depth_reg_minus_vanilla"] > 0 else "−"
                cells = [f"{format_estimate(row['vs_baseline'][m])} {row['paper_direction_reproduced'][m]}"
                         for m in others]
                parts.append(f"| {row['label']} | {sign} | " + " | ".join(cells) + " |")
            parts.append("")
    else:
        parts += ["(No `paper_table:` domains in the compare config, so the paper's Table 1 rows are not mapped.)", ""]
    parts += ["## All metrics, mean over seeds", "", "| Metric | " + " | ".join(models) + " |",
              "|---|" + "---|" * len(models)]
    for row in agg["rows"]:
        arrow = f" {row['direction']}" if row["direction"] else ""
        parts.append(f"| {row['label']}{arrow} | " + " | ".join(format_estimate(row["per_model"][m]) for m in models) + " |")
    if others:
        parts += ["", f"## Paired differences, variant − {base}", "", "| Metric | " + " | ".join(others) + " |",
                  "|---|" + "---|" * len(others)]
        for row in agg["rows"]:
            arrow = f" {row['direction']}" if row["direction"] else ""
            parts.append(f"| {row['label']}{arrow} | " + " | ".join(format_estimate(row["vs_baseline"][m]) for m in others) + " |")
    parts += ["", "## Method", "", "```", __doc__.strip(), "```", ""]
    return "\n".join(parts)


def write_aggregate(out_dir: Path, per_seed: dict[int, dict], **kwargs) -> dict:
    """Write `<out_dir>/results.json` and `<out_dir>/report.md` (the across-seed report); returns the results."""
    agg = aggregate(per_seed, **kwargs)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, text in (("results.json", json.dumps(agg, indent=2, default=json_default)), ("report.md", render_markdown(agg))):
        tmp = out_dir / f".{name}.tmp"
        tmp.write_text(text)
        tmp.replace(out_dir / name)
    return agg


__all__ = ["aggregate", "direction_reproduced", "paired_difference", "t_interval", "t_quantile", "write_aggregate"]
