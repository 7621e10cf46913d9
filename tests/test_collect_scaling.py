"""scripts/collect_scaling.py: the scaling table's rows are the collected evaluations' numbers, budget by budget."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

from conftest import REPO_ROOT

STUDY = REPO_ROOT / "docs" / "results" / "study_cpu"  # the committed CPU study: 300 steps, float32, 3 seeds
SCRIPT = [sys.executable, str(REPO_ROOT / "scripts" / "collect_scaling.py")]


def test_rows_carry_each_runs_evaluation_plan_minutes_and_machine(tmp_path):
    out = tmp_path / "scaling"
    subprocess.run([*SCRIPT, "--budget", f"300:float32={STUDY}", "--out", str(out)], check=True, capture_output=True)
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert {(r["variant"], r["seed"]) for r in runs} == {(v, s) for v in ("vanilla", "depth_reg") for s in (0, 1, 2)}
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
        assert run["steps"] == 300 and run["dtype"] == "float32" and run["train_minutes"] > 5 and "cores" in run["cpu"]


def test_a_budget_that_is_not_what_the_runs_trained_is_refused(tmp_path):
    folder = tmp_path / "study"
    shutil.copytree(STUDY / "seed0", folder / "seed0")
    shutil.copytree(STUDY / "runs" / "seed0", folder / "runs" / "seed0")
    run = subprocess.run([*SCRIPT, "--budget", f"900={folder}", "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert run.returncode != 0 and "300 steps trained, but --budget says 900" in run.stderr
