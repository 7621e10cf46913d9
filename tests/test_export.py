"""Merge/export (`depth-wm export`) and strict, safe loading of depth_lewm checkpoints."""

import json
import shutil

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import make_policy
from lerobot.processor import PolicyProcessorPipeline

from lerobot_depth_wm import DepthLewmPolicy
from lerobot_depth_wm.cli import main as depth_wm
from lerobot_depth_wm.common.errors import CheckpointError
from lerobot_depth_wm.deploy.export import merge_policy

RGB = "observation.images.rgb"


@pytest.fixture
def trained_checkpoint(tiny_rgbd, policy_kit, tmp_path):
    """A training-style checkpoint folder whose RepLinear branches are non-zero (as after training)."""
    kit = policy_kit(tiny_rgbd)
    folder = tmp_path / "run" / "checkpoints" / "000002" / "pretrained_model"
    policy = kit.save_trained_like(folder)
    (tmp_path / "run" / "checkpoints" / "last").symlink_to("000002")
    return kit, policy.eval(), folder


def _outputs(policy, batch):
    with torch.no_grad():
        z = policy.encode(batch[RGB])
        blocks = policy.action_blocks(batch["action"])
        return {
            "encode": z,
            "predict": policy.predict(z[:, :3], blocks),
            "rollout": policy.rollout(z[:, :2], torch.cat([blocks, blocks], 1)[:, :5], horizon=4),
            "surprise": policy.surprise(batch[RGB], blocks),
        }


def _rel_err(a, b):
    return ((a - b).norm() / b.norm()).item()


def test_merge_gives_vanilla_architecture_and_same_outputs(trained_checkpoint):
    kit, policy, _ = trained_checkpoint
    merged = merge_policy(policy)
    assert merged.config.replinear_rank == 0 and policy.config.replinear_rank == 4
    assert not any("branch" in k for k in merged.state_dict())
    vanilla = DepthLewmPolicy(type(policy.config)(**{**_fields(policy.config), "replinear_rank": 0}))
    assert sum(p.numel() for p in merged.parameters()) == sum(p.numel() for p in vanilla.parameters())
    assert sum(p.numel() for p in merged.parameters()) < sum(p.numel() for p in policy.parameters())
    assert all(p.dtype == torch.float32 for p in merged.parameters())
    batch = kit.batch()
    ref, out = _outputs(policy, batch), _outputs(merged, batch)
    for key in ref:
        assert _rel_err(out[key], ref[key]) < 1e-5, key
    # The branches matter: dropping them (base weights only) changes the predictions.
    dropped = DepthLewmPolicy(merged.config)
    dropped.load_state_dict({k: v for k, v in policy.state_dict().items() if "branch" not in k})
    assert _rel_err(_outputs(dropped.eval(), batch)["predict"], ref["predict"]) > 1e-3


def _fields(cfg):
    import dataclasses

    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.init}


def test_depth_wm_export_writes_a_loadable_merged_folder(trained_checkpoint, tiny_rgbd, tmp_path, capsys):
    kit, policy, folder = trained_checkpoint
    out = tmp_path / "export"
    assert depth_wm(["export", str(tmp_path / "run"), str(out)]) == 0  # the output dir resolves to checkpoints/last
    config = json.loads((out / "config.json").read_text())
    assert config["type"] == "depth_lewm" and config["replinear_rank"] == 0
    with safe_open(out / "model.safetensors", framework="pt") as fh:
        keys = list(fh.keys())
    assert keys and not any("branch" in k for k in keys)
    assert {p.name for p in folder.glob("policy_*")} <= {p.name for p in out.iterdir()}
    loaded = DepthLewmPolicy.from_pretrained(out)
    batch = kit.batch()
    ref = _outputs(policy, batch)
    for key, value in _outputs(loaded, batch).items():
        assert _rel_err(value, ref[key]) < 1e-5, key
    # the copied processors still work
    pre = PolicyProcessorPipeline.from_pretrained(out, config_filename="policy_preprocessor.json")
    assert pre.steps[3].depth_key == "observation.images.depth"
    # LeRobot's --policy.path route: config from the folder, make_policy -> our from_pretrained
    cfg = PreTrainedConfig.from_pretrained(out)
    cfg.pretrained_path = out
    via_lerobot = make_policy(cfg, ds_meta=tiny_rgbd.load().meta)
    for key, value in _outputs(via_lerobot, batch).items():
        assert _rel_err(value, ref[key]) < 1e-5, key
    # Never overwrite silently.
    assert depth_wm(["export", str(folder), str(out)]) == 1
    assert "already exists" in capsys.readouterr().err


def test_training_checkpoint_round_trips_exactly(trained_checkpoint):
    kit, policy, folder = trained_checkpoint
    loaded = DepthLewmPolicy.from_pretrained(folder)
    assert loaded.config.replinear_rank == 4
    for k, v in policy.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k


def _copy(folder, tmp_path, name, **config_changes):
    """A copy of a pretrained folder, with `config_changes` written into its config.json."""
    dst = tmp_path / name
    shutil.copytree(folder, dst)
    if config_changes:
        config = json.loads((dst / "config.json").read_text())
        (dst / "config.json").write_text(json.dumps({**config, **config_changes}))
    return dst


def test_strict_loading_names_missing_unexpected_and_misshaped_keys(trained_checkpoint, tmp_path):
    _, _, folder = trained_checkpoint
    state = load_file(folder / "model.safetensors")
    missing = _copy(folder, tmp_path, "missing")
    save_file({k: v for k, v in state.items() if k != "model.projector.fc2.bias"}, missing / "model.safetensors")
    with pytest.raises(CheckpointError, match=r"missing keys \['model.projector.fc2.bias'\]"):
        DepthLewmPolicy.from_pretrained(missing)
    extra = _copy(folder, tmp_path, "extra")
    save_file({**state, "model.extra.weight": torch.zeros(2)}, extra / "model.safetensors")
    with pytest.raises(CheckpointError, match=r"unexpected keys \['model.extra.weight'\]"):
        DepthLewmPolicy.from_pretrained(extra)
    shaped = _copy(folder, tmp_path, "shaped")
    save_file({**state, "model.projector.fc2.bias": torch.zeros(7)}, shaped / "model.safetensors")
    with pytest.raises(CheckpointError, match=r"model.projector.fc2.bias: file \(7,\) vs model \(32,\)"):
        DepthLewmPolicy.from_pretrained(shaped)


def test_unmerged_weights_under_a_merged_config_are_refused(trained_checkpoint, tmp_path):
    _, _, folder = trained_checkpoint
    edited = _copy(folder, tmp_path, "edited", replinear_rank=0)
    with pytest.raises(CheckpointError, match=r"branch tensors.*replinear_rank=0.*depth-wm export"):
        DepthLewmPolicy.from_pretrained(edited)


def test_foreign_and_pickled_checkpoints_are_refused(trained_checkpoint, tmp_path):
    _, _, folder = trained_checkpoint
    foreign = _copy(folder, tmp_path, "foreign", type="act")
    with pytest.raises(CheckpointError, match=r"type 'act', not 'depth_lewm'"):
        DepthLewmPolicy.from_pretrained(foreign)
    pickled = _copy(folder, tmp_path, "pickled")
    torch.save(load_file(folder / "model.safetensors"), pickled / "pytorch_model.bin")
    (pickled / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match=r"pickled weights \['pytorch_model.bin'\]"):
        DepthLewmPolicy.from_pretrained(pickled)
    with pytest.raises(CheckpointError, match="no config.json"):
        DepthLewmPolicy.from_pretrained(tmp_path / "run")


def test_loading_a_folder_parses_its_config_as_lerobot_does_and_leaves_no_temporary_file(
    trained_checkpoint, tmp_path, monkeypatch
):
    """LeRobot 0.6.1's PreTrainedConfig.from_pretrained leaves one file in the temp dir per call; ours leaves none."""
    import tempfile

    from lerobot_depth_wm.common.pretrained_files import load_config

    _, _, folder = trained_checkpoint
    scratch = tmp_path / "tmpdir"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where both loaders put temporary files
    theirs = PreTrainedConfig.from_pretrained(folder)
    assert len(list(scratch.iterdir())) == 1  # LeRobot's leftover, the reason for load_config
    for leftover in scratch.iterdir():
        leftover.unlink()
    ours = load_config(folder)
    assert ours == theirs and type(ours) is type(theirs)
    overridden = load_config(folder, cli_overrides=["--history_size=2"])
    assert overridden.history_size == 2 and ours.history_size != 2
    loaded = DepthLewmPolicy.from_pretrained(folder)  # our strict loader, which uses load_config
    assert loaded.config == theirs
    assert list(scratch.iterdir()) == []
