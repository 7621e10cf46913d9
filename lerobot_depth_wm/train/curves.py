"""Learning curves of a `lerobot-train` run: one JSON line per optimizer step in `<output_dir>/curves.jsonl`.

LeRobot prints the policy's loss terms every `log_freq` steps and sends them to wandb when it is on; this
file keeps every step's terms (pred_loss, sigreg_loss, sigreg_floor, the depth term, latent_std,
effective_rank, episode_share) on disk whatever the logger, for plots and for telling a collapsed run from
a learning one (docs/training.md). Each line: {"step": k, "wall_s": unix time, <term>: value, ...}. A resumed
run first drops the lines after its checkpoint's step (`truncate_after`, as TensorBoard's purge_step does),
then appends: each step is in the file once.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

from lerobot_depth_wm.common.pretrained_files import resume_command
from lerobot_depth_wm.common.safe_write import DISK_FULL_ERRNOS, DiskFullError, free_bytes, human_bytes

CURVES_FILE = "curves.jsonl"

_active: "CurveLog | None" = None


class CurveLog:
    """Appends one line per step to `path` (created on the first line)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def write(self, step: int, values: dict[str, float]) -> None:
        row = {"step": int(step), "wall_s": round(time.time(), 3)}
        row.update({k: (float(v) if math.isfinite(float(v)) else None) for k, v in values.items()})
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as sink:
                sink.write(json.dumps(row) + "\n")
        except OSError as err:
            if err.errno not in DISK_FULL_ERRNOS:
                raise
            out = self.path.parent.absolute()
            raise DiskFullError(
                f"--output_dir {out}: {os.strerror(err.errno)} writing {self.path} at step {step} "
                f"({human_bytes(free_bytes(out))} free). Free space, then resume from the last checkpoint with "
                f"{resume_command(out)}."
            ) from None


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


def _rows(text: str) -> list[dict]:
    """The complete lines of a curves.jsonl (a line cut short by kill -9 is not one)."""
    rows = []
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and "step" in row:
            rows.append(row)
    return rows


def read_curves(path: str | Path) -> list[dict]:
    """The rows of a curves.jsonl, one per step (the last written wins, for files logged before resumes
    truncated them)."""
    rows = {int(row["step"]): row for row in _rows(Path(path).read_text())}
    return [rows[k] for k in sorted(rows)]


def truncate_after(path: str | Path, step: int) -> None:
    """Drop the lines of steps after `step` (a resume from that step logs them again). Atomic: the kept
    lines go to a temporary file renamed over `path`."""
    path = Path(path)
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    kept = [line for line in lines if (row := _rows(line)) and int(row[0]["step"]) <= step]
    if len(kept) == len(lines):
        return
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w") as sink:
        sink.write("".join(f"{line}\n" for line in kept))
        sink.flush()
        os.fsync(sink.fileno())
    os.replace(tmp, path)
