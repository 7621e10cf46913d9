"""scripts/collect_study.py: what a study's docs folder receives, and the minutes each training is charged."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO_ROOT


def _curves(path, segments):
    """curves.jsonl of a run that logged each (first_step, last_step, start_wall_s, s_per_step) segment."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for first, last, start, per_step in segments:
        lines += [json.dumps({"step": k, "wall_s": start + (k - first) * per_step, "pred_loss": 0.1})
                  for k in range(first, last + 1)]
    path.write_text("\n".join(lines) + "\n")


def test_collect_study_copies_reports_and_charges_each_kept_step_once(tmp_path):
    study, dest = tmp_path / "study", tmp_path / "docs"
    _curves(study / "train" / "seed0" / "vanilla" / "curves.jsonl", [(1, 10, 0.0, 6.0)])
    # stopped after step 7 (checkpoint at 5), resumed an hour later: steps 6-7 trained twice, at 3 s a step
    _curves(study / "train" / "seed0" / "depth_reg" / "curves.jsonl", [(1, 7, 0.0, 3.0), (6, 10, 3600.0, 3.0)])
    (study / "eval" / "seed0" / "curves" / "vanilla").mkdir(parents=True)
    (study / "eval" / "seed0" / "curves" / "vanilla" / "heldout_curves.json").write_text("{}")
    (study / "eval" / "seed0" / "report.md").write_text("# seed 0")
    (study / "eval" / "seed0" / "rollout.png").write_bytes(b"png")
    (study / "report.md").write_text("# across seeds")
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "collect_study.py"), str(study), str(dest)], check=True)
    assert (dest / "report.md").read_text() == "# across seeds"
    assert (dest / "seed0" / "report.md").is_file() and (dest / "seed0" / "rollout.png").is_file()
    assert (dest / "seed0" / "curves" / "vanilla" / "heldout_curves.json").is_file()
    assert (dest / "runs" / "seed0" / "depth_reg.jsonl").is_file()
    rows = {line.split("|")[2].strip(): line.split("|")[3:6] for line in (dest / "timings.md").read_text().splitlines()
            if line.startswith("| seed0")}
    assert [c.strip() for c in rows["vanilla"]] == ["10", "1.0", "0"]  # 9 gaps of 6 s + the first at the median (6 s)
    assert [c.strip() for c in rows["depth_reg"]] == ["10", "0.5", "1"]  # 10 steps at 3 s; the hour is not counted


def test_collect_study_names_a_folder_that_is_not_a_study(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "collect_study.py"), str(tmp_path), str(tmp_path / "d")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "holds no train/ folder" in proc.stderr
