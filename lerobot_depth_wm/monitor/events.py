"""Threshold calibration and events for `depth-wm monitor`.

The threshold is `scale x` the `percentile`-th percentile of surprise on plausible data: either a reference
dataset run through the same monitor (its clips are plausible by construction) or the first
`calibrate_seconds` of the stream itself (frames used for calibration are never flagged). A frame is
flagged when its surprise exceeds the threshold; flagged frames at most `merge_gap` frames apart form one
event (an interval with its peak).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def calibrate(surprise: np.ndarray, percentile: float, scale: float) -> float:
    """scale x the percentile of the finite surprise values (NaN = no surprise for that frame)."""
    values = np.asarray(surprise, dtype=np.float64)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        raise ValueError("no surprise values to calibrate on (the calibration data is shorter than the history).")
    return float(scale * np.percentile(values, percentile))


@dataclass(frozen=True)
class Event:
    start_frame: int
    end_frame: int  # inclusive
    start_stamp_ns: int
    end_stamp_ns: int
    peak_frame: int
    peak_surprise: float
    n_flagged: int

    def to_dict(self) -> dict:
        return asdict(self)


def find_events(surprise: np.ndarray, flags: np.ndarray, stamps_ns: np.ndarray, merge_gap: int = 2) -> list[Event]:
    """Group flagged frames into intervals (gaps of at most `merge_gap` unflagged frames are bridged)."""
    idx = np.flatnonzero(flags)
    events = []
    if len(idx) == 0:
        return events
    groups = np.split(idx, np.flatnonzero(np.diff(idx) > merge_gap + 1) + 1)
    for g in groups:
        peak = int(g[np.nanargmax(surprise[g])])
        events.append(Event(int(g[0]), int(g[-1]), int(stamps_ns[g[0]]), int(stamps_ns[g[-1]]), peak,
                            float(surprise[peak]), len(g)))
    return events
