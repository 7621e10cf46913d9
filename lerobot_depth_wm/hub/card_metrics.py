"""The numbers of one model from a `depth-wm eval` results.json, as the entries of its model card
(`depth-wm push --results`): the report's Table-1 rows of that model's column, with their intervals and the
Hub ids of the datasets."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.hub.model_card import CardMetric


def _flatten_numbers(tree: Any, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], float]]:
    """(key path, value) for every finite number in a nested JSON object (lists indexed by position)."""
    if isinstance(tree, bool):
        return
    if isinstance(tree, (int, float)):
        if math.isfinite(tree):
            yield prefix, float(tree)
    elif isinstance(tree, dict):
        for key, value in tree.items():
            yield from _flatten_numbers(value, (*prefix, str(key)))
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            yield from _flatten_numbers(value, (*prefix, str(i)))


def load_results(path: str | Path | None) -> dict | None:
    """Read an evaluation results.json (any nesting; every numeric leaf becomes one card entry)."""
    if path is None:
        return None
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"--results {path}: file not found. Pass the results.json written by `depth-wm eval`.")
    try:
        results = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"--results {path}: not valid JSON ({err}).") from err
    if not isinstance(results, dict) or not any(True for _ in _flatten_numbers(results)):
        raise ConfigError(f"--results {path}: expected a JSON object with numeric results, found none.")
    return results


def card_metrics(
    results: dict, *, model: str | None = None, model_dir: Path | None = None
) -> tuple[list[CardMetric], str | None]:
    """The numbers of ONE model from a results.json, and that model's name in it.

    `depth-wm eval` results (keys settings/models/datasets/metrics) give the Table-1 rows of the chosen
    column: `model`, else the only model, else the model evaluated from `model_dir`. Any other JSON
    object gives every numeric leaf (dataset = first key).
    """
    if not {"models", "datasets", "metrics"} <= set(results):
        return [
            CardMetric(path[0] if len(path) > 1 else "eval", "/".join(path[1:]) if len(path) > 1 else path[0], value)
            for path, value in _flatten_numbers(results)
        ], None
    from lerobot_depth_wm.eval.report import table_rows

    names = list(results["models"])
    if model is None and len(names) == 1:
        model = names[0]
    elif model is None and model_dir is not None:
        here = model_dir.resolve()
        matches = [
            m for m, info in results["models"].items()
            if here in {Path(info.get(k) or "/nonexistent").resolve() for k in ("path", "location")}
        ]
        model = matches[0] if len(matches) == 1 else None
    if model not in results["models"]:
        raise ConfigError(
            f"results.json holds models {names}; choose the column of this policy with --results-model NAME."
        )
    hub_ids = {d: info["location"] for d, info in results["datasets"].items() if info.get("local") is False}
    metrics = []
    for row in table_rows(results):
        cell = row.cells.get(model)
        value = cell.get("value") if isinstance(cell, dict) else cell
        if value is None or not math.isfinite(float(value)):
            continue
        label, _, dataset = row.label.partition(" — ")
        ci = (cell["ci_low"], cell["ci_high"]) if isinstance(cell, dict) and cell.get("n_groups", 0) >= 2 else None
        metrics.append(CardMetric(dataset or "all", label, float(value), ci, hub_ids.get(dataset)))
    return metrics, model
