"""scripts/collect_study.py: what a study's docs folder receives, and the minutes each training is charged."""

from __future__ import annotations

import json
import subprocess
import sys

import yaml

from conftest import REPO_ROOT
from lerobot_depth_wm.eval import compare


def _curves(path, segments):
    """curves.jsonl of a run that logged each (first_step, last_step, start_wall_s, s_per_step) segment."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for first, last, start, per_step in segments:
        lines += [json.dumps({"step": k, "wall_s": start + (k - first) * per_step, "pred_loss": 0.1})
                  for k in range(first, last + 1)]
    path.write_text("\n".join(lines) + "\n")


def _config(tmp_path, study, variants=("vanilla",)):
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({
        "output_dir": str(study), "datasets": {"field": {"root": str(tmp_path / "field"), "repo_id": "local/field"}},
        "train": {"dataset": "field", "config_path": str(REPO_ROOT / "configs" / "depth_lewm_cpu_study.json")},
        "variants": {v: {"args": []} for v in variants}, "evaluate": {"datasets": ["field"]}, "seeds": [0, 1]}))
    return path


def _collect(config, study, dest, *flags, **kw):
    return subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "collect_study.py"), "--config", str(config),
                           str(study), str(dest), *flags], **kw)


def test_collect_study_copies_reports_and_charges_each_kept_step_once(tmp_path):
    study, dest = tmp_path / "study", tmp_path / "docs"
    _curves(study / "train" / "seed0" / "vanilla" / "curves.jsonl", [(1, 10, 0.0, 6.0)])
    # stopped after step 7 (checkpoint at 5), resumed an hour later: steps 6-7 trained twice, at 3 s a step
    _curves(study / "train" / "seed0" / "depth_reg" / "curves.jsonl", [(1, 7, 0.0, 3.0), (6, 10, 3600.0, 3.0)])
    (study / "eval" / "seed0" / "curves" / "vanilla").mkdir(parents=True)
    (study / "eval" / "seed0" / "curves" / "vanilla" / "heldout_curves.json").write_text("{}")
    (study / "eval" / "seed0" / "report.md").write_text("# seed 0")
    (study / "eval" / "seed0" / "rollout.png").write_bytes(b"png")
    (study / "eval" / "seed0" / compare.EVAL_INPUTS).write_text(json.dumps({"exports": {"vanilla": "ab12"}}))
    (study / "eval" / "seed1").mkdir()  # evaluation not finished: no compare_inputs.json
    (study / "report.md").write_text("# across seeds")
    # a run collected earlier, on another machine, whose output_dir is gone: kept, with its machine
    _curves(dest / "runs" / "seed2" / "vanilla.jsonl", [(1, 4, 0.0, 60.0)])
    (dest / "runs" / "machines.json").write_text(json.dumps({"seed2/vanilla": "Other CPU, 2 cores"}))
    config = _config(tmp_path, study)
    _collect(config, study, dest, check=True)
    assert (dest / "report.md").read_text() == "# across seeds"
    assert (dest / "seed0" / "report.md").is_file() and (dest / "seed0" / "rollout.png").is_file()
    assert (dest / "seed0" / "curves" / "vanilla" / "heldout_curves.json").is_file()
    assert (dest / "runs" / "seed0" / "depth_reg.jsonl").is_file()
    # the finished seed carries the study definition it was run with, so it can be pooled later
    record = json.loads((dest / "seed0" / compare.SEED_RECORD).read_text())
    assert record["study"] == compare.study_definition(compare.load_config(config))
    assert record["exports"] == {"vanilla": "ab12"} and "cores" in record["machine"]
    assert not (dest / "seed1" / compare.SEED_RECORD).exists()
    rows = {(line.split("|")[1].strip(), line.split("|")[2].strip()): [c.strip() for c in line.split("|")[3:7]]
            for line in (dest / "timings.md").read_text().splitlines() if line.startswith("| seed")}
    assert rows[("seed0", "vanilla")][:3] == ["10", "1.0", "0"]  # 9 gaps of 6 s + the first at the median (6 s)
    assert rows[("seed0", "depth_reg")][:3] == ["10", "0.5", "1"]  # 10 steps at 3 s; the hour is not counted
    assert rows[("seed0", "vanilla")][3] == record["machine"]
    assert rows[("seed2", "vanilla")] == ["4", "4.0", "0", "Other CPU, 2 cores"]


def test_collect_study_names_a_folder_that_is_not_a_study(tmp_path):
    proc = _collect(_config(tmp_path, tmp_path), tmp_path, tmp_path / "d", capture_output=True, text=True)
    assert proc.returncode == 2 and "holds no train/ folder" in proc.stderr


def test_a_seed_evaluated_for_some_variants_only_is_copied_but_not_recorded_as_a_whole_seed(tmp_path):
    study, dest = tmp_path / "study", tmp_path / "docs"
    _curves(study / "train" / "seed0" / "vanilla" / "curves.jsonl", [(1, 4, 0.0, 1.0)])
    (study / "eval" / "seed0").mkdir(parents=True)
    (study / "eval" / "seed0" / "results.json").write_text("{}")
    (study / "eval" / "seed0" / compare.EVAL_INPUTS).write_text(json.dumps({"exports": {"vanilla": "ab12"}}))
    config = yaml.safe_load(_config(tmp_path, study).read_text())
    config["variants"]["depth_reg"] = {"args": []}  # `compare --only-variants vanilla` evaluated one of two
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(config))
    (dest / "seed0").mkdir(parents=True)
    (dest / "seed0" / compare.SEED_RECORD).write_text("{}")  # left by an earlier, whole collection
    done = _collect(tmp_path / "study.yaml", study, dest, check=True, capture_output=True, text=True)
    assert (dest / "seed0" / "results.json").is_file()
    assert not (dest / "seed0" / compare.SEED_RECORD).exists()
    assert "evaluated ['vanilla'] only (not ['depth_reg'])" in done.stdout


def test_a_narrower_evaluation_is_not_collected_over_a_wider_one(tmp_path):
    study, dest = tmp_path / "study", tmp_path / "docs"
    (study / "train").mkdir(parents=True)
    (study / "eval" / "seed0").mkdir(parents=True)
    (study / "eval" / "seed0" / "results.json").write_text(json.dumps({"models": {"depth_reg": {}}}))
    (dest / "seed0").mkdir(parents=True)
    wider = json.dumps({"models": {"vanilla": {}, "supervised": {}}})
    (dest / "seed0" / "results.json").write_text(wider)
    done = _collect(_config(tmp_path, study), study, dest, capture_output=True, text=True)
    assert done.returncode == 2
    assert "holds models ['supervised', 'vanilla'] that" in done.stderr and "Collect it into another folder" in done.stderr
    assert (dest / "seed0" / "results.json").read_text() == wider


def test_only_seeds_and_variants_collect_one_model_of_an_output_dir_that_holds_others(tmp_path):
    study, dest = tmp_path / "study", tmp_path / "docs"
    for seed, variant in (("seed0", "vanilla"), ("seed0", "depth_reg"), ("seed1", "vanilla")):
        _curves(study / "train" / seed / variant / "curves.jsonl", [(1, 10, 0.0, 3.0)])
    for seed, variant in (("seed0", "vanilla"), ("seed0", "depth_reg"), ("seed1", "vanilla")):  # curves left by earlier runs
        (study / "eval" / seed / "curves" / variant).mkdir(parents=True)
        (study / "eval" / seed / "curves" / variant / "heldout_curves.json").write_text("{}")
    (study / "eval" / "seed0" / "results.json").write_text(json.dumps({"models": {"depth_reg": {}}}))
    (study / "eval" / "seed1" / "results.json").write_text(json.dumps({"models": {"vanilla": {}}}))
    (study / "report.md").write_text("# across seeds")
    config = _config(tmp_path, study, variants=("vanilla", "depth_reg"))
    bad = _collect(config, study, dest, "--only-variants", "depth_rge", capture_output=True, text=True)
    assert bad.returncode == 2 and "--only-variants ['depth_rge']: not variants of" in bad.stderr and not dest.exists()
    _collect(config, study, dest, "--only-seeds", "0", "--only-variants", "depth_reg", check=True, capture_output=True)
    files = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert files == ["runs/machines.json", "runs/seed0/depth_reg.jsonl", "seed0/curves/depth_reg/heldout_curves.json",
                     "seed0/results.json", "timings.md"]
    assert list(json.loads((dest / "runs" / "machines.json").read_text())) == ["seed0/depth_reg"]
    assert "| seed0 | depth_reg | 10 |" in (dest / "timings.md").read_text() and "vanilla" not in (dest / "timings.md").read_text()
