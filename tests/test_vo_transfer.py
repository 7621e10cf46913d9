"""scripts/vo_transfer.py: the fit-on x tested-on matrix is the evaluation's own VO probe, on two synthetic fields."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import REPO_ROOT
from lerobot_depth_wm.cli import main
from lerobot_depth_wm.eval import suite
from lerobot_depth_wm.eval.data import load_dataset, parse_source


@pytest.fixture(scope="module")
def two_fields(tmp_path_factory):
    """Two built-in fields (generator seeds 3 and 7: other rows, plants, soil, tree line), 6 episodes x 40 frames."""
    root = tmp_path_factory.mktemp("fields")
    for seed in (3, 7):
        rc = main(["convert", "synthetic", "--domain", "field", "--episodes", "6", "--frames", "40", "--image-size", "32",
                   "--seed", str(seed), "--repo-id", f"local/f{seed}", "--root", str(root / f"f{seed}"), "--workers", "1",
                   "--no-progress"])
        assert rc == 0
    return {name: root / name for name in ("f3", "f7")}


@pytest.mark.slow
def test_the_matrix_is_the_evaluations_probe_and_the_oracle_transfers_between_fields(two_fields, tmp_path):
    out = tmp_path / "matrix.json"
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "vo_transfer.py"),
                    *[a for name, root in two_fields.items() for a in ("--dataset", f"{name}={root}")],
                    "--vo-gap", "2", "--out", str(out)], check=True, capture_output=True)
    skill = json.loads(out.read_text())["heldout_skill"]
    assert set(skill) == {"raw pixels", "oracle"} and set(skill["oracle"]) == {"f3", "f7"}
    for fit in ("f3", "f7"):
        for test in ("f3", "f7"):
            assert skill["oracle"][fit][test] > 0.99, (fit, test)  # the motion is the same in both fields
    # each row is what `depth-wm eval --probe-train FIT --vo-gap 2` reports for the raw-pixel sanity row
    data = {name: load_dataset(parse_source(f"{name}={root}", what="--dataset")) for name, root in two_fields.items()}
    for fit in ("f3", "f7"):
        rows = suite._vo_raw_pixels(data, suite.EvalOptions(metrics=("vo",), probe_train=fit, vo_gap=2), [])
        assert {test: r["heldout_skill"]["value"] for test, r in rows.items()} == skill["raw pixels"][fit]
