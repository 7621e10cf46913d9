"""scripts/collect_scaling.py: the scaling table's rows are the collected evaluations' numbers, budget by budget."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
from conftest import REPO_ROOT, load_script

STUDY = REPO_ROOT / "docs" / "results" / "study_cpu"  # the committed CPU study: 300 steps, float32, 3 seeds
SCRIPT = [sys.executable, str(REPO_ROOT / "scripts" / "collect_scaling.py")]


def test_rows_carry_each_runs_evaluation_plan_minutes_and_machine(tmp_path):
    out = tmp_path / "scaling"
    subprocess.run([*SCRIPT, "--budget", f"300:float32={STUDY}", "--out", str(out)], check=True, capture_output=True)
    runs = json.loads((out / "results.json").read_text())["runs"]
    variants = ("vanilla", "depth_reg", "capacity_only", "depth_only", "grayscale_teacher")  # the study's five
    assert {(r["variant"], r["seed"]) for r in runs} == {(v, s) for v in variants for s in (0, 1, 2)}
    assert (out / "scaling.png").stat().st_size > 10_000
    for run in runs:
        seed = f"seed{run['seed']}"
        results = json.loads((STUDY / seed / "results.json").read_text())["metrics"]
        plan = json.loads((STUDY / seed / "plan" / "results.json").read_text())["controllers"]
        vo = results["vo"][run["variant"]]["field_val"]["heldout_skill"]
        assert run["field_val"]["vo_skill"] == vo["value"] and run["field_val"]["vo_skill_ci"] == [vo["ci_low"], vo["ci_high"]]
        assert run["offroad"]["rank"] == results["latent_spread"][run["variant"]]["offroad"]["effective_rank"]
        reversal = results["surprise"][run["variant"]]["field_dusk"]["per_type"]["reversal"]["auroc"]["value"]
        assert run["field_dusk"]["reversal_auroc"] == reversal
        assert run["closed_loop_success"] == plan[run["variant"]]["success"]["value"]
        separation = results["surprise"][run["variant"]]["offroad"]["overall"]["separation"]["value"]
        assert run["offroad"]["surprise_separation"] == separation
        assert run["steps"] == 300 and run["dtype"] == "float32" and run["train_minutes"] > 5 and "cores" in run["cpu"]


def test_a_budget_that_is_not_what_the_runs_trained_is_refused(tmp_path):
    folder = tmp_path / "study"
    shutil.copytree(STUDY / "seed0", folder / "seed0")
    shutil.copytree(STUDY / "runs" / "seed0", folder / "runs" / "seed0")
    run = subprocess.run([*SCRIPT, "--budget", f"900={folder}", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert run.returncode != 0 and "300 steps trained, but --budget says 900" in run.stderr


def test_differences_are_paired_by_seed_with_a_t_interval_over_seeds(tmp_path):
    out = tmp_path / "scaling"
    subprocess.run([*SCRIPT, "--budget", f"300:float32={STUDY}", "--out", str(out)], check=True, capture_output=True)
    written = json.loads((out / "results.json").read_text())
    row = {(r["variant"], r["seed"]): r for r in written["runs"]}
    diffs = written["differences"]
    assert [d["variant"] for d in diffs] == ["depth_reg", "capacity_only", "depth_only", "grayscale_teacher"]
    for diff in diffs:
        assert diff["steps"] == 300 and diff["seeds"] == [0, 1, 2] and diff["baseline"] == "vanilla"
        per_seed = [row[(diff["variant"], s)]["field_val"]["vo_skill"] - row[("vanilla", s)]["field_val"]["vo_skill"]
                    for s in (0, 1, 2)]
        vo = diff["field_val"]["vo_skill"]
        mean = sum(per_seed) / 3
        sd = (sum((x - mean) ** 2 for x in per_seed) / 2) ** 0.5
        assert vo["values"] == pytest.approx(per_seed) and vo["mean"] == pytest.approx(mean)
        assert vo["ci_high"] - vo["mean"] == pytest.approx(4.303 * sd / 3 ** 0.5, rel=1e-3)  # t(0.975, 2 df)
    table = (out / "differences.md").read_text()
    depth_reg = diffs[0]["offroad"]["surprise_separation"]
    assert "| 300, float32 | depth_reg | 0, 1, 2 |" in table and f"{depth_reg['mean']:+.1f} [" in table


def test_the_across_seed_report_of_a_whole_study_is_the_studys_own(tmp_path):
    out = tmp_path / "scaling"
    subprocess.run([*SCRIPT, "--budget", f"300:float32={STUDY}", "--out", str(out)], check=True, capture_output=True)
    pooled = json.loads((out / "across_seeds" / "300_float32" / "results.json").read_text())
    study = json.loads((STUDY / "results.json").read_text())  # written by the compare run that evaluated all five
    assert pooled["models"] == study["models"] and pooled["seeds"] == [0, 1, 2]
    assert pooled["paper_table1"] == study["paper_table1"] and pooled["rows"] == study["rows"]
    assert "paper's direction reproduced" in (out / "across_seeds" / "300_float32" / "report.md").read_text()


def _one_model_study(folder, variant):
    """The committed study as if `variant` had been evaluated alone in each seed (its own results.json)."""
    others = {"vanilla", "depth_reg", "capacity_only", "depth_only", "grayscale_teacher"} - {variant}
    for seed in ("seed0", "seed1", "seed2"):
        results = json.loads((STUDY / seed / "results.json").read_text())
        results["models"] = {variant: results["models"][variant]}
        results["metrics"] = {metric: {k: v for k, v in entries.items() if k not in others}
                              for metric, entries in results["metrics"].items()}
        (folder / seed).mkdir(parents=True)
        (folder / seed / "results.json").write_text(json.dumps(results))
        (folder / "runs" / seed).mkdir(parents=True)
        shutil.copy(STUDY / "runs" / seed / f"{variant}.jsonl", folder / "runs" / seed)


def test_models_evaluated_apart_are_pooled_by_seed_unless_their_settings_differ(tmp_path):
    _one_model_study(tmp_path / "v", "vanilla")
    _one_model_study(tmp_path / "d", "depth_reg")
    cmd = [*SCRIPT, "--budget", f"300:float32={tmp_path / 'v'}", "--budget", f"300:float32={tmp_path / 'd'}",
           "--out", str(tmp_path / "o")]
    subprocess.run(cmd, check=True, capture_output=True)
    pooled = json.loads((tmp_path / "o" / "across_seeds" / "300_float32" / "results.json").read_text())
    study = json.loads((STUDY / "results.json").read_text())
    assert pooled["models"] == ["vanilla", "depth_reg"]
    for mine, theirs in zip(pooled["paper_table1"], study["paper_table1"], strict=True):
        assert mine["label"] == theirs["label"] and mine["vs_baseline"]["depth_reg"] == theirs["vs_baseline"]["depth_reg"]
        assert mine["paper_direction_reproduced"]["depth_reg"] == theirs["paper_direction_reproduced"]["depth_reg"]
    bad = tmp_path / "d" / "seed1" / "results.json"
    results = json.loads(bad.read_text())
    results["settings"]["vo_gap"] += 1
    bad.write_text(json.dumps(results))
    run = subprocess.run(cmd, capture_output=True, text=True)
    assert run.returncode != 0 and "evaluated with other settings or datasets" in run.stderr and str(bad) in run.stderr


def test_a_seed_repeated_in_another_dtype_is_marked_apart_not_counted_as_a_seed(tmp_path):
    bf16 = REPO_ROOT / "docs" / "results" / "scaling" / "steps300_bf16"  # seed 0 of vanilla and depth_reg in bf16
    out = tmp_path / "scaling"
    subprocess.run([*SCRIPT, "--budget", f"300:float32={STUDY}", "--budget", f"300={bf16}", "--out", str(out)],
                   check=True, capture_output=True)
    written = json.loads((out / "results.json").read_text())
    runs = written["runs"]
    assert sorted((r["variant"], r["seed"]) for r in runs if r["dtype"] == "bfloat16") == [("depth_reg", 0), ("vanilla", 0)]
    collect = load_script("collect_scaling")
    assert collect.line_dtype(runs) == "float32"
    for variant in ("vanilla", "depth_reg"):
        points, others = collect.plotted_points(runs, "vo_skill", variant)
        float32 = [r["field_val"]["vo_skill"] for r in runs if r["variant"] == variant and r["dtype"] == "float32"]
        assert points == {300: float32} and len(float32) == 3  # the study's three seeds, not four
        bf16_run = next(r for r in runs if r["variant"] == variant and r["dtype"] == "bfloat16")
        assert others == [(300, bf16_run["field_val"]["vo_skill"], "bfloat16")]
    # Each precision has its own paired difference: the bf16 seed does not join the float32 interval.
    keys = [(d["steps"], d["dtype"], d["variant"], d["seeds"]) for d in written["differences"] if d["variant"] == "depth_reg"]
    assert keys == [(300, "bfloat16", "depth_reg", [0]), (300, "float32", "depth_reg", [0, 1, 2])]
