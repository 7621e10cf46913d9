"""CEM planner on known dynamics, and the policy's receding-horizon action selection."""

import pytest
import torch

from lerobot_depth_wm.common.errors import BatchError
from lerobot_depth_wm.model.planner import cem_plan

RGB = "observation.images.rgb"


def point_mass(latents, action_blocks):
    """Known dynamics: latent = 2-d position, next position = position + action."""
    return latents + action_blocks


def test_cem_reaches_the_goal_of_known_dynamics():
    start = torch.tensor([[0.0, 0.0], [1.0, -1.0]])  # (B, D)
    goal = torch.tensor([[2.0, -1.5], [-1.0, 0.5]])
    gen = torch.Generator().manual_seed(0)
    plan = cem_plan(
        point_mass, start[:, None], torch.zeros(2, 0, 2), goal,
        horizon=5, num_samples=300, num_elites=30, num_iterations=30, init_std=1.0, max_context=3, generator=gen,
    )
    assert plan.shape == (2, 5, 2)
    reached = start + plan.sum(1)  # executing the plan under the true dynamics
    torch.testing.assert_close(reached, goal, atol=0.05, rtol=0)
    # a context longer than 1 and past actions are handled the same way
    history = torch.stack([start - 0.3, start], dim=1)  # (B, 2, D)
    plan = cem_plan(
        point_mass, history, torch.full((2, 1, 2), 0.3), goal,
        horizon=3, num_samples=300, num_elites=30, num_iterations=30, init_std=1.0, max_context=3, generator=gen,
    )
    torch.testing.assert_close(start + plan.sum(1), goal, atol=0.05, rtol=0)


def test_select_action_queue_replans_and_resets(tiny_rgbd, policy_kit):
    kit = policy_kit(tiny_rgbd, cem_receding_horizon=2, cem_horizon=3, cem_samples=16, cem_iterations=2)
    policy = kit.policy.eval()
    frame = kit.batch([0])[RGB][:, 0]  # (1, 3, H, W)
    with pytest.raises(BatchError, match="set_goal"):
        policy.select_action({RGB: frame})
    policy.reset()
    policy.set_goal(kit.batch([10])[RGB][0, 0])
    actions = [policy.select_action({RGB: frame}) for _ in range(5)]
    assert all(a.shape == (1, 3) for a in actions)
    assert len(policy._latents) == 3  # one per frame, capped at history_size
    assert len(policy._action_queue) == 1  # plans of 2 blocks: replanned at steps 0, 2, 4
    chunk = policy.predict_action_chunk({RGB: frame})
    assert chunk.shape == (1, 2, 3)
    policy.reset()
    assert not policy._latents and not policy._action_queue
    # a goal in the batch (goal_key) takes precedence over set_goal
    goal_frame = kit.batch([12])[RGB][:, 0]
    assert policy.select_action({RGB: frame, policy.config.goal_key: goal_frame}).shape == (1, 3)
