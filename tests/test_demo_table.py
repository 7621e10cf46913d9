"""scripts/demo_table.py: the README's demo table is the committed clean-clone demo's, row for row."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "demo_table.py"
RESULTS = REPO / "docs" / "results" / "demo"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=REPO)


def test_the_readme_demo_table_is_the_committed_demo_results():
    done = run("--check")
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_changed_result_is_caught_and_rewritten(tmp_path):
    results = json.loads((RESULTS / "results.json").read_text())
    skill = results["metrics"]["vo"]["vanilla"]["field_val"]["heldout_skill"]
    skill["value"] = skill["value"] + 0.5
    (tmp_path / "results.json").write_text(json.dumps(results))
    shutil.copy(RESULTS / "plan.json", tmp_path / "plan.json")
    readme = tmp_path / "README.md"
    shutil.copy(REPO / "README.md", readme)
    assert run("--results", str(tmp_path), "--readme", str(readme), "--check").returncode == 1
    assert run("--results", str(tmp_path), "--readme", str(readme)).returncode == 0
    assert f"{skill['value']:.4f}" in readme.read_text()
    assert run("--results", str(tmp_path), "--readme", str(readme), "--check").returncode == 0


def test_missing_results_or_markers_are_one_line_naming_the_file(tmp_path):
    done = run("--results", str(tmp_path))
    assert done.returncode == 1 and "results.json not found" in done.stderr and "make demo" in done.stderr
    shutil.copy(RESULTS / "results.json", tmp_path / "results.json")
    (tmp_path / "README.md").write_text("# no table here\n")
    done = run("--results", str(tmp_path), "--readme", str(tmp_path / "README.md"))
    assert done.returncode == 1 and "markers" in done.stderr and "Traceback" not in done.stderr
