"""Learning curves of a `lerobot-train` run: one JSON line per optimizer step in `<output_dir>/curves.jsonl`.

LeRobot prints the policy's loss terms every `log_freq` steps and sends them to wandb when it is on; this
file keeps every step's terms (pred_loss, sigreg_loss, sigreg_floor, the depth term, latent_std,
effective_rank, episode_share) on disk whatever the logger, for plots and for telling a collapsed run from
a learning one (docs/training.md). Each line: {"step": k, "wall_s": unix time, <term>: value, ...}. A resumed
run appends to the same file; `read_curves` keeps the last line of each step.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

CURVES_FILE = "curves.jsonl"

_active: "CurveLog | None" = None


class CurveLog:
    """Appends one line per step to `path` (created on the first line)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def write(self, step: int, values: dict[str, float]) -> None:
        row = {"step": int(step), "wall_s": round(time.time(), 3)}
        row.update({k: (float(v) if math.isfinite(float(v)) else None) for k, v in values.items()})
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as sink:
            sink.write(json.dumps(row) + "\n")


def start(output_dir: str | Path) -> CurveLog | None:
    """Log this process's training steps into `output_dir/curves.jsonl` (the main process of a run only)."""
    global _active
    if int(os.environ.get("RANK", "0")) != 0:
        _active = None
        return None
    _active = CurveLog(Path(output_dir) / CURVES_FILE)
    return _active


def record(step: int, values: dict[str, float]) -> None:
    """One training step's terms, when a run is being logged (`start`); otherwise nothing."""
    if _active is not None:
        _active.write(step, values)


def read_curves(path: str | Path) -> list[dict]:
    """The rows of a curves.jsonl, one per step (the last written wins: a resumed run re-logs its steps)."""
    rows: dict[int, dict] = {}
    for line in Path(path).read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            rows[int(row["step"])] = row
    return [rows[k] for k in sorted(rows)]
