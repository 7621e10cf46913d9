"""Closed-loop environments over the built-in procedural scenes (gymnasium), and their LeRobot registration.

Importing this package registers the gymnasium id `depth_wm/GoalReach-v0` (goal_reach.py); `config.py`
registers `--env.type=depth_wm_goal` with LeRobot, whose default `create_envs` imports this package.
"""

import gymnasium as gym

GYM_ID = "depth_wm/GoalReach-v0"

if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point="lerobot_depth_wm.envs.goal_reach:GoalReachEnv")
