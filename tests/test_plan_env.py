"""The closed-loop goal-reaching environment, its baselines, the planner in a closed loop, and lerobot-eval."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

from conftest import REPO_ROOT
from eval_fixtures import save_untrained_policy

from dataset_conversion.poses import planar_actions
from lerobot_depth_wm.envs.closed_loop import (
    OracleController,
    RandomController,
    evaluate_planning,
    make_env,
    markdown_table,
    run_episodes,
)
from lerobot_depth_wm.envs.goal_reach import ACTION_HIGH, ACTION_LOW, planar_pose7

ENV = {"image_size": 64, "max_episode_steps": 60}
TINY_PLANNER = dict(image_size=64, replinear_rank=0, cem_samples=16, cem_elites=4, cem_iterations=2, cem_horizon=3)


def test_env_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    env = make_env(ENV)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advisory notes (asymmetric Box, unbounded pose) are not failures
        check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert obs["pixels"]["rgb"].shape == obs["pixels"]["goal"].shape == (64, 64, 3)
    assert 1.5 <= info["position_error_m"] <= 3.0 and not info["is_success"]
    assert env.render().shape == (64, 128, 3)
    assert env.get_wrapper_attr("_max_episode_steps") == 60


def test_env_actions_mean_what_the_converter_derives_from_poses():
    env = make_env(ENV)
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(ACTION_LOW, ACTION_HIGH, size=(12, 3)).astype(np.float32)
    poses = [info["pose"]]
    for a in actions:
        *_, info = env.step(a)
        poses.append(info["pose"])
    poses7 = np.stack([planar_pose7(*p) for p in poses])
    np.testing.assert_allclose(planar_actions(poses7, 0.1), actions, atol=1e-4)
    # out-of-range commands are clipped to the action space
    before = info["pose"]
    *_, info = env.step(np.array([9.0, 0.0, 0.0], dtype=np.float32))
    assert np.hypot(*(info["pose"][:2] - before[:2])) == pytest.approx(ACTION_HIGH[0] * 0.1, abs=1e-6)


def test_oracle_succeeds_on_most_episodes_and_random_rarely():
    oracle = run_episodes(OracleController(), ENV, 8, seed=1000)
    random = run_episodes(RandomController(0), ENV, 8, seed=1000)
    assert sum(r.success for r in oracle) >= 7
    assert all(r.final_position_error_m < 0.3 and r.final_heading_error_rad < 0.15 for r in oracle if r.success)
    assert sum(r.success for r in random) <= 1
    assert np.mean([r.final_position_error_m for r in random]) > 0.3


def test_planner_in_a_closed_loop_short_history_clipped_actions(tmp_path, make_dataset):
    ds = make_dataset(image_size=64, n_frames=8)
    path = save_untrained_policy(ds.root, tmp_path / "policy", **TINY_PLANNER, cem_init_std=50.0)
    cfg = json.loads((path / "config.json").read_text())
    low, high = (torch.tensor(v) for v in cfg["plan_action_range"])  # recorded from the dataset statistics
    stats = ds.load().meta.stats["action"]
    results = evaluate_planning({"tiny": path}, ("zero",), n_episodes=1, env_kwargs={"episode_length": 4}, log=lambda *_: None)
    episodes = results["episodes"]["tiny"]
    assert episodes[0]["steps"] == 4 and 0 < results["controllers"]["tiny"]["plan_ms_per_step"]["value"]
    assert "| tiny |" in markdown_table(results) and "| zero |" in markdown_table(results)

    # Step by step: from reset the history grows 1, 2, 3 (history_size), and a huge sampling std still yields
    # actions inside the dataset's range (the raw action the postprocessor returns).
    from lerobot_depth_wm.envs.closed_loop import PolicyController

    controller = PolicyController(path)
    controller.reset()
    env = make_env({**ENV, "max_episode_steps": 5})
    obs, info = env.reset(seed=1)
    for step in range(4):
        action = controller.act(obs, info)
        assert len(controller.policy._latents) == min(step + 1, 3)
        assert np.all(action >= np.asarray(stats["min"]) - 1e-4) and np.all(action <= np.asarray(stats["max"]) + 1e-4)
        obs, _, _, _, info = env.step(action)
    assert (high > low).all()


def test_planner_episodes_repeat_exactly_whatever_drew_random_numbers_before(tmp_path, make_dataset):
    ds = make_dataset(image_size=64, n_frames=8)
    path = save_untrained_policy(ds.root, tmp_path / "policy", **TINY_PLANNER)
    from lerobot_depth_wm.envs.closed_loop import PolicyController

    controller, env = PolicyController(path), {**ENV, "max_episode_steps": 6}
    runs = []
    for _ in range(2):
        torch.seed()  # the global generator in an unknown state, as after other work in the process
        episodes = run_episodes(controller, env, 2, seed=1000)
        runs.append([(e.seed, e.success, e.steps, e.final_position_error_m, e.final_heading_error_rad) for e in episodes])
    assert runs[0] == runs[1]
    assert runs[0][0][3] != runs[0][1][3]  # two different episodes, not one result repeated


@pytest.mark.slow
def test_lerobot_eval_runs_the_environment_with_an_exported_policy(tmp_path, make_dataset):
    ds = make_dataset(image_size=64, n_frames=8)
    path = save_untrained_policy(ds.root, tmp_path / "policy", **TINY_PLANNER)
    out = tmp_path / "eval"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "HF_HUB_OFFLINE": "1"}
    cmd = [str(REPO_ROOT / ".venv/bin/lerobot-eval") if (REPO_ROOT / ".venv/bin/lerobot-eval").exists() else "lerobot-eval",
           f"--policy.path={path}", "--env.type=depth_wm_goal", "--eval.n_episodes=2", "--eval.batch_size=1",
           "--env.episode_length=8", f"--output_dir={out}"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
    assert len(info["per_task"][0]["metrics"]["successes"]) == 2
    assert len(list((out / "videos").rglob("*.mp4"))) == 2


def test_compare_plan_metric_appends_a_row_per_variant(tmp_path, make_dataset):
    from lerobot_depth_wm.eval.plan_metric import run_plan_metric

    ds = make_dataset(image_size=64, n_frames=8)
    exports = {v: save_untrained_policy(ds.root, tmp_path / v, **TINY_PLANNER) for v in ("vanilla", "depth_reg")}
    (tmp_path / "eval").mkdir()
    (tmp_path / "eval" / "report.md").write_text("# Report\n\n| metric | vanilla | depth_reg |\n")
    config = {"output_dir": str(tmp_path), "plan": {"episodes": 1, "baselines": ["oracle"], "env": {"episode_length": 3}}}
    results = run_plan_metric(config, exports, log=lambda *_: None)
    assert set(results["controllers"]) == {"vanilla", "depth_reg", "oracle"}
    report = (tmp_path / "eval" / "report.md").read_text()
    assert report.startswith("# Report") and "## Closed-loop goal reaching (plan)" in report
    assert all(f"| {name} |" in report for name in ("vanilla", "depth_reg", "oracle"))
    saved = json.loads((tmp_path / "eval" / "plan" / "results.json").read_text())
    assert saved["settings"]["env"]["episode_length"] == 3 and len(saved["episodes"]["oracle"]) == 1
