"""Motion trace (eval/motion_trace.py, scripts/motion_trace.py): relative step and action gain read what they say,
the CLS row is the encoder's output before the projector, and the z row is the number the learning curves report."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from conftest import load_script
from lerobot_depth_wm.eval import motion_trace as mt
from lerobot_depth_wm.eval import vo_probe
from lerobot_depth_wm.eval.curves import heldout_curves
from lerobot_depth_wm.eval.data import LatentCache, encode_dataset, load_dataset, load_policy, parse_source
from lerobot_depth_wm.eval.suite import EvalOptions


def test_relative_step_is_zero_for_a_still_latent_and_one_for_independent_frames():
    rng = np.random.default_rng(0)
    episodes = np.repeat(np.arange(4), 250)
    still = np.repeat(rng.normal(size=(4, 8)), 250, axis=0)  # one latent per episode: nothing moves within one
    assert mt.relative_step(still, episodes, 5) == 0.0
    assert mt.relative_step(rng.normal(size=(1000, 8)), episodes, 5) == pytest.approx(1.0, abs=0.05)
    walk = np.cumsum(rng.normal(size=(1000, 8)), axis=0)  # a slow drift: far apart overall, close step to step
    assert 0.0 < mt.relative_step(walk, episodes, 5) < 0.1
    # The gap counts frames within an episode: no pair crosses an episode boundary.
    jumps = np.repeat(np.arange(4.0), 250)[:, None] * np.ones((1, 8))
    assert mt.relative_step(jumps, episodes, 1) == 0.0
    with pytest.raises(ValueError, match="longer than the gap"):
        mt.relative_step(still[:8], episodes[:8], 10)


def _saved(kit, folder, trained: bool):
    """The kit's policy saved as a pretrained folder, as initialised (AdaLN-zero) or as a trained one."""
    if trained:
        kit.save_trained_like(folder)
    else:
        for part in (kit.policy, kit.preprocessor, kit.postprocessor):
            part.save_pretrained(folder)
    return load_policy(parse_source(f"m={folder}"), device="cpu")


def test_action_gain_is_zero_when_the_predictor_ignores_actions_and_is_what_swapping_them_costs(tiny_rgbd, policy_kit,
                                                                                               tmp_path):
    kit = policy_kit(tiny_rgbd, frameskip=1)
    data = load_dataset(parse_source(f"tiny={tiny_rgbd.root}"))
    fresh = _saved(kit, tmp_path / "fresh", trained=False)
    encoded = encode_dataset(fresh, data, LatentCache(None))
    gain = mt.action_gain(encoded, fresh)
    assert gain.value == pytest.approx(0.0, abs=1e-6)  # AdaLN-zero: the actions do not reach the output yet
    assert gain.n_groups == 2 and gain.n > 10

    trained = _saved(kit, tmp_path / "trained", trained=True)
    with torch.no_grad():  # a conditioning strong enough for these slow, smooth actions to move the output
        for p in trained.policy.model.action_encoder.parameters():
            p.normal_(std=1.0)
    encoded = encode_dataset(trained, data, LatentCache(None))
    gain = mt.action_gain(encoded, trained, seed=3)
    # The same number by hand: every clip of history 3 + 1, its actions against the permuted clips' actions.
    n = trained.history_size
    starts = [s for e in (0, 1) for s in range(16 * e, 16 * e + 16 - n)]  # frameskip 1: frames s..s+n
    frames = np.array([[s + i for i in range(n + 1)] for s in starts])
    blocks = np.array([[s + i for i in range(n)] for s in starts])
    other = np.random.default_rng(3).permutation(len(starts))
    other[other == np.arange(len(starts))] = (other[other == np.arange(len(starts))] + 1) % len(starts)
    z = torch.as_tensor(encoded.latents["rgb"][frames])
    preds, errors = [], []
    for rows in (blocks, blocks[other]):
        preds.append(trained.predict(z[:, :n], torch.as_tensor(encoded.actions[rows]))[:, -1])
        errors.append(((preds[-1] - z[:, -1]) ** 2).mean())
    assert gain.value == pytest.approx(float(1 - errors[0] / errors[1]), abs=1e-6)
    # Its predictions move with the actions, yet it has not learned what they mean: the true ones do not help.
    assert (preds[0] - preds[1]).abs().max() > 1e-2 and abs(gain.value) < 0.05 and gain.ci_low <= gain.value <= gain.ci_high

    # Latents that follow the predictor exactly under the dataset's actions (each episode rolled out by the model
    # itself from three random latents): the true actions remove all of its error.
    rolled = encoded.latents["rgb"].copy()
    for first in (0, 16):
        for t in range(first + n, first + 16):
            window = torch.as_tensor(rolled[None, t - n : t])
            rolled[t] = trained.predict(window, torch.as_tensor(encoded.actions[None, t - n : t]))[0, -1].numpy()
    follows = replace(encoded, latents={"rgb": rolled})
    assert mt.action_gain(follows, trained, seed=3).value == pytest.approx(1.0, abs=1e-6)


@pytest.mark.slow
def test_the_script_traces_every_checkpoint_with_the_curves_vo_and_the_encoders_cls(tiny_rgbd, policy_kit, make_dataset,
                                                                                    tmp_path, capsys):
    train_dir = tmp_path / "run"
    kit = policy_kit(tiny_rgbd, frameskip=1)
    for step in (2, 4):  # two checkpoints of one run, as lerobot-train lays them out
        kit.save_trained_like(train_dir / "checkpoints" / f"{step:06d}" / "pretrained_model")
        with torch.no_grad():
            for p in kit.policy.parameters():
                p.add_(0.02 * torch.randn_like(p))
    other = make_dataset(n_episodes=3, n_frames=16, seed=1)
    datasets = [f"train={tiny_rgbd.root}", f"held={other.root}"]
    args = ["--run", f"r={train_dir}", "--probe-train", "train", "--show", "held", "--gap", "1"]
    for spec in datasets:
        args += ["--dataset", spec]
    script = load_script("motion_trace")
    with pytest.raises(SystemExit) as bad:
        script.main([*args, "--steps", "3", "--out", str(tmp_path / "x")])
    assert bad.value.code == 2 and "no checkpoints/<step>/pretrained_model there at steps [3]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main([*args, "--show", "nope", "--out", str(tmp_path / "x")])
    assert "--show 'nope' is not one of the --dataset names ['train', 'held']" in capsys.readouterr().err

    curves_dir = tmp_path / "curves"  # the learning curves' own evaluation, whose latents the trace reuses
    rows = heldout_curves(train_dir, datasets, curves_dir, EvalOptions(probe_train="train", vo_gap=1))
    script.main([*args, "--cache", str(curves_dir / "cache"), "--out", str(tmp_path / "out")])
    results = json.loads((tmp_path / "out" / "motion_trace.json").read_text())
    traced = results["runs"]["r"]
    assert [r["step"] for r in traced] == [2, 4] and results["probe_train"] == "train"
    for row, curve in zip(traced, rows):
        for name in ("train", "held"):
            assert row["datasets"][name]["vo_skill"] == pytest.approx(curve["vo_skill"][name], abs=1e-9)
            assert row["datasets"][name]["rank"] == pytest.approx(curve["effective_rank"][name], abs=1e-9)
    assert len(list((tmp_path / "out" / "cache").glob("*.npy"))) == 4  # z came from the curves' cache: only CLS, 2 x 2
    # The CLS row is the encoder's output, before the projector.
    model = load_policy(parse_source(f"m={train_dir / 'checkpoints' / '000004' / 'pretrained_model'}"), device="cpu")
    data = {d.name: d for d in (load_dataset(parse_source(s)) for s in datasets)}
    cls = {n: encode_dataset(model.backbone_view(), d, LatentCache(None)).latents["rgb"] for n, d in data.items()}
    assert cls["held"].shape[1] == model.policy.config.embed_dim
    splits = {n: vo_probe.ProbeSplit(z, data[n].delta_pose, data[n].episode_index, n) for n, z in cls.items()}
    expected = vo_probe.heldout_skills(splits, "train", gap=1)["held"]["value"]
    assert traced[1]["datasets"]["held"]["vo_skill_cls"] == pytest.approx(expected, abs=1e-9)
    assert traced[1]["datasets"]["held"]["vo_skill_cls"] != pytest.approx(traced[1]["datasets"]["held"]["vo_skill"])
    table = (tmp_path / "out" / "motion_trace.md").read_text()
    assert "**r** on held" in table and "| checkpoint | 2 | 4 |" in table and "| action gain |" in table
    assert (tmp_path / "out" / "motion_trace.png").stat().st_size > 10_000
