"""`depth-wm compare`: config validation, the lerobot-train commands, and (slow) the whole chain."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
import yaml

from conftest import REPO_ROOT, TINY_MODEL
from lerobot_depth_wm.common.errors import ConfigError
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
        "train": {"dataset": "field", "config_path": str(base), "args": ["--steps=2", "--save_freq=2", "--batch_size=4", "--log_freq=1"]},
        "variants": {
            "vanilla": {"args": ["--policy.depth_weight=0.0", "--policy.replinear_rank=0"]},
            "depth_reg": {"args": []},
        },
        "evaluate": {
            "datasets": ["field", "offroad"],
            "options": {"rollout": {"horizons": [2, 4]}, "surprise": {"teleport_min_gap": 8}, "n_bootstrap": 50},
        },
    }


# Every variant of the study (configs/compare/study_cpu.yaml), at test sizes.
ALL_VARIANTS = {
    "vanilla": {"args": ["--policy.depth_weight=0.0", "--policy.replinear_rank=0"]},
    "depth_reg": {"args": []},
    "capacity_only": {"args": ["--policy.depth_weight=0.0"]},
    "depth_only": {"args": ["--policy.replinear_rank=0"]},
    "grayscale_teacher": {"args": ["--policy.aux_teacher=grayscale"]},
    "dinov2_random": {
        "args": ["--policy.encoder_type=dinov2", "--policy.depth_weight=0.0", "--policy.replinear_rank=0"],
        "dinov2_random": {"hidden_size": 24, "num_hidden_layers": 1, "num_attention_heads": 2,
                          "intermediate_size": 48, "patch_size": 8, "image_size": 32},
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
    study = compare.load_config(REPO_ROOT / "configs" / "compare" / "study_cpu.yaml")
    # the study leaves out only the random-weight DINOv2 stand-in (a frozen random-feature baseline)
    assert set(study["variants"]) == set(ALL_VARIANTS) - {"dinov2_random"} and study["seeds"] == [0, 1, 2]
    assert {"field_val", "field_dusk", "offroad"} <= set(study["evaluate"]["datasets"])
    for name in study["variants"]:  # the test's variants are the study's, argument for argument
        spec = ALL_VARIANTS[name]
        assert study["variants"][name]["args"] == spec["args"], name


def test_seeds_give_each_run_its_own_seed_and_folder(tmp_path, capsys):
    config = dict(_tiny_config(tmp_path, tmp_path / "f", tmp_path / "o"), seeds=[0, 7])
    assert compare.seed_runs(config) == [(0, "seed0"), (7, "seed7")]
    cmd = compare.lerobot_train_command(config, "depth_reg", compare.train_dir_of(config, "depth_reg", 7), seed=7)
    assert cmd[-1] == "--seed=7" and f"--output_dir={tmp_path / 'cmp' / 'train' / 'seed7' / 'depth_reg'}" in cmd
    assert compare.run_comparison(config, dry_run=True, log=print) is None
    out = capsys.readouterr().out
    assert out.count("--seed=0") == 2 and out.count("--seed=7") == 2 and not (tmp_path / "cmp").exists()
    for bad in ([], [0, 0], "0,1", [0.5]):
        with pytest.raises(ConfigError, match="`seeds` must be a non-empty list of distinct integers"):
            compare.validate_config(dict(config, seeds=bad))
    with pytest.raises(ConfigError, match=r"paper_table.out_of_domain entry 'mars' is not one of evaluate.datasets"):
        compare.validate_config(dict(config, paper_table={"out_of_domain": ["mars"]}))
    with pytest.raises(ConfigError, match=r"paper_table.model 'depth_only' is not one of the variants"):
        compare.validate_config(dict(config, paper_table={"model": "depth_only"}))


def test_report_only_needs_a_finished_seed(tmp_path):
    config = dict(_tiny_config(tmp_path, tmp_path / "f", tmp_path / "o"), seeds=[0, 1])
    with pytest.raises(compare.CompareError, match=r"no seed of \[0, 1\] has a finished evaluation"):
        compare.report_finished_seeds(config)
    config.pop("seeds")
    with pytest.raises(compare.CompareError, match="has no `seeds:`"):
        compare.report_finished_seeds(config)


def test_a_collected_seed_is_pooled_only_from_the_same_study_definition(tmp_path):
    config = dict(_tiny_config(tmp_path, tmp_path / "f", tmp_path / "o"), seeds=[0, 1])
    folder = tmp_path / "docs" / "seed0"
    folder.mkdir(parents=True)
    assert compare.collected_seed(config, folder) is None  # no study_inputs.json: not a finished seed
    (folder / compare.SEED_RECORD).write_text(json.dumps({"study": compare.study_definition(config)}))
    with pytest.raises(compare.CompareError, match=r"seed0: a collected seed needs study_inputs.json .* results.json"):
        compare.collected_seed(config, folder)
    (folder / "results.json").write_text(json.dumps({"models": {}, "machine": "x"}))
    assert compare.collected_seed(config, folder)["collected"] == {}
    other = dict(config, evaluate=dict(config["evaluate"], options={"n_bootstrap": 10}),
                 variants=dict(config["variants"], depth_only={"args": ["--policy.replinear_rank=0"]}))
    with pytest.raises(compare.CompareError, match=r"another study definition .*\(evaluate, variants differ\)"):
        compare.collected_seed(other, folder)
    # the seeds themselves, the output_dir and datasets no seed uses are not part of the definition
    same = dict(config, seeds=[5], output_dir=str(tmp_path / "elsewhere"),
                datasets=dict(config["datasets"], unused={"repo_id": "local/unused"}))
    assert compare.study_definition(same) == compare.study_definition(config)


def test_only_seeds_trains_just_the_named_seeds(tmp_path, capsys):
    from lerobot_depth_wm.cli import main

    config = dict(_tiny_config(tmp_path, tmp_path / "f", tmp_path / "o"), seeds=[0, 1, 2])
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(config))
    assert main(["compare", "--config", str(tmp_path / "c.yaml"), "--dry-run", "--only-seeds", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("--seed=2") == 2 and "--seed=0" not in out and "--seed=1" not in out
    assert main(["compare", "--config", str(tmp_path / "c.yaml"), "--dry-run", "--only-seeds", "5"]) != 0
    printed = capsys.readouterr()
    assert "--only-seeds 5: " in printed.out + printed.err and "plans seeds [0, 1, 2]; name some" in printed.out + printed.err


def test_only_variants_trains_just_the_named_variants(tmp_path, capsys):
    from lerobot_depth_wm.cli import main

    config = _tiny_config(tmp_path, tmp_path / "f", tmp_path / "o")
    assert {"vanilla", "depth_reg"} <= set(config["variants"])
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(config))
    assert main(["compare", "--config", str(tmp_path / "c.yaml"), "--dry-run", "--only-variants", "vanilla"]) == 0
    out = capsys.readouterr().out
    assert "training vanilla" in out and "training depth_reg" not in out
    assert main(["compare", "--config", str(tmp_path / "c.yaml"), "--dry-run", "--only-variants", "vanila"]) != 0
    printed = capsys.readouterr()
    assert "--only-variants vanila: " in printed.out + printed.err and "name some of those" in printed.out + printed.err


def test_the_scaling_configs_are_the_study_at_other_budgets():
    study = compare.load_config(REPO_ROOT / "configs" / "compare" / "study_cpu.yaml")
    for name, steps, seeds in (("scaling_300_bf16", None, [0]), ("scaling_900", "900", [0, 1, 2]),
                               ("scaling_2700", "2700", [0, 1, 2])):
        config = compare.load_config(REPO_ROOT / "configs" / "compare" / f"{name}.yaml")
        for section in ("datasets", "evaluate", "curves", "plan", "paper_table"):  # taken whole from the study
            assert config[section] == study[section], (name, section)
        assert config["seeds"] == seeds and config["output_dir"] != study["output_dir"]
        assert config["train"]["config_path"] == study["train"]["config_path"]
        assert {v: config["variants"][v] for v in ("vanilla", "depth_reg")} == {
            v: study["variants"][v] for v in ("vanilla", "depth_reg")}
        cmd = compare.lerobot_train_command(config, "depth_reg", REPO_ROOT / "outputs" / "x", seed=0)
        assert (f"--steps={steps}" in cmd) if steps else not any(a.startswith("--steps=") for a in cmd)


def test_extends_takes_the_base_sections_and_replaces_them_whole(tmp_path):
    base = _tiny_config(tmp_path, tmp_path / "f", tmp_path / "o")
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(base))
    (tmp_path / "longer.yaml").write_text(yaml.safe_dump(
        {"extends": "base.yaml", "output_dir": str(tmp_path / "o2"), "train": dict(base["train"], args=["--steps=9"])}))
    config = compare.load_config(tmp_path / "longer.yaml")
    assert config["datasets"] == base["datasets"] and config["variants"] == base["variants"]
    assert config["output_dir"] == str(tmp_path / "o2") and config["train"]["args"] == ["--steps=9"]
    assert "extends" not in config
    (tmp_path / "missing.yaml").write_text("extends: nowhere.yaml\n")
    with pytest.raises(ConfigError, match="extends .*nowhere.yaml: no such file"):
        compare.load_config(tmp_path / "missing.yaml")
    (tmp_path / "chain.yaml").write_text("extends: longer.yaml\n")
    with pytest.raises(ConfigError, match="extends longer.yaml, which extends another config"):
        compare.load_config(tmp_path / "chain.yaml")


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
def test_compare_trains_every_variant_per_seed_exports_merged_evaluates_and_aggregates(tmp_path):
    """The whole chain on the converter's synthetic domains, every variant of the study, through the seed layout."""
    data = tmp_path / "data"
    config = _tiny_config(tmp_path, data / "field", data / "offroad")
    conv = {"source": "synthetic", "image_size": 32, "workers": 1, "progress": False}
    config["datasets"]["field"]["convert"] = {
        **conv, "val_episodes": 2, "synthetic": {"domain": "field", "n_episodes": 5, "n_frames": 24, "image_size": 32}}
    config["datasets"]["offroad"]["convert"] = {
        **conv, "synthetic": {"domain": "offroad", "n_episodes": 3, "n_frames": 24, "image_size": 32, "seed": 1}}
    config["datasets"]["field_val"] = {"root": str(data / "field_val"), "repo_id": "local/field_val"}
    config["variants"] = ALL_VARIANTS
    config["seeds"] = [3]
    config["paper_table"] = {"in_domain": ["field_val"], "out_of_domain": ["offroad"]}
    config["evaluate"]["datasets"] = ["field_val", "offroad"]
    config["evaluate"]["options"]["probe_train"] = "field_val"
    agg = compare.run_comparison(config)
    out = tmp_path / "cmp"
    results = json.loads((out / "eval" / "seed3" / "results.json").read_text())
    assert set(results["datasets"]) == {"field_val", "offroad"}
    assert results["datasets"]["field_val"]["n_episodes"] == 2
    assert set(results["models"]) == set(ALL_VARIANTS)
    for variant in ALL_VARIANTS:
        exported = json.loads((out / "export" / "seed3" / variant / "config.json").read_text())
        assert exported["replinear_rank"] == 0  # merged: the deployable vanilla architecture
        assert (out / "export" / "seed3" / variant / "policy_preprocessor.json").is_file()
        train_cfg = json.loads((out / "train" / "seed3" / variant / "checkpoints" / "last" / "pretrained_model"
                                / "train_config.json").read_text())
        assert train_cfg["seed"] == 3
        assert results["metrics"]["vo"][variant]["field_val"]["mse"]["value"] >= 0
    cfg = {v: results["models"][v]["config"] for v in ALL_VARIANTS}
    assert cfg["depth_reg"]["depth_weight"] == pytest.approx(0.1) and cfg["depth_reg"]["aux_teacher"] == "depth"
    assert cfg["grayscale_teacher"]["aux_teacher"] == "grayscale" and cfg["capacity_only"]["depth_weight"] == 0
    assert cfg["dinov2_random"]["encoder_type"] == "dinov2"
    log = (out / "train" / "seed3" / "grayscale_teacher.log").read_text()
    assert "grayscale_loss" in log and "depth_loss" not in log
    # the across-seed report at the root: one seed, so every direction is inconclusive (no interval)
    assert agg["seeds"] == [3] and set(agg["models"]) == set(ALL_VARIANTS)
    assert {r["dataset"] for r in agg["paper_table1"]} == {"field_val", "offroad"}
    assert {v for r in agg["paper_table1"] for v in r["paper_direction_reproduced"].values()} == {"inconclusive"}
    report = (out / "report.md").read_text()
    assert "paper's direction reproduced" in report and "grayscale_teacher" in report
    assert json.loads((out / "results.json").read_text())["baseline"] == "vanilla"
    assert (out / "eval" / "seed3" / "report.md").is_file() and (out / "eval" / "seed3" / "rollout.png").is_file()
    # --report-only on a study that asks for one more seed: the finished seed is reported, the other is
    # named as missing, and nothing is trained for it
    partial = compare.report_finished_seeds(dict(config, seeds=[3, 4]), log=lambda _: None)
    assert partial["seeds"] == [3] and partial["seeds_not_finished"] == [4]
    assert "**Partial report**: seed 4 has not finished" in (out / "report.md").read_text()
    assert not (out / "train" / "seed4").exists() and not (out / "eval" / "seed4").exists()
    # a second run reuses the trained checkpoints and exports (no lerobot-train), and re-evaluates
    lines = []
    compare.run_comparison(config, log=lines.append)
    assert any("reusing" in line for line in lines) and not any("training" in line for line in lines)
    # collected into a docs folder, the seed outlives its output_dir: --report-only --seeds-from pools it
    (tmp_path / "study.yaml").write_text(yaml.safe_dump(config))
    subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "collect_study.py"), "--config",
                    str(tmp_path / "study.yaml"), str(out), str(tmp_path / "docs")], check=True)
    before = json.loads((out / "results.json").read_text())
    for name in ("eval", "export", "train"):
        shutil.rmtree(out / name)
    with pytest.raises(compare.CompareError, match="no seed of"):
        compare.report_finished_seeds(config, log=lambda _: None)
    pooled = compare.report_finished_seeds(dict(config, seeds=[3, 4]), log=lambda _: None, seeds_from=tmp_path / "docs")
    assert pooled["seeds"] == [3] and pooled["seeds_not_finished"] == [4]
    assert pooled["rows"] == before["rows"] and pooled["paper_table1"] == before["paper_table1"]
    assert pooled["per_seed_results"]["3"].startswith(str(tmp_path / "docs" / "seed3" / "results.json"))
    assert "Seeds read from a collected study folder" in (out / "report.md").read_text()


@pytest.mark.slow
def test_an_interrupted_compare_resumes_training_and_reuses_what_finished(tmp_path, make_dataset):
    """kill -9 while the second variant trains; the next run reuses the first, resumes the second from its
    checkpoint, evaluates; a third run trains and evaluates nothing and writes the same report."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import yaml

    field = make_dataset(image_size=32, n_episodes=3, n_frames=20)
    config = _tiny_config(tmp_path, field.root, field.root)
    config["datasets"] = {"field": {"root": str(field.root), "repo_id": field.repo_id},
                          "again": {"root": str(field.root), "repo_id": field.repo_id}}
    config["train"]["args"] = ["--steps=9", "--save_freq=3", "--batch_size=4", "--log_freq=1"]
    config["evaluate"] = {"datasets": ["field", "again"],
                          "options": {"metrics": ["vo"], "n_bootstrap": 50}}
    config["curves"] = {"datasets": ["field"], "probe_train": "field", "vo_gap": 2}
    path = tmp_path / "cmp.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))  # variants train in their order: vanilla first
    cmd = [sys.executable, "-m", "lerobot_depth_wm.cli", "compare", "--config", str(path)]
    second = tmp_path / "cmp" / "train" / "depth_reg" / "checkpoints" / "last" / "training_state" / "training_step.json"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    while not second.is_file() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # compare and its lerobot-train, mid-run
    proc.wait()
    assert second.is_file() and not (tmp_path / "cmp" / "eval" / "report.md").exists()
    vanilla_final = tmp_path / "cmp" / "train" / "vanilla" / "checkpoints" / "000009" / "pretrained_model"
    vanilla_weights = (vanilla_final / "model.safetensors").read_bytes()
    stopped_at = compare.training_progress(tmp_path / "cmp" / "train" / "depth_reg")
    assert stopped_at is not None and stopped_at[0] < 9  # killed between two checkpoints

    lines = []
    compare.run_comparison(config, log=lines.append)
    text = "\n".join(lines)
    assert "vanilla: reusing" in text and "training vanilla" not in text
    assert f"resuming depth_reg at step {stopped_at[0]} of 9" in text and "training depth_reg" not in text
    assert compare.training_progress(tmp_path / "cmp" / "train" / "depth_reg") == (9, 9)
    assert (vanilla_final / "model.safetensors").read_bytes() == vanilla_weights  # what finished was not touched
    report = (tmp_path / "cmp" / "eval" / "report.md").read_text()
    assert "![learning curves](curves.png)" in report and (tmp_path / "cmp" / "eval" / "curves.png").is_file()
    held = json.loads((tmp_path / "cmp" / "eval" / "curves" / "depth_reg" / "heldout_curves.json").read_text())
    assert [r["step"] for r in held["rows"]] == [3, 6, 9]
    curves_results = json.loads((tmp_path / "cmp" / "eval" / "curves" / "depth_reg" / "results.json").read_text())
    assert curves_results["settings"]["vo_gap"] == 2  # the curves block's probe gap reaches the evaluation

    lines = []
    compare.run_comparison(config, log=lines.append)
    text = "\n".join(lines)
    assert "training" not in text and "resuming" not in text and "learning curves of" not in text
    assert "reusing the evaluation" in text
    assert (tmp_path / "cmp" / "eval" / "report.md").read_text() == report

    # other curves settings: the curves are computed again (the same checkpoints alone do not make them reusable)
    lines = []
    compare.run_comparison(dict(config, curves=dict(config["curves"], vo_gap=1)), log=lines.append)
    assert "learning curves of vanilla" in "\n".join(lines) and "training" not in "\n".join(lines)
    held = json.loads((tmp_path / "cmp" / "eval" / "curves" / "vanilla" / "results.json").read_text())
    assert held["settings"]["vo_gap"] == 1


def test_vo_references_name_raw_pixels_and_untrained_of_the_plotted_dataset(tmp_path):
    from lerobot_depth_wm.eval.curves import vo_references

    held = tmp_path / "heldout_curves.json"
    held.write_text(json.dumps({"rows": [], "vo_reference_rows": {
        "oracle": {"field": 1.0, "field_val": 1.0},
        "raw pixels": {"field": 0.37, "field_val": 0.33},
        "untrained (step100)": {"field": 0.29, "field_val": 0.27}}}))
    assert vo_references(held, "field_val") == {"raw pixels": 0.33, "untrained": 0.27}  # the oracle (1.0) is left out
    assert vo_references(held, "offroad") == {}
    assert vo_references(tmp_path / "missing.json", "field_val") == {}
