"""The argparse type of every float flag of `depth-wm`: finite numbers only, within a range where one applies.

`float("nan")` and `float("inf")` parse, and NaN passes every comparison-based range check (`nan <= 0` is
False), so a plain `type=float` let `--scale nan` write a monitor run whose threshold is NaN. With
`type=finite_float` or `type=float_in(...)` such values are usage errors: the CLI prints the subcommand's
usage and one `ERROR: --flag VALUE: ...` line and exits 1 before any work (lerobot_depth_wm/cli.py).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


class FlagValueError(argparse.ArgumentTypeError):
    """A float flag's value is not a finite number or lies outside the flag's range."""

    def __init__(self, text: str, reason: str):
        super().__init__(f"{text}: {reason}")
        self.text, self.reason = text, reason


def _parse(text: str, allowed: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FlagValueError(text, f"not a number; give {allowed}.") from None
    if not math.isfinite(value):
        raise FlagValueError(text, f"not a finite number; give {allowed}.")
    return value


def float_in(low: float | None = None, high: float | None = None, *, low_open: bool = False,
             high_open: bool = False) -> Callable[[str], float]:
    """A type accepting finite floats in [low, high] (a bound None is unbounded; `*_open` excludes it)."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    allowed = "a finite number" + (" " + " and ".join(parts) if parts else "")

    def parse(text: str) -> float:
        value = _parse(text, allowed)
        if low is not None and (value < low or (low_open and value == low)):
            raise FlagValueError(text, f"out of range; give {allowed}.")
        if high is not None and (value > high or (high_open and value == high)):
            raise FlagValueError(text, f"out of range; give {allowed}.")
        return value

    parse.__name__ = "finite float"  # argparse names the type in its own messages
    return parse


finite_float = float_in()
