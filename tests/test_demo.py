"""`depth-wm demo`: its config handling, and the whole pipeline end to end on a tiny version of the demo."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from lerobot_depth_wm.common.precision import auto_dtype, cpu_description
from lerobot_depth_wm.demo import DEFAULT_CONFIG, deep_update, demo_config
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval.compare import validate_config


def test_shipped_demo_config_is_a_valid_compare_config_in_both_modes():
    full = demo_config(DEFAULT_CONFIG, quick=False, output_dir=None)
    quick = demo_config(DEFAULT_CONFIG, quick=True, output_dir=None)
    for config in (full, quick):
        validate_config(config)
        assert "quick" not in config
        assert set(config["variants"]) == {"vanilla", "depth_reg"}
        assert config["evaluate"]["datasets"] == ["field", "field_val", "field_dusk", "offroad"]
    # The quick run lives in its own folder: nothing it reuses can come from the full demo, or vice versa.
    assert full["output_dir"] == "outputs/demo" and quick["output_dir"] == "outputs/demo-quick"
    for name, spec in quick["datasets"].items():
        assert Path(spec["root"]).is_relative_to("outputs/demo-quick"), name
    assert quick["datasets"]["field"]["convert"]["synthetic"]["n_frames"] < full["datasets"]["field"]["convert"]["synthetic"]["n_frames"]
    # Keys the quick block does not mention survive the merge.
    assert quick["datasets"]["field"]["convert"]["image_size"] == full["datasets"]["field"]["convert"]["image_size"]
    assert quick["train"]["config_path"] == full["train"]["config_path"]


def test_the_full_demo_is_the_study_recipe_that_learns():
    """The demo's models are the CPU study's seed 0 of vanilla and depth_reg: same data, recipe, seed and evaluation
    (the study's VO skill at that recipe is above raw pixels; shorter schedules are not)."""
    from lerobot_depth_wm.eval.compare import load_config

    demo = demo_config(DEFAULT_CONFIG, quick=False, output_dir=None)
    study = load_config(DEFAULT_CONFIG.parent / "study_cpu.yaml")
    assert demo["train"]["config_path"] == study["train"]["config_path"] == "configs/depth_lewm_cpu_study.json"
    assert "--seed=0" in demo["train"]["args"] and 0 in study["seeds"]
    for name in ("field", "field_dusk", "offroad"):
        assert demo["datasets"][name]["convert"] == study["datasets"][name]["convert"], name
    assert demo["evaluate"] == study["evaluate"]
    for variant in ("vanilla", "depth_reg"):
        assert demo["variants"][variant] == study["variants"][variant]


def test_output_dir_moves_every_dataset_below_it(tmp_path):
    config = demo_config(DEFAULT_CONFIG, quick=False, output_dir=tmp_path / "run")
    assert config["output_dir"] == str(tmp_path / "run")
    assert config["datasets"]["field_val"]["root"] == str(tmp_path / "run" / "data" / "field_val")


def test_deep_update_merges_mappings_and_replaces_lists():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 0}
    merged = deep_update(base, {"a": {"c": [3]}, "e": 5})
    assert merged == {"a": {"b": 1, "c": [3]}, "d": 0, "e": 5}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 0}  # the input is not modified


def test_missing_config_names_the_file_and_the_fix(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml not found.*--config"):
        demo_config(tmp_path / "nope.yaml", quick=False, output_dir=None)


@pytest.mark.slow
def test_demo_end_to_end_writes_the_report_with_every_metric_and_plot(tmp_path, monkeypatch):
    """The real pipeline (render, convert, lerobot-train x2, export, evaluate), sized down to ~1 minute."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    config = yaml.safe_load(DEFAULT_CONFIG.read_text())
    config["quick"] = deep_update(config["quick"], {
        "datasets": {
            "field": {"convert": {"image_size": 32, "val_episodes": 1,
                                  "synthetic": {"n_episodes": 3, "n_frames": 24, "image_size": 32}}},
            "offroad": {"convert": {"image_size": 32, "synthetic": {"n_episodes": 2, "n_frames": 24, "image_size": 32}}},
            "field_dusk": {"convert": {"image_size": 32,
                                       "synthetic": {"n_episodes": 2, "n_frames": 24, "image_size": 32}}},
        },
        "train": {"args": ["--steps=4", "--save_freq=4", "--batch_size=4", "--log_freq=2",
                           "--policy.image_size=32", "--policy.patch_size=8", "--policy.frameskip=1"]},
        "evaluate": {"options": {"rollout": {"horizons": [2, 4]}, "surprise": {"teleport_min_gap": 5, "max_clips": 50}}},
    })
    config_path = tmp_path / "demo.yaml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    monkeypatch.chdir(Path(DEFAULT_CONFIG).parents[2])  # the config's relative config_path is repo-relative

    from lerobot_depth_wm.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--config", str(config_path), "--output-dir", str(out)]) == 0

    report = (out / "report.md").read_text()
    assert "Wall time of this run:" in report and "train depth_reg (lerobot-train)" in report
    # It names the CPU and the dtype the trainings ran in (`dtype: auto` resolved on this machine).
    assert f"on {cpu_description()}" in report and f"training in {auto_dtype('cpu')}" in report
    for row in ("VO probe MSE", "Surprise separation", "Rollout goal sim. (h=4)", "Subspace overlap"):
        for dataset in ("field_val", "offroad"):
            if row == "Subspace overlap":
                assert "Subspace overlap" in report
            else:
                assert f"{row} — {dataset}" in report, (row, dataset)
    assert "| Metric | vanilla | depth_reg |" in report
    # The closed-loop smoke run: every variant and baseline has a row (configs/compare/demo.yaml `plan:`).
    assert "## Closed-loop goal reaching (plan)" in report and "plan (closed loop)" in report
    for controller in ("vanilla", "depth_reg", "random", "zero", "forward", "oracle"):
        assert f"| {controller} |" in report, controller
    # Every plot the report links exists, seen from the demo report's folder.
    links = [line.split("](")[1].split(")")[0] for line in report.splitlines() if line.startswith("![")]
    assert links, "the report links no plots"
    for link in links:
        assert (out / link).is_file(), link
    results = json.loads((out / "eval" / "results.json").read_text())
    assert set(results["models"]) == {"vanilla", "depth_reg"}
    exported = json.loads((out / "export" / "depth_reg" / "config.json").read_text())
    assert exported["replinear_rank"] == 0  # evaluated merged
