"""The evaluation's data layer and suite against a real depth_lewm policy and real LeRobotDatasets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from eval_fixtures import make_contract_dataset, save_random_dinov2, save_untrained_policy
from lerobot_depth_wm.common.errors import CheckpointError, ConfigError
from lerobot_depth_wm.eval import rollout, surprise
from lerobot_depth_wm.eval.data import (
    EvalDataError,
    LatentCache,
    encode_dataset,
    load_dataset,
    load_policy,
    parse_source,
)

pytest_plugins = ["hub_fixtures"]

N_FRAMES = 24


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two small domains and an untrained policy folder (built the way lerobot-train builds it)."""
    root = tmp_path_factory.mktemp("eval_world")
    field = make_contract_dataset(root / "field", style="field", n_episodes=3, n_frames=N_FRAMES, seed=0)
    offroad = make_contract_dataset(root / "offroad", style="offroad", n_episodes=3, n_frames=N_FRAMES, seed=1)
    policy = save_untrained_policy(field, root / "policy", frameskip=2)
    return {"root": root, "field": field, "offroad": offroad, "policy": policy}


def test_every_frame_is_encoded_once_and_matches_the_policy_on_lerobot_frames(world, tmp_path):
    model = load_policy(parse_source(f"m={world['policy']}"), device="cpu")
    data = load_dataset(parse_source(f"field={world['field']}"))
    cache = LatentCache(tmp_path / "cache")
    enc = encode_dataset(model, data, cache, batch_size=16)
    z = enc.latents["rgb"]
    assert z.shape == (3 * N_FRAMES, model.policy.config.embed_dim)
    # the same frames read through LeRobotDataset.__getitem__ (its own decoding path) give the same latents
    for row in (0, 5, N_FRAMES + 3, 3 * N_FRAMES - 1):
        image = data.dataset[row]["observation.images.rgb"]  # (3, H, W) float in [0, 1]
        with torch.no_grad():
            ref = model.policy.encode(image[None, None])[0, 0]
        np.testing.assert_allclose(z[row], ref.numpy(), atol=1e-4, err_msg=f"row {row}")
    # a second evaluation reads the cache: the frames are not decoded again
    fresh = LatentCache(tmp_path / "cache")
    decoded = []
    original = data.iter_frames
    data.iter_frames = lambda *a, **k: decoded.append(1) or original(*a, **k)
    again = encode_dataset(model, data, fresh, batch_size=16)
    assert decoded == [] and np.array_equal(again.latents["rgb"], z)
    # another dataset has another fingerprint
    other = load_dataset(parse_source(f"offroad={world['offroad']}"))
    assert other.fingerprint() != data.fingerprint()


def test_actions_are_normalised_with_the_checkpoints_statistics(world):
    model = load_policy(parse_source(f"m={world['policy']}"), device="cpu")
    data = load_dataset(parse_source(f"field={world['field']}"))
    stats = data.dataset.meta.stats["action"]
    expected = (data.actions - np.asarray(stats["mean"])) / (np.asarray(stats["std"]) + 1e-8)
    np.testing.assert_allclose(model.normalize_actions(data.actions), expected, rtol=1e-5, atol=1e-5)
    # evaluated on ANOTHER dataset, the training stats (not that dataset's) are used
    other = load_dataset(parse_source(f"offroad={world['offroad']}"))
    expected_other = (other.actions - np.asarray(stats["mean"])) / (np.asarray(stats["std"]) + 1e-8)
    np.testing.assert_allclose(model.normalize_actions(other.actions), expected_other, rtol=1e-5, atol=1e-5)


def test_cached_surprise_and_rollout_equal_the_policy_api_on_images(world, tmp_path):
    model = load_policy(parse_source(f"m={world['policy']}"), device="cpu")
    data = load_dataset(parse_source(f"field={world['field']}"))
    s = surprise.SurpriseSettings(teleport_min_gap=8, max_clips=None)
    transforms = surprise.image_perturbations(s)
    variants = {"brightness": ("b", transforms["brightness"]), "color_swap": ("c", transforms["color_swap"])}
    enc = encode_dataset(model, data, LatentCache(None), variants)
    scores = surprise.compute_surprise(enc, model, s)
    n, f = model.history_size, model.frameskip
    assert len(scores.plausible) == 3 * (N_FRAMES - n * f)
    k = 4  # a clip of episode 0 starting at frame 4
    frames = [data.dataset[4 + i * f]["observation.images.rgb"] for i in range(n + 1)]
    images = torch.stack(frames)[None]  # (1, N + 1, 3, H, W)
    actions = torch.as_tensor(enc.actions[4 : 4 + n * f])[None]  # (1, N f, A)
    blocks = model.policy.action_blocks(actions)
    with torch.no_grad():
        ref = model.policy.surprise(images, blocks)
        target = transforms["brightness"](images[:, -1])
        z = model.policy.encode(images)
        pred = model.policy.predict(z[:, :n], blocks)[:, -1]
        ref_bright = (pred - model.policy.encode(target[:, None])[:, 0]).pow(2).mean(-1)
    assert scores.plausible[k] == pytest.approx(ref.item(), rel=1e-4, abs=1e-7)
    assert scores.perturbed["brightness"][k] == pytest.approx(ref_bright.item(), rel=1e-4, abs=1e-7)

    h = 3
    out = rollout.evaluate_rollout(enc, model, rollout.RolloutSettings(horizons=(h,), max_windows=None), n_bootstrap=10)
    assert out["h3"]["n_windows"] == 3 * (N_FRAMES - (n + h - 1) * f)
    window = torch.stack([data.dataset[i * f]["observation.images.rgb"] for i in range(n + h)])[None]
    act = torch.as_tensor(enc.actions[: (n + h - 1) * f])[None]
    with torch.no_grad():
        zz = model.policy.encode(window)
        pred = model.policy.rollout(zz[:, :n], model.policy.action_blocks(act), h)
    cos = torch.nn.functional.cosine_similarity(pred, zz[:, n:], dim=-1)[0]
    goal, traj, _ = rollout.rollout_similarity(pred.numpy(), zz[:, n:].numpy())
    assert goal[0] == pytest.approx(cos[-1].item(), abs=1e-5) and traj[0] == pytest.approx(cos.mean().item(), abs=1e-5)


def test_sources_and_loading_errors_say_what_and_how_to_fix(world, tmp_path):
    assert parse_source(f"a={world['field']}").is_local
    hub = parse_source("ref=alice/rover_val@v1.0")
    assert (hub.location, hub.revision, hub.is_local) == ("alice/rover_val", "v1.0", False)
    assert parse_source("ref=alice/rover_val", default_revision="main").revision == "main"
    with pytest.raises(ConfigError, match="expected NAME=PATH_OR_REPO"):
        parse_source("just/a_repo")
    with pytest.raises(ConfigError, match="neither an existing folder nor a Hub repo id"):
        parse_source(f"a={tmp_path / 'missing' / 'deep' / 'folder'}")
    with pytest.raises(EvalDataError, match="not a LeRobotDataset folder"):
        load_dataset(parse_source(f"d={tmp_path}"))
    incomplete = tmp_path / "incomplete"
    incomplete.mkdir()
    for name in ("config.json", "model.safetensors"):
        (incomplete / name).write_bytes((world["policy"] / name).read_bytes())
    with pytest.raises(CheckpointError, match=r"lacks \['policy_preprocessor.json'\]"):
        load_policy(parse_source(f"p={incomplete}"))


def test_eval_cli_writes_table_plots_and_dinov2_reference(world, tmp_path):
    """`depth-wm eval` on two policies (one a frozen random DINOv2 reference) and two datasets."""
    from lerobot_depth_wm.cli import main

    dino = save_untrained_policy(
        world["field"], tmp_path / "dino", encoder_type="dinov2", dinov2_path=str(save_random_dinov2(tmp_path / "w")),
        depth_weight=0.0, replinear_rank=0,
    )
    out = tmp_path / "out"
    argv = ["eval", "--policy", f"lewm={world['policy']}", "--policy", f"dinov2={dino}",
            "--dataset", f"field={world['field']}", "--dataset", f"offroad={world['offroad']}",
            "--horizons", "2,3", "--teleport-min-gap", "8", "--bootstrap", "50", "--out", str(out)]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert set(results["models"]) == {"lewm", "dinov2"}
    assert results["models"]["dinov2"]["config"]["encoder_type"] == "dinov2"
    for model in ("lewm", "dinov2"):
        for d in ("field", "offroad"):
            vo = results["metrics"]["vo"][model][d]
            assert set(vo["train_episodes"]).isdisjoint(vo["test_episodes"])
            mse = vo["mse"]
            assert mse["n"] > 0 and np.isfinite(mse["value"])
            sep = results["metrics"]["surprise"][model][d]["overall"]["separation"]
            cfg = results["models"][model]["config"]
            n_clips = 3 * (N_FRAMES - cfg["history_size"] * cfg["frameskip"])
            assert sep["ci_low"] <= sep["value"] <= sep["ci_high"] and sep["n"] == 4 * n_clips
            assert set(results["metrics"]["surprise"][model][d]["per_type"]) == set(surprise.PERTURBATIONS)
            assert {"h2", "h3"} <= set(results["metrics"]["rollout"][model][d])
        g = results["metrics"]["geometry"][model]["field vs offroad"]
        assert len(g["subspace"]["k"]) == results["models"][model]["config"]["embed_dim"] // 2
    assert results["settings"]["surprise"]["brightness_delta"] == 0.3
    report = (out / "report.md").read_text()
    assert "| VO probe MSE — field ↓ |" in report and "**" in report and "## Surprise by perturbation" in report
    for model in results["models"]:  # each probe's cross-validated skill over the mean predictor, in the report
        vo = results["metrics"]["vo"][model]["field"]
        assert vo["cv_skill"] <= 1 and f"CV skill {vo['cv_skill']:.3f}" in report
    expected_plots = {"geometry_subspace_field_vs_offroad.png", "geometry_pca_field_vs_offroad.png", "rollout.png",
                      "surprise_field.png", "surprise_offroad.png"}
    assert set(results["plots"]) == expected_plots
    from PIL import Image

    for name in expected_plots:
        with Image.open(out / name) as im:
            im.verify()
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
    # an existing results.json is not overwritten silently
    assert main(argv) == 1


def test_eval_options_are_validated(world, tmp_path):
    from lerobot_depth_wm.eval.suite import EvalOptions, evaluate

    with pytest.raises(ConfigError, match="unknown"):
        EvalOptions(metrics=("vo", "fid"))
    with pytest.raises(ConfigError, match="--probe-train 'nope'"):
        evaluate({"m": world["policy"]}, {"field": world["field"]}, tmp_path / "o",
                 EvalOptions(metrics=("vo",), probe_train="nope"))
    with pytest.raises(ConfigError, match="at least two --dataset"):
        evaluate({"m": world["policy"]}, {"field": world["field"]}, tmp_path / "o", EvalOptions(metrics=("geometry",)))
    assert not (tmp_path / "o" / "results.json").exists()


def test_eval_reads_policy_and_dataset_from_the_hub_at_a_revision(world, local_hub, tmp_path):
    """Repo ids go through huggingface_hub / LeRobot (local Hub on 127.0.0.1), revisions are recorded."""
    from huggingface_hub import HfApi

    from lerobot_depth_wm.eval.suite import EvalOptions, evaluate
    from lerobot_depth_wm.hub.datasets import push_dataset

    push_dataset(world["field"], "alice/field_val")
    merged = save_untrained_policy(world["field"], tmp_path / "merged", replinear_rank=0)
    api = HfApi()
    api.create_repo("alice/lewm_tiny", repo_type="model")
    commit = api.upload_folder(repo_id="alice/lewm_tiny", folder_path=str(merged), repo_type="model")
    api.create_tag("alice/lewm_tiny", tag="v1", repo_type="model")
    results = evaluate({"hub": "alice/lewm_tiny@v1", "local": str(merged)}, {"val": "alice/field_val"},
                       tmp_path / "out", EvalOptions(metrics=("vo", "rollout"), n_bootstrap=20))
    info = results["models"]["hub"]
    assert (info["location"], info["revision"], info["local"]) == ("alice/lewm_tiny", "v1", False)
    assert info["commit"] == commit.oid
    assert results["datasets"]["val"]["local"] is False and results["datasets"]["val"]["n_frames"] == 3 * N_FRAMES
    # the same weights give the same numbers whether they come from the Hub or from the folder
    vo = results["metrics"]["vo"]
    assert vo["hub"]["val"]["mse"]["value"] == pytest.approx(vo["local"]["val"]["mse"]["value"], rel=1e-6)
