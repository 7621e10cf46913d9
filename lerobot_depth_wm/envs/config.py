"""`--env.type=depth_wm_goal`: the goal-reaching environment as a LeRobot EnvConfig (for `lerobot-eval`).

LeRobot's default `create_envs` looks the gymnasium id up and, when absent, imports `package_name`, which
registers it (lerobot_depth_wm/envs/__init__.py). Example:
    lerobot-eval --policy.path=outputs/demo/export/depth_reg --env.type=depth_wm_goal --eval.n_episodes=20
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_depth_wm.envs import GYM_ID
from lerobot_depth_wm.envs.goal_reach import FPS


@EnvConfig.register_subclass("depth_wm_goal")
@dataclass
class DepthWMGoalEnv(EnvConfig):
    """Reach a goal pose shown as an image in the built-in scenes (lerobot_depth_wm/envs/goal_reach.py).

    Args:
        domain: "field" (crop rows, the demo's training domain), "field_dusk" or "offroad".
        image_size: Frame size in px; must equal the policy's image_size.
        episode_length: max_episode_steps (at fps 10: seconds x 10).
        goal_distance_min_m / goal_distance_max_m: Distance of the goal from the start.
        goal_bearing_rad: Largest angle between the start heading and the direction to the goal.
        goal_heading_change_rad: Largest heading change between start and goal.
        success_position_m / success_heading_rad: Success thresholds (both must hold).
    """

    task: str | None = "GoalReach-v0"
    fps: int = FPS
    domain: str = "field"
    image_size: int = 64
    episode_length: int = 60
    goal_distance_min_m: float = 1.5
    goal_distance_max_m: float = 3.0
    goal_bearing_rad: float = 0.3
    goal_heading_change_rad: float = 0.4
    success_position_m: float = 0.3
    success_heading_rad: float = 0.15
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "pixels/rgb": f"{OBS_IMAGES}.rgb",
            "agent_pos": OBS_STATE,
        }
    )

    def __post_init__(self) -> None:
        # The goal image reaches the policy as `observation.images.goal` (LeRobot maps every `pixels` entry)
        # but is not declared: LeRobot requires the declared cameras to be a subset of the policy's inputs
        # (rgb, plus depth for training), and the goal is a planning target, not a camera.
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
            "pixels/rgb": PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_size, self.image_size, 3)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(7,)),
        }

    @property
    def package_name(self) -> str:
        return "lerobot_depth_wm.envs"

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "domain": self.domain,
            "image_size": self.image_size,
            "fps": self.fps,
            "goal_distance_m": (self.goal_distance_min_m, self.goal_distance_max_m),
            "goal_bearing_rad": self.goal_bearing_rad,
            "goal_heading_change_rad": self.goal_heading_change_rad,
            "success_position_m": self.success_position_m,
            "success_heading_rad": self.success_heading_rad,
            "max_episode_steps": self.episode_length,
        }
