"""Policy round trip through the local Hub: merged-only pushes, pulls on a fresh cache, safe loading."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch
import yaml

pytest_plugins = ["hub_fixtures"]

RGB = "observation.images.rgb"


def _tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def _card_metadata(readme: bytes) -> dict:
    text = readme.decode()
    assert text.startswith("---\n")
    return yaml.safe_load(text.split("---\n")[1])


@pytest.fixture
def trained_checkpoint(make_dataset, policy_kit, tmp_path):
    """A checkpoint folder (weights with non-zero RepLinear branches + processors), and its live policy."""
    from lerobot_depth_wm.model.replinear import RepLinear

    ds = make_dataset(n_episodes=1, n_frames=10)
    kit = policy_kit(ds)
    torch.manual_seed(1)
    with torch.no_grad():  # a trained branch is non-zero: merging must matter
        branches = [m for m in kit.policy.modules() if isinstance(m, RepLinear) and m.rank > 0]
        assert branches, "the tiny config must have RepLinear branches"
        for m in branches:
            m.branch_b.normal_(std=0.05)
    kit.policy.eval()
    ckpt = tmp_path / "run" / "checkpoints" / "000010" / "pretrained_model"
    kit.policy.save_pretrained(ckpt)
    kit.preprocessor.save_pretrained(ckpt)
    kit.postprocessor.save_pretrained(ckpt)
    return ckpt, kit


def _outputs(policy, generator_seed: int = 0):
    """encode + predict on fixed inputs: (B, T, D) latents and (B, N, D) predictions."""
    cfg = policy.config
    g = torch.Generator().manual_seed(generator_seed)
    images = torch.rand(2, cfg.history_size + 1, 3, cfg.image_size, cfg.image_size, generator=g)
    actions = torch.randn(2, cfg.history_size * cfg.frameskip, policy.config.action_dim, generator=g)
    with torch.no_grad():
        latents = policy.encode(images)
        predicted = policy.predict(latents[:, :-1], policy.action_blocks(actions))
    return latents, predicted


def _assert_close_rel(a: torch.Tensor, b: torch.Tensor, rel: float = 1e-5):
    err = (a - b).abs().max().item()
    scale = b.abs().max().item()
    assert err <= rel * max(scale, 1e-12), f"max abs error {err} vs scale {scale}"


def test_cli_push_merges_and_pull_on_fresh_cache_reproduces_outputs(local_hub, trained_checkpoint, tmp_path, monkeypatch):
    from lerobot.processor import PolicyProcessorPipeline
    from safetensors import safe_open

    from lerobot_depth_wm.cli import main
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

    ckpt, kit = trained_checkpoint
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"field": {"vo_probe_mse": 0.25, "surprise_auroc": {"teleport": 0.9}}, "note": "x"}))
    before = _tree_digest(ckpt.parent.parent)

    assert main(["push", str(ckpt.parent), "alice/wm", "--results", str(results)]) == 0
    assert _tree_digest(ckpt.parent.parent) == before  # the local checkpoint is untouched

    remote = local_hub.server.files("alice/wm")
    processors = {p.name for p in ckpt.iterdir() if p.name.startswith("policy_")}
    assert set(remote) == {".gitattributes", "config.json", "model.safetensors", "README.md", *processors}
    assert json.loads(remote["config.json"])["replinear_rank"] == 0
    weights = tmp_path / "remote.safetensors"
    weights.write_bytes(remote["model.safetensors"])
    with safe_open(str(weights), framework="pt") as f:
        keys = list(f.keys())
    assert keys and not [k for k in keys if "branch" in k]

    meta = _card_metadata(remote["README.md"])
    assert meta["library_name"] == "lerobot"
    assert {"lerobot", "depth_lewm", "robotics"} <= set(meta["tags"])
    metrics = {m["type"]: m["value"] for r in meta["model-index"][0]["results"] for m in r["metrics"]}
    assert metrics == {"vo_probe_mse": 0.25, "surprise_auroc_teleport": 0.9}

    # Another machine: empty cache, only the repo id.
    local_hub.fresh_cache(monkeypatch, "machine_b")
    out = tmp_path / "pulled"
    assert main(["pull", "alice/wm", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir() if p.is_file()} >= {"config.json", "model.safetensors", *processors}

    pulled = DepthLewmPolicy.from_pretrained("alice/wm")  # through HF_ENDPOINT, fresh cache
    assert str(local_hub.hf_home) in str(next(Path(local_hub.hf_home).rglob("model.safetensors")))
    for mine, theirs in zip(_outputs(kit.policy), _outputs(pulled), strict=True):
        _assert_close_rel(theirs, mine)
    # Merging changed the weights (the branches were not zero), yet the function is the same.
    merged_w = pulled.state_dict()
    assert any(not torch.equal(merged_w[k], v) for k, v in kit.policy.state_dict().items() if k in merged_w)

    pre = PolicyProcessorPipeline.from_pretrained("alice/wm", config_filename="policy_preprocessor.json")
    batch = {"action": torch.tensor([[0.3, -0.1, 0.2]]), RGB: torch.rand(1, 3, 32, 32)}
    torch.testing.assert_close(pre(dict(batch))["action"], kit.preprocessor(dict(batch))["action"], rtol=0, atol=0)


def test_push_to_private_repo_on_a_branch(local_hub, trained_checkpoint, tmp_path, monkeypatch):
    from lerobot_depth_wm.common.errors import CheckpointError
    from lerobot_depth_wm.hub.push_pull import pull_pretrained, push_pretrained

    ckpt, _ = trained_checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    (ckpt / "config.json").write_text(json.dumps({**config, "device": "cuda"}))  # trained on a GPU machine
    url = push_pretrained(ckpt, "alice/branchy", private=True, revision="exp-1")
    remote_config = json.loads(local_hub.server.files("alice/branchy", revision="exp-1")["config.json"])
    assert remote_config["device"] == "cuda"  # merged on this machine's CPU, the config is the checkpoint's
    repo = local_hub.server.repo("alice/branchy")
    assert repo.private and url.endswith(repo.branches["exp-1"])
    assert "model.safetensors" in local_hub.server.files("alice/branchy", revision="exp-1")
    assert "model.safetensors" not in local_hub.server.files("alice/branchy", revision="main")

    local_hub.fresh_cache(monkeypatch, "machine_b")
    folder = pull_pretrained("alice/branchy", revision="exp-1")
    assert (folder / "model.safetensors").is_file()
    with pytest.raises(CheckpointError, match="lacks"):
        pull_pretrained("alice/branchy")  # main only holds .gitattributes


def test_push_model_to_hub_override_uploads_merged_gathered_weights(local_hub, trained_checkpoint, tmp_path, monkeypatch):
    """The hook lerobot-train calls (`policy.push_model_to_hub(cfg, state_dict=..., dataset_meta=...)`), in
    process: a gathered (FSDP-style) state dict replaces the live weights, and only merged weights go up."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_depth_wm.common.errors import ConfigError
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

    _, kit = trained_checkpoint
    policy = kit.policy
    gathered = {k: v.clone() for k, v in policy.state_dict().items()}
    with torch.no_grad():
        for p in policy.parameters():  # the live (sharded) module differs from the gathered weights
            p.add_(1.0)
    policy.config.repo_id = "alice/from_train"
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id="alice/field"), policy=policy.config, steps=7, batch_size=2)
    policy.push_model_to_hub(cfg, state_dict=gathered, dataset_meta=None)

    remote = local_hub.server.files("alice/from_train")
    assert {"config.json", "model.safetensors", "train_config.json", "README.md"} <= set(remote)
    assert _card_metadata(remote["README.md"])["datasets"] == ["alice/field"]
    local_hub.fresh_cache(monkeypatch, "machine_b")
    pulled = DepthLewmPolicy.from_pretrained("alice/from_train")
    reference = DepthLewmPolicy(policy.config)
    reference.load_state_dict(gathered)
    reference.eval()
    for mine, theirs in zip(_outputs(reference), _outputs(pulled), strict=True):
        _assert_close_rel(theirs, mine)

    with pytest.raises(ConfigError, match="PEFT"):
        policy.push_model_to_hub(cfg, peft_model=object())


def _upload_raw(repo_id: str, files: dict[str, bytes]):
    from huggingface_hub import CommitOperationAdd, HfApi

    api = HfApi()
    api.create_repo(repo_id, exist_ok=True)
    api.create_commit(
        repo_id, operations=[CommitOperationAdd(p, data) for p, data in files.items()], commit_message="raw upload"
    )


def test_loading_refuses_pickles_foreign_branch_and_mismatched_checkpoints(local_hub, trained_checkpoint, tmp_path):
    from lerobot_depth_wm.common.errors import CheckpointError, HubError
    from lerobot_depth_wm.deploy.export import merge_policy
    from lerobot_depth_wm.hub.push_pull import pull_pretrained
    from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

    ckpt, kit = trained_checkpoint
    config = json.loads((ckpt / "config.json").read_text())
    unmerged_weights = (ckpt / "model.safetensors").read_bytes()
    merged_dir = tmp_path / "merged"
    merge_policy(kit.policy).save_pretrained(merged_dir)
    merged_config = json.loads((merged_dir / "config.json").read_text())
    merged_weights = (merged_dir / "model.safetensors").read_bytes()

    # Pickled weights only: never downloaded, never unpickled.
    _upload_raw("eve/pickled", {"config.json": json.dumps(merged_config).encode(), "pytorch_model.bin": b"\x80\x04evil"})
    with pytest.raises(CheckpointError, match=r"pickle.*pytorch_model\.bin|pytorch_model\.bin.*pickle"):
        pull_pretrained("eve/pickled")
    with pytest.raises((CheckpointError, FileNotFoundError), match="model.safetensors"):
        DepthLewmPolicy.from_pretrained("eve/pickled")
    assert not list(Path(local_hub.hf_home).rglob("pytorch_model.bin"))

    # Another policy type.
    _upload_raw("eve/foreign", {"config.json": json.dumps({**merged_config, "type": "act"}).encode(), "model.safetensors": merged_weights})
    with pytest.raises(CheckpointError, match="'act'"):
        pull_pretrained("eve/foreign")

    # Training branches where a merged model is expected: both as-is and with a doctored config.
    _upload_raw("eve/branches", {"config.json": json.dumps(config).encode(), "model.safetensors": unmerged_weights})
    with pytest.raises(CheckpointError, match="branch"):
        pull_pretrained("eve/branches")
    _upload_raw("eve/doctored", {"config.json": json.dumps({**config, "replinear_rank": 0}).encode(), "model.safetensors": unmerged_weights})
    with pytest.raises(CheckpointError, match="branch"):
        DepthLewmPolicy.from_pretrained("eve/doctored")

    # Shapes that do not match the config.
    wrong = {**merged_config, "predictor_mlp_dim": merged_config["predictor_mlp_dim"] * 2}
    _upload_raw("eve/shapes", {"config.json": json.dumps(wrong).encode(), "model.safetensors": merged_weights})
    with pytest.raises(CheckpointError, match="shape"):
        pull_pretrained("eve/shapes")

    with pytest.raises(HubError, match="not found"):
        pull_pretrained("eve/does-not-exist")


def test_push_refuses_what_is_not_a_depth_lewm_checkpoint(tmp_path):
    """Local problems are reported before any Hub request (this test runs with HF_HUB_OFFLINE=1)."""
    from lerobot_depth_wm.common.errors import CheckpointError, ConfigError
    from lerobot_depth_wm.hub.push_pull import push_pretrained

    folder = tmp_path / "old_run"
    folder.mkdir()
    (folder / "pytorch_model.bin").write_bytes(b"pickle")
    with pytest.raises(CheckpointError, match=r"pickled weights \['pytorch_model.bin'\]"):
        push_pretrained(folder, "alice/x")
    with pytest.raises(CheckpointError, match="does not exist"):
        push_pretrained(tmp_path / "missing", "alice/x")
    (folder / "config.json").write_text(json.dumps({"type": "diffusion"}))
    (folder / "model.safetensors").write_bytes(b"")
    with pytest.raises(CheckpointError, match="'diffusion'"):
        push_pretrained(folder, "alice/x")
    with pytest.raises(ConfigError, match="OWNER/NAME"):
        push_pretrained(folder, "just-a-name")
    with pytest.raises(ConfigError, match="results"):
        push_pretrained(folder, "alice/x", results=tmp_path / "nope.json")


@pytest.mark.parametrize("how", ["HF_HUB_OFFLINE=1", "server down"])
def test_offline_push_is_a_clear_hub_error_and_keeps_local_files(local_hub, trained_checkpoint, monkeypatch, how):
    import huggingface_hub.constants as hf_constants

    from lerobot_depth_wm.common.errors import HubError
    from lerobot_depth_wm.hub.push_pull import push_pretrained

    ckpt, _ = trained_checkpoint
    before = _tree_digest(ckpt.parent)
    if how == "HF_HUB_OFFLINE=1":
        monkeypatch.setattr(hf_constants, "HF_HUB_OFFLINE", True)
        expected = "HF_HUB_OFFLINE"
    else:
        local_hub.server.stop()
        expected = "cannot reach the Hub"
    with pytest.raises(HubError, match=expected) as info:
        push_pretrained(ckpt.parent, "alice/offline")
    assert "unchanged" in str(info.value)
    assert _tree_digest(ckpt.parent) == before
    if how == "HF_HUB_OFFLINE=1":
        assert ("POST", "/api/repos/create") not in local_hub.server.state.requests


@pytest.mark.slow
def test_lerobot_train_push_uploads_the_same_merged_repo_as_depth_wm_push(local_hub, make_dataset, tmp_path):
    """`lerobot-train --policy.push_to_hub=true --policy.repo_id=...` (subprocess, real HTTP to the local Hub)
    uploads merged weights, and `depth-wm push` of the final checkpoint uploads byte-identical files."""
    import os
    import subprocess
    import sys

    from conftest import TINY_MODEL
    from safetensors import safe_open

    ds = make_dataset(n_episodes=2, n_frames=12)
    bin_dir = Path(sys.executable).parent
    out = tmp_path / "run"
    cmd = [
        str(bin_dir / "lerobot-train"),
        f"--dataset.repo_id={ds.repo_id}", f"--dataset.root={ds.root}", "--dataset.video_backend=pyav",
        "--policy.type=depth_lewm", "--policy.device=cpu",
        "--policy.push_to_hub=true", "--policy.repo_id=alice/trained",
        *[f"--policy.{k}={v}" for k, v in TINY_MODEL.items()],
        "--batch_size=2", "--steps=3", "--save_freq=3", "--log_freq=1", "--num_workers=0", f"--output_dir={out}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "0"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]

    trained = local_hub.server.files("alice/trained")
    assert {"config.json", "model.safetensors", "train_config.json", "README.md", "policy_preprocessor.json"} <= set(trained)
    assert json.loads(trained["config.json"])["replinear_rank"] == 0
    assert json.loads(trained["train_config.json"])["policy"]["replinear_rank"] == TINY_MODEL["replinear_rank"]
    weights = tmp_path / "trained.safetensors"
    weights.write_bytes(trained["model.safetensors"])
    with safe_open(str(weights), framework="pt") as f:
        assert not [k for k in f.keys() if "branch" in k]
    local_ckpt = out / "checkpoints" / "last" / "pretrained_model"
    with safe_open(str(local_ckpt / "model.safetensors"), framework="pt") as f:
        assert [k for k in f.keys() if "branch" in k]  # the training checkpoint keeps its branches locally

    proc = subprocess.run(
        [str(bin_dir / "depth-wm"), "push", str(out), "alice/cli"], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    from_cli = local_hub.server.files("alice/cli")
    assert from_cli.keys() == trained.keys()
    for name, data in trained.items():  # the card differs only by the repo it names
        renamed = from_cli[name].replace(b"alice/cli", b"alice/trained").replace(b"model_name: cli", b"model_name: trained")
        assert renamed == data, f"{name} differs between the two pushes"
