"""Uncertainty for every reported number: episode-level bootstrap confidence intervals.

Frames of one episode are strongly correlated, so resampling frames would give intervals that are far too
narrow. Every metric here is resampled at the level of its independent unit (episodes, or clips/windows
grouped by episode): draw the groups with replacement, recompute the statistic on the concatenated
members, and report the percentile interval.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

DEFAULT_N_BOOTSTRAP = 1000
DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its sample size and confidence interval.

    Args:
        value: the statistic on all data.
        ci_low / ci_high: percentile bootstrap interval (equal to `value` when there is one group).
        n: number of samples (frames, clips, windows or points) the statistic uses.
        n_groups: number of independent groups (episodes) that were resampled.
        ci: how the interval was computed, for the report.
    """

    value: float
    ci_low: float
    ci_high: float
    n: int
    n_groups: int
    ci: str

    def to_dict(self) -> dict:
        return asdict(self)


def group_bootstrap(
    statistic: Callable[[np.ndarray], float],
    groups: np.ndarray,
    *,
    n_bootstrap: int = DEFAULT_N_BOOTSTRAP,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Estimate:
    """Bootstrap `statistic(indices)` by resampling the distinct values of `groups` with replacement.

    Args:
        statistic: maps an index array into the samples (may contain repeats) to a float.
        groups: (n,) group label of each sample (e.g. its episode index).
    """
    groups = np.asarray(groups)
    n = len(groups)
    if n == 0:
        nan = float("nan")
        return Estimate(nan, nan, nan, 0, 0, "no samples")
    value = float(statistic(np.arange(n)))
    labels, inverse = np.unique(groups, return_inverse=True)
    members = [np.flatnonzero(inverse == g) for g in range(len(labels))]
    label = f"episode bootstrap, {n_bootstrap} resamples, {confidence:.0%} percentile"
    if len(labels) < 2:
        return Estimate(value, value, value, n, len(labels), "single group: no interval")
    rng = np.random.default_rng(seed)
    draws = np.empty(n_bootstrap)
    for b in range(n_bootstrap):
        picked = rng.integers(0, len(labels), size=len(labels))
        draws[b] = statistic(np.concatenate([members[g] for g in picked]))
    alpha = (1.0 - confidence) / 2.0
    low, high = np.nanquantile(draws, [alpha, 1.0 - alpha])
    return Estimate(value, float(low), float(high), n, len(labels), label)


def mean_estimate(values: np.ndarray, groups: np.ndarray, **kwargs) -> Estimate:
    """Mean of `values` with an episode-level bootstrap interval."""
    values = np.asarray(values, dtype=np.float64)
    return group_bootstrap(lambda idx: float(values[idx].mean()), groups, **kwargs)


def auroc(negatives: np.ndarray, positives: np.ndarray) -> float:
    """Area under the ROC curve = P(positive > negative) + 0.5 P(tie) (Mann-Whitney U / (n_pos n_neg))."""
    negatives = np.asarray(negatives, dtype=np.float64)
    positives = np.asarray(positives, dtype=np.float64)
    if len(negatives) == 0 or len(positives) == 0:
        return float("nan")
    scores = np.concatenate([negatives, positives])
    # average ranks (1-based) with ties sharing their mean rank
    order = np.argsort(scores, kind="mergesort")
    sorted_scores = scores[order]
    ranks = np.empty(len(scores))
    start = 0
    while start < len(scores):
        stop = start
        while stop + 1 < len(scores) and sorted_scores[stop + 1] == sorted_scores[start]:
            stop += 1
        ranks[order[start : stop + 1]] = 0.5 * (start + stop) + 1.0
        start = stop + 1
    rank_sum_pos = ranks[len(negatives) :].sum()
    n_pos, n_neg = len(positives), len(negatives)
    return float((rank_sum_pos - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))
