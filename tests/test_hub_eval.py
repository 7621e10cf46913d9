"""The whole Hub workflow against the local Hub: convert -> push dataset; push policy; `depth-wm eval` with
both given as repo ids on a fresh cache; push again with the results in the model card."""

from __future__ import annotations

import json

import pytest
import yaml

pytest_plugins = ["hub_fixtures"]


def test_converted_dataset_and_policy_evaluated_by_repo_id(local_hub, policy_kit, tmp_path, monkeypatch, capsys):
    from conftest import TinyDataset

    from dataset_conversion.convert import convert
    from lerobot_depth_wm.cli import main
    from lerobot_depth_wm.hub.datasets import push_dataset
    from lerobot_depth_wm.hub.push_pull import push_pretrained

    # A dataset written by the real converter (synthetic "field" domain), pushed with LeRobot's push.
    root = tmp_path / "field"
    convert(
        "synthetic", tmp_path / "field_raw", "alice/field", root, image_size=32, workers=1, progress=False,
        synthetic={"domain": "field", "n_episodes": 3, "n_frames": 24, "image_size": 32},
    )
    push_dataset(root, "alice/field")

    # A policy for that dataset, pushed merged.
    ds = TinyDataset(root, "alice/field", fps=0, image_size=32, n_episodes=3, n_frames=24, with_depth=True)
    kit = policy_kit(ds)
    ckpt = tmp_path / "ckpt"
    kit.policy.save_pretrained(ckpt)
    kit.preprocessor.save_pretrained(ckpt)
    kit.postprocessor.save_pretrained(ckpt)
    push_pretrained(ckpt, "alice/wm")

    # Another machine evaluates both by repo id.
    local_hub.fresh_cache(monkeypatch, "evaluator")
    out = tmp_path / "eval"
    args = [
        "eval", "--policy", "wm=alice/wm", "--dataset", "field=alice/field", "--out", str(out),
        "--metrics", "vo,surprise,rollout", "--horizons", "2", "--bootstrap", "20", "--no-plots", "--batch-size", "16",
    ]
    assert main(args) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["datasets"]["field"]["local"] is False and results["datasets"]["field"]["location"] == "alice/field"
    assert results["models"]["wm"]["commit"] == local_hub.server.repo("alice/wm").branches["main"]
    assert str(local_hub.hf_home) in results["models"]["wm"]["path"]

    # With two models in results.json the column must be named (the pushed folder was not evaluated itself).
    two = json.loads(json.dumps(results))
    two["models"]["other"] = {**two["models"]["wm"], "path": str(tmp_path / "elsewhere")}
    for per_model in two["metrics"].values():
        per_model["other"] = per_model["wm"]
    (tmp_path / "two.json").write_text(json.dumps(two))
    head = local_hub.server.repo("alice/wm").branches["main"]
    assert main(["push", str(ckpt), "alice/wm", "--results", str(tmp_path / "two.json")]) == 1
    assert "--results-model" in capsys.readouterr().err
    assert local_hub.server.repo("alice/wm").branches["main"] == head  # refused before uploading

    # Push again with the results: the card carries this model's numbers and names the Hub dataset.
    results_args = ["--results", str(tmp_path / "two.json"), "--results-model", "wm"]
    assert main(["push", str(ckpt), "alice/wm", *results_args]) == 0
    readme = local_hub.server.files("alice/wm")["README.md"].decode()
    meta = yaml.safe_load(readme.split("---\n")[1])
    assert meta["datasets"] == ["alice/field"]
    card = {(r["dataset"]["type"], m["name"]): m["value"] for r in meta["model-index"][0]["results"] for m in r["metrics"]}
    vo = results["metrics"]["vo"]["wm"]["field"]["mse"]
    assert card[("alice/field", "VO probe MSE")] == pytest.approx(vo["value"] if isinstance(vo, dict) else vo)
    assert any(name.startswith("Surprise AUROC") for _, name in card)


def test_depth_wm_convert_push_to_hub_then_load_by_repo_id(local_hub, tmp_path, monkeypatch):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_depth_wm.cli import main

    args = [
        "convert", "synthetic", str(tmp_path / "raw"), "--repo-id", "alice/field_cli", "--root", str(tmp_path / "ds"),
        "--episodes", "2", "--frames", "8", "--image-size", "32", "--workers", "1", "--no-progress", "--push-to-hub",
    ]
    assert main(args) == 0
    local = LeRobotDataset("alice/field_cli", root=tmp_path / "ds", video_backend="pyav")
    local_hub.fresh_cache(monkeypatch, "other_machine")
    pulled = LeRobotDataset("alice/field_cli", video_backend="pyav")
    assert (pulled.num_episodes, pulled.num_frames) == (local.num_episodes, local.num_frames) and local.num_episodes == 2
    assert str(pulled.root).startswith(str(local_hub.hf_home))
