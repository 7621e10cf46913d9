"""Across-seed aggregation (eval/seeds.py) on known inputs: t-intervals, paired differences, the verdict rule."""

from __future__ import annotations

import math

import pytest

from lerobot_depth_wm.eval import seeds
from lerobot_depth_wm.eval.paper import PAPER_TABLE1


def test_t_quantiles_match_the_tables():
    # two-sided 95 % critical values of Student's t (any statistics textbook)
    for df, expected in ((1, 12.706), (2, 4.303), (4, 2.776), (10, 2.228), (30, 2.042)):
        assert seeds.t_quantile(0.975, df) == pytest.approx(expected, abs=1e-3)


def test_t_interval_of_known_values():
    e = seeds.t_interval({0: 1.0, 1: 2.0, 2: 3.0})  # mean 2, sd 1, half-width 4.303 / sqrt(3)
    assert e.mean == pytest.approx(2.0) and e.sd == pytest.approx(1.0) and e.n_seeds == 3
    assert e.ci_high - e.mean == pytest.approx(4.3027 / math.sqrt(3), rel=1e-4)
    assert e.mean - e.ci_low == pytest.approx(e.ci_high - e.mean)
    one = seeds.t_interval({5: 0.3, 6: float("nan"), 7: None})  # missing values do not count as seeds
    assert one.mean == 0.3 and one.ci_low is None and one.n_seeds == 1 and one.seeds == [5]


def test_paired_difference_removes_the_shared_seed_effect():
    # the seed effect (+0, +10, +20) is shared by both variants: unpaired intervals overlap widely,
    # the paired difference is exactly 0.5 in every seed (zero width).
    base = {0: 1.0, 1: 11.0, 2: 21.0}
    var = {0: 1.5, 1: 11.5, 2: 21.5, 3: 99.0}  # seed 3 has no baseline partner: left out
    d = seeds.paired_difference(var, base)
    assert d.seeds == [0, 1, 2] and d.mean == pytest.approx(0.5)
    assert d.ci_low == pytest.approx(0.5) and d.ci_high == pytest.approx(0.5)
    assert seeds.t_interval(var).ci_low < seeds.t_interval(base).ci_high


def test_direction_rule():
    rule = seeds.direction_reproduced
    up = seeds.t_interval({0: 0.1, 1: 0.2, 2: 0.15})   # interval above 0
    down = seeds.t_interval({0: -0.1, 1: -0.2, 2: -0.15})
    straddle = seeds.t_interval({0: -0.1, 1: 0.2, 2: 0.05})
    assert up.ci_low > 0 and down.ci_high < 0 and straddle.ci_low < 0 < straddle.ci_high
    assert (rule(up, +1), rule(up, -1)) == ("yes", "no")
    assert (rule(down, -1), rule(down, +1)) == ("yes", "no")
    assert rule(straddle, +1) == rule(straddle, -1) == "inconclusive"
    assert rule(seeds.t_interval({0: 5.0}), +1) == "inconclusive"  # one seed: no interval


def test_paper_directions_are_the_papers_table():
    signs = {(r.label, r.domain): r.paper_sign for r in PAPER_TABLE1}
    assert len(PAPER_TABLE1) == 9
    assert signs[("VO probe MSE", "in")] == -1  # depth lowers the probe error (0.0022 -> 0.0015)
    assert signs[("Rollout goal sim. (h=10)", "in")] == -1  # in domain depth is slightly worse (0.903 -> 0.890)
    assert signs[("Rollout goal sim. (h=20)", "out")] == +1
    assert signs[("Surprise separation", "out")] == +1


def _results(vo: dict[str, float], sep: dict[str, float]) -> dict:
    """A minimal results.json of two models on one dataset (the layout eval/suite.py writes)."""
    cell = lambda v: {"value": v, "ci_low": v, "ci_high": v, "n": 10, "n_groups": 1, "ci": "x"}  # noqa: E731
    return {
        "models": {m: {} for m in vo},
        "datasets": {"val": {}},
        "settings": {"rollout": {"horizons": []}},
        "metrics": {
            "vo": {m: {"val": {"mse": cell(v), "mse_raw": cell(v)}} for m, v in vo.items()},
            "surprise": {m: {"val": {"overall": {"separation": cell(s), "accuracy": cell(0.5), "auroc": cell(0.5)}}}
                         for m, s in sep.items()},
        },
    }


def test_aggregate_and_report_on_known_per_seed_results(tmp_path):
    per_seed = {
        0: _results({"vanilla": 1.0, "depth_reg": 0.8}, {"vanilla": 0.10, "depth_reg": 0.09}),
        1: _results({"vanilla": 2.0, "depth_reg": 1.75}, {"vanilla": 0.20, "depth_reg": 0.21}),
        2: _results({"vanilla": 3.0, "depth_reg": 2.85}, {"vanilla": 0.30, "depth_reg": 0.30}),
    }
    agg = seeds.write_aggregate(tmp_path, per_seed, domains={"in": ["val"], "out": []})
    rows = {r["label"]: r for r in agg["paper_table1"]}
    vo = rows["VO probe MSE — val"]
    assert vo["per_model"]["vanilla"]["mean"] == pytest.approx(2.0)
    assert vo["vs_baseline"]["depth_reg"]["values"] == pytest.approx([-0.2, -0.25, -0.15])
    assert vo["paper_direction_reproduced"]["depth_reg"] == "yes"  # mean -0.2, sd 0.05: [-0.32, -0.08] < 0
    assert rows["Surprise separation — val"]["paper_direction_reproduced"]["depth_reg"] == "inconclusive"
    assert {r["label"] for r in agg["paper_table1"]} == {"VO probe MSE — val", "Surprise separation — val"}
    all_rows = {r["label"]: r for r in agg["rows"]}
    assert all_rows["VO probe MSE — val"]["vs_baseline"]["depth_reg"]["mean"] == pytest.approx(-0.2)
    text = (tmp_path / "report.md").read_text()
    assert "| VO probe MSE — val ↓ | 0.0022 → 0.0015 |" in text and "**yes**" in text and "**inconclusive**" in text
    assert (tmp_path / "results.json").is_file()
