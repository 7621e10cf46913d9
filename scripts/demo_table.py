"""Write the README's demo table from a demo run's committed results.

    python scripts/demo_table.py [--results docs/results/demo] [--readme README.md] [--check]

`--results` holds `results.json` (the evaluation, outputs/demo/eval/results.json) and `plan.json` (closed loop,
outputs/demo/eval/plan/results.json) of a clean-clone `make demo`. The rows are the evaluation report's own
(eval/report.py), a selection of them; they replace what lies between the README's `<!-- demo-table -->` and
`<!-- /demo-table -->` markers. `--check` only says whether the README is up to date (exit 1 if not).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lerobot_depth_wm.eval.report import format_cell, table_rows

REPO = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- demo-table -->", "<!-- /demo-table -->"
ROWS = (  # (the report's row label, the README's label)
    ("VO probe held-out skill — field_val", "VO probe held-out skill — field_val ↑"),
    ("Latent effective rank (of D) — field_val", "Latent effective rank (of 192) — field_val ↑"),
    ("Latent variance share between episodes — field_val", "Latent variance share between episodes — field_val"),
    ("Surprise AUROC — field_val", "Surprise AUROC — field_val ↑"),
    ("Surprise AUROC — offroad", "Surprise AUROC — offroad (geometry shift) ↑"),
    ("Rollout goal sim. (h=10) — field_val", "Rollout goal sim. (h=10) — field_val ↑"),
    ("Rollout goal sim. (h=10) — offroad", "Rollout goal sim. (h=10) — offroad ↑"),
)


def _skill(vo_sanity: dict, name: str, dataset: str) -> str:
    try:
        return f"{vo_sanity[name][dataset]['heldout_skill']['value']:.3f}"
    except (KeyError, TypeError):
        return "–"


def demo_table(results: dict, plan: dict | None) -> str:
    models = list(results["models"])
    rows = {row.label: row for row in table_rows(results)}
    sanity = results["metrics"].get("vo_sanity", {})
    untrained = next((k for k in sanity if k.startswith("untrained")), None)
    refs = (f"oracle {_skill(sanity, 'oracle', 'field_val')}, raw pixels {_skill(sanity, 'raw pixels', 'field_val')}, "
            f"untrained {_skill(sanity, untrained, 'field_val') if untrained else '–'}")
    lines = ["| Metric | " + " | ".join(models) + " |", "|---" * (len(models) + 1) + "|"]
    for label, shown in ROWS:
        if label not in rows:
            continue
        if label.startswith("VO probe held-out skill"):
            shown = shown.replace(" ↑", f" ({refs}) ↑")
        lines.append(f"| {shown} | " + " | ".join(format_cell(rows[label].cells.get(m)) for m in models) + " |")
    if plan is not None:
        controllers = plan["controllers"]
        episodes = plan["settings"]["episodes"]

        def success(name: str) -> str:
            return f"{100 * controllers[name]['success']['value']:.0f} %"

        base = ", ".join(f"{c} {success(c)}" for c in ("forward", "oracle") if c in controllers)
        lines.append(f"| Closed-loop success ({episodes} episodes; {base}) ↑ | "
                     + " | ".join(success(m) if m in controllers else "–" for m in models) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, default=REPO / "docs" / "results" / "demo",
                        help="folder with the demo's results.json and plan.json (default: docs/results/demo)")
    parser.add_argument("--readme", type=Path, default=REPO / "README.md", help="the file whose table is rewritten")
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 when the table is out of date")
    args = parser.parse_args(argv)

    results_file, plan_file = args.results / "results.json", args.results / "plan.json"
    if not results_file.is_file():
        sys.exit(f"ERROR: {results_file} not found: copy outputs/demo/eval/results.json of a clean-clone "
                 "`make demo` there first.")
    plan = json.loads(plan_file.read_text()) if plan_file.is_file() else None
    table = demo_table(json.loads(results_file.read_text()), plan)
    readme = args.readme.read_text()
    if BEGIN not in readme or END not in readme:
        sys.exit(f"ERROR: {args.readme} has no {BEGIN} ... {END} markers around its demo table.")
    head, rest = readme.split(BEGIN, 1)
    updated = head + BEGIN + "\n" + table + "\n" + END + rest.split(END, 1)[1]
    if args.check:
        if updated != readme:
            print(f"{args.readme}: the demo table is not the one {results_file} gives; run scripts/demo_table.py")
            return 1
        return 0
    args.readme.write_text(updated)
    print(f"{args.readme}: demo table written from {results_file}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
