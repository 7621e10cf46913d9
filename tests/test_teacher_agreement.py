"""Teacher agreement (eval/teacher_agreement.py, scripts/teacher_agreement.py): the latents it compares are the ones
the depth loss compares in training, its teacher view is the preprocessor's, and its numbers read what they say."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import REPO_ROOT, load_script
from eval_fixtures import DEPTH_KEY, RGB_KEY
from lerobot_depth_wm.eval import teacher_agreement as ta
from lerobot_depth_wm.eval.data import load_dataset, parse_source

CLIPS = [3, 7, 11, 15, 20, 25, 31]  # clips with no padded frame (frameskip 1, history 3) in both tiny episodes


def test_latents_are_the_ones_the_depth_loss_compares(tiny_rgbd, policy_kit):
    # float32 training, as the script encodes: `dtype: auto`'s bf16 autocast on a native-bf16 CPU rounds the
    # training-side depth loss by ~1e-2, far above the 1e-5 this checks
    kit = policy_kit(tiny_rgbd, frameskip=1, dtype="float32", teacher_dtype="float32")
    batch = kit.batch(CLIPS)
    assert not batch[f"{RGB_KEY}_is_pad"].any() and not batch[f"{DEPTH_KEY}_is_pad"].any()
    kit.policy.train()
    with torch.no_grad():
        _, logs = kit.policy.forward(batch)
    rgb, teacher = batch[RGB_KEY].flatten(0, 1), batch[DEPTH_KEY].flatten(0, 1)  # (B*T, 3, H, W)
    z_rgb, z_teacher, stats = ta.encode_as_in_training(kit.policy, rgb, teacher)
    cos = (z_rgb * z_teacher).sum(1) / (np.linalg.norm(z_rgb, axis=1) * np.linalg.norm(z_teacher, axis=1))
    assert 1.0 - cos.mean() == pytest.approx(logs["depth_loss"], abs=1e-5)
    assert kit.policy.training  # the policy's mode is given back
    # Statistics passed in are used instead of the frames' own: the first frames alone, normalised with the
    # whole batch's statistics, come out as they did inside the batch.
    z_part, _, _ = ta.encode_as_in_training(kit.policy, rgb[:5], teacher[:5], stats)
    np.testing.assert_allclose(z_part, z_rgb[:5], atol=1e-5)
    z_own, _, _ = ta.encode_as_in_training(kit.policy, rgb[:5], teacher[:5])
    assert np.abs(z_own - z_rgb[:5]).max() > 1e-2


def test_views_are_the_frames_and_the_preprocessors_depth_rendering(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd, frameskip=1)
    data = load_dataset(parse_source(f"tiny={tiny_rgbd.root}"))
    rgb, teacher = ta.read_views(data, kit.policy.config)
    assert rgb.shape == teacher.shape == (data.n_frames, 3, tiny_rgbd.image_size, tiny_rgbd.image_size)
    batch = kit.batch(CLIPS)  # clip i ends at dataset frame i
    torch.testing.assert_close(teacher[CLIPS], batch[DEPTH_KEY][:, -1])
    torch.testing.assert_close(rgb[CLIPS], batch[RGB_KEY][:, -1])
    assert ta.view_std(teacher) > 0.05  # the tiny scene's depth moves with the robot
    assert ta.view_std(teacher[:1].expand(4, -1, -1, -1)) == 0.0


def test_agreement_tells_aligned_latents_from_unrelated_ones():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(400, 16))
    episodes = np.repeat(np.arange(4), 100)
    aligned = ta.agreement(z, z + 0.1 * rng.normal(size=z.shape), episodes)
    unrelated = ta.agreement(z, rng.normal(size=z.shape), episodes)
    assert aligned["cos"] > 0.99 and abs(aligned["cos_shuffled"]) < 0.1
    assert abs(unrelated["cos"]) < 0.1
    assert aligned["rgb"]["rank"] > 12 and aligned["n_frames"] == 400


@pytest.mark.slow
def test_the_script_writes_every_model_and_dataset_and_refuses_an_unknown_training_set(tiny_rgbd, policy_kit, make_dataset,
                                                                                       tmp_path, capsys):
    kit = policy_kit(tiny_rgbd, frameskip=1)
    kit.save_trained_like(tmp_path / "model")
    other = make_dataset(n_episodes=3, n_frames=16, seed=1)
    args = ["--policy", f"m={tmp_path / 'model'}", "--dataset", f"train={tiny_rgbd.root}", "--dataset",
            f"held={other.root}", "--gap", "1"]
    script = load_script("teacher_agreement")
    with pytest.raises(SystemExit) as bad:
        script.main([*args, "--train-data", "nope", "--out", str(tmp_path / "x")])
    assert bad.value.code == 2
    assert "--train-data 'nope' is not one of the --dataset names ['train', 'held']" in capsys.readouterr().err
    # A missing folder is one line from the command, not a traceback (the one case that needs its own process).
    missing = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "teacher_agreement.py"), *args,
                              "--dataset", f"gone={tmp_path / 'gone'}", "--out", str(tmp_path / "x")],
                             capture_output=True, text=True)
    assert missing.returncode == 1 and "Traceback" not in missing.stderr
    assert f"--dataset 'gone={tmp_path / 'gone'}'" in missing.stderr and "neither an existing folder" in missing.stderr
    script.main([*args, "--train-data", "train", "--out", str(tmp_path / "out")])
    results = json.loads((tmp_path / "out" / "teacher_agreement.json").read_text())
    assert set(results["models"]["m"]) == {"train", "held"} and results["train_data"] == "train"
    for row in results["models"]["m"].values():
        assert -1.0 <= row["cos"] <= 1.0
        assert {"value", "ci"} <= set(row["rgb"]["vo_skill"]) and {"value", "ci"} <= set(row["teacher"]["vo_skill"])
    assert results["models"]["m"]["held"]["n_frames"] == 48
    assert "| m | held |" in (tmp_path / "out" / "teacher_agreement.md").read_text()
    # Another cutoff renders another teacher view (the tiny scene's depth spans 0.2-3 m; the model's cutoff is 1 m).
    script.main([*args, "--depth-cutoff-m", "3", "--out", str(tmp_path / "far")])
    far = json.loads((tmp_path / "far" / "teacher_agreement.json").read_text())
    far_view, near_view = far["models"]["m"]["held"]["teacher_view"], results["models"]["m"]["held"]["teacher_view"]
    assert far_view["cutoff_m"] == 3.0 and near_view["cutoff_m"] == 1.0
    assert far_view["std"] != pytest.approx(near_view["std"], rel=0.05)
    assert "(3 m) |" in (tmp_path / "far" / "teacher_agreement.md").read_text()
