"""`depth-wm compare`: config validation, the lerobot-train commands, and (slow) the whole chain."""

from __future__ import annotations

import json

import pytest

from conftest import REPO_ROOT, TINY_MODEL
from lerobot_depth_wm.errors import ConfigError
from lerobot_depth_wm.eval import compare


def _tiny_config(tmp_path, field, offroad) -> dict:
    policy = {"type": "depth_lewm", **TINY_MODEL, "device": "cpu", "push_to_hub": False, "dtype": "float32"}
    base = tmp_path / "tiny_policy.json"
    base.write_text(json.dumps({"policy": policy, "num_workers": 0, "seed": 0}))
    return {
        "output_dir": str(tmp_path / "cmp"),
        "datasets": {
            "field": {"root": str(field), "repo_id": "local/field"},
            "offroad": {"root": str(offroad), "repo_id": "local/offroad"},
        },
        "train": {"dataset": "field", "config_path": str(base), "args": ["--steps=2", "--save_freq=2", "--batch_size=4"]},
        "variants": {
            "vanilla": {"args": ["--policy.depth_weight=0.0", "--policy.replinear_rank=0"]},
            "depth_reg": {"args": []},
        },
        "evaluate": {
            "datasets": ["field", "offroad"],
            "options": {"rollout": {"horizons": [2, 4]}, "surprise": {"teleport_min_gap": 8}, "n_bootstrap": 50},
        },
    }


def test_shipped_compare_configs_are_valid():
    for path in sorted((REPO_ROOT / "configs" / "compare").glob("*.yaml")):
        config = compare.load_config(path)
        assert {"vanilla", "depth_reg"} <= set(config["variants"]), path
        compare.options_from_dict(config["evaluate"].get("options", {}))  # every option is known
        for variant in config["variants"]:
            cmd = compare.lerobot_train_command(config, variant, REPO_ROOT / "outputs" / "x")
            assert "--policy.push_to_hub=false" in cmd and any(a.startswith("--config_path=") for a in cmd)
            assert (REPO_ROOT / config["train"]["config_path"]).is_file()


def test_compare_config_errors_name_the_field(tmp_path):
    good = _tiny_config(tmp_path, tmp_path / "f", tmp_path / "o")
    bad = dict(good, train=dict(good["train"], dataset="nope"))
    with pytest.raises(ConfigError, match="train.dataset 'nope'"):
        compare.validate_config(bad)
    bad = dict(good, evaluate={"datasets": ["field", "mars"]})
    with pytest.raises(ConfigError, match="'mars'"):
        compare.validate_config(bad)
    with pytest.raises(ConfigError, match=r"Unknown evaluation option\(s\) \['colour'\]"):
        compare.options_from_dict({"colour": 1})
    (tmp_path / "c.yaml").write_text("output_dir: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        compare.load_config(tmp_path / "c.yaml")


def test_variant_commands_differ_only_by_the_variant_arguments(tmp_path):
    config = _tiny_config(tmp_path, tmp_path / "f", tmp_path / "o")
    a = compare.lerobot_train_command(config, "vanilla", tmp_path / "a")
    b = compare.lerobot_train_command(config, "depth_reg", tmp_path / "b")
    strip = lambda cmd: [x for x in cmd if not x.startswith(("--output_dir=", "--job_name="))]  # noqa: E731
    assert strip(a)[: len(strip(b))] == strip(b)
    assert strip(a)[len(strip(b)) :] == ["--policy.depth_weight=0.0", "--policy.replinear_rank=0"]


@pytest.mark.slow
def test_compare_converts_trains_exports_merged_and_evaluates(tmp_path):
    """The whole chain on the converter's synthetic domains: train on field, evaluate on field_val + offroad."""
    data = tmp_path / "data"
    config = _tiny_config(tmp_path, data / "field", data / "offroad")
    conv = {"source": "synthetic", "image_size": 32, "workers": 1, "progress": False}
    config["datasets"]["field"]["convert"] = {
        **conv, "val_episodes": 2, "synthetic": {"domain": "field", "n_episodes": 5, "n_frames": 24, "image_size": 32}}
    config["datasets"]["offroad"]["convert"] = {
        **conv, "synthetic": {"domain": "offroad", "n_episodes": 3, "n_frames": 24, "image_size": 32, "seed": 1}}
    config["datasets"]["field_val"] = {"root": str(data / "field_val"), "repo_id": "local/field_val"}
    config["evaluate"]["datasets"] = ["field_val", "offroad"]
    config["evaluate"]["options"]["probe_train"] = "field_val"
    results = compare.run_comparison(config)
    assert set(results["datasets"]) == {"field_val", "offroad"}
    assert results["datasets"]["field_val"]["n_episodes"] == 2
    out = tmp_path / "cmp"
    for variant in ("vanilla", "depth_reg"):
        exported = json.loads((out / "export" / variant / "config.json").read_text())
        assert exported["replinear_rank"] == 0  # merged: the deployable vanilla architecture
        assert (out / "export" / variant / "policy_preprocessor.json").is_file()
    assert set(results["models"]) == {"vanilla", "depth_reg"}
    assert results["models"]["depth_reg"]["config"]["depth_weight"] == pytest.approx(0.1)
    assert (out / "eval" / "report.md").is_file() and (out / "eval" / "rollout.png").is_file()
    # a second run reuses the trained checkpoints and exports (no lerobot-train), and re-evaluates
    lines = []
    compare.run_comparison(config, log=lines.append)
    assert any("reusing" in line for line in lines) and not any("training" in line for line in lines)
