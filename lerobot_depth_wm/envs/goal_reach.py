"""`GoalReachEnv`: drive a base to a goal pose in the built-in procedural world, seeing only images.

The scenes and camera are those of `depth-wm convert synthetic` (dataset_conversion.sources.synthetic:
`field` crop rows seen from a camera 0.8 m high pitched 35 degrees down, `field_dusk` the same at dusk,
`offroad` rocks, mounds and trees),
rendered at `image_size` px. State = planar base pose (x, y, yaw). An action is `v_forward v_left yaw_rate`
(REP-103: m/s, m/s, rad/s, base frame) held for dt = 1 / fps; the pose advances by the inverse of the
converter's `planar_actions`: p' = p + R(yaw) [v_forward, v_left] dt, yaw' = yaw + yaw_rate dt, so the
dataset's actions and the environment's mean the same motion.

Episodes: the start pose is drawn like a `field` episode's (on a crop row, heading along it); the goal lies
`goal_distance_m` ahead within +/- `goal_bearing_rad` of the start heading, with a heading change of up to
+/- `goal_heading_change_rad`. Observations: {"pixels": {"rgb": current frame, "goal": the frame seen at the
goal pose}, "agent_pos": pose relative to the start (x y z qx qy qz qw, like the datasets' observation.state)}.
LeRobot maps them to `observation.images.rgb`, `observation.images.goal` (the policy's goal_key) and
`observation.state`. Success (`info["is_success"]`, terminates the episode): position error below
`success_position_m` AND absolute heading error below `success_heading_rad`. Episodes are truncated after
`max_episode_steps` (LeRobot's TimeLimit, set by the EnvConfig).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dataset_conversion.poses import quat_from_euler, wrap_angle
from dataset_conversion.sources.synthetic import FPS, ROW_SPACING, view_renderer

# Bounds of the action space (m/s, m/s, rad/s): the field robot's 0.5-0.9 m/s with room to brake, reverse
# and turn; actions outside are clipped.
ACTION_LOW = np.array([-1.0, -0.5, -1.0], dtype=np.float32)
ACTION_HIGH = np.array([1.5, 0.5, 1.0], dtype=np.float32)
DOMAINS = ("field", "field_dusk", "offroad")


def planar_pose7(x: float, y: float, yaw: float) -> np.ndarray:
    """(x, y, yaw) -> (7,) `x y z qx qy qz qw` with z = 0."""
    return np.concatenate([[x, y, 0.0], quat_from_euler(np.float64(0.0), np.float64(0.0), np.float64(yaw))])


def integrate(pose: np.ndarray, action: np.ndarray, dt: float) -> np.ndarray:
    """(3,) planar pose (x, y, yaw) after holding (3,) `v_forward v_left yaw_rate` for dt seconds."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    vf, vl, w = action
    return np.array([x + (c * vf - s * vl) * dt, y + (s * vf + c * vl) * dt, wrap_angle(yaw + w * dt)])


def pose_errors(pose: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """Position error (m) and absolute heading error (rad) of a planar pose to the goal."""
    return float(np.hypot(*(goal[:2] - pose[:2]))), float(abs(wrap_angle(goal[2] - pose[2])))


class GoalReachEnv(gym.Env):
    """Reach a goal pose shown as an image (see the module docstring for the task and its conventions).

    Args:
        domain: "field", "field_dusk" or "offroad" scenes.
        image_size: Square frame size in px (the policy's image_size).
        fps: Control rate; dt = 1 / fps (the datasets' 10 Hz).
        goal_distance_m: (min, max) straight-line distance of the goal from the start.
        goal_bearing_rad: Largest angle between the start heading and the direction to the goal.
        goal_heading_change_rad: Largest heading difference between goal and start.
        success_position_m / success_heading_rad: Success thresholds (both must hold).
        render_mode: "rgb_array": render() returns [current | goal] side by side.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        domain: str = "field",
        image_size: int = 64,
        fps: int = FPS,
        goal_distance_m: tuple[float, float] = (1.5, 3.0),
        goal_bearing_rad: float = 0.3,
        goal_heading_change_rad: float = 0.4,
        success_position_m: float = 0.3,
        success_heading_rad: float = 0.15,
        render_mode: str | None = "rgb_array",
    ):
        if domain not in DOMAINS:
            raise ValueError(f"GoalReachEnv domain={domain!r}: choose one of {DOMAINS}.")
        self.domain, self.image_size, self.dt = domain, image_size, 1.0 / fps
        self.goal_distance_m = tuple(goal_distance_m)
        self.goal_bearing_rad, self.goal_heading_change_rad = goal_bearing_rad, goal_heading_change_rad
        self.success_position_m, self.success_heading_rad = success_position_m, success_heading_rad
        self.render_mode = render_mode
        image = spaces.Box(0, 255, (image_size, image_size, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({"rgb": image, "goal": image}),
            "agent_pos": spaces.Box(-np.inf, np.inf, (7,), dtype=np.float32),
        })
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        # LeRobot reads both from every sub-env (a missing one shuts an AsyncVectorEnv worker down).
        self.task = "goal_reach"
        self.task_description = f"reach the goal pose shown in the goal image ({domain})"
        self._render_view = None

    # ---------------------------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        start = np.array([rng.uniform(0, 3), round(rng.uniform(-3, 3) / ROW_SPACING) * ROW_SPACING + rng.normal(0, 0.03),
                          rng.uniform(-0.05, 0.05)])
        distance = rng.uniform(*self.goal_distance_m)
        bearing = start[2] + rng.uniform(-self.goal_bearing_rad, self.goal_bearing_rad)
        self.goal = np.array([start[0] + distance * np.cos(bearing), start[1] + distance * np.sin(bearing),
                              wrap_angle(start[2] + rng.uniform(-self.goal_heading_change_rad, self.goal_heading_change_rad))])
        self.start, self.pose = start, start.copy()
        path = np.linspace(start[:2], self.goal[:2], 8)
        self._render_view = view_renderer(self.domain, int(rng.integers(2**31)), self.image_size, clear_path_xy=path)
        self._goal_frame = self._render_view(planar_pose7(*self.goal))[0]
        return self._observation(), self._info()

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(3), ACTION_LOW, ACTION_HIGH)
        self.pose = integrate(self.pose, action, self.dt)
        info = self._info()
        return self._observation(), 0.0 if not info["is_success"] else 1.0, info["is_success"], False, info

    def render(self) -> np.ndarray:
        return np.concatenate([self._frame, self._goal_frame], axis=1)  # (S, 2S, 3): current | goal

    # ---------------------------------------------------------------------------------------------- helpers
    def _observation(self) -> dict:
        self._frame = self._render_view(planar_pose7(*self.pose))[0]
        dx, dy = self.pose[:2] - self.start[:2]
        c, s = np.cos(self.start[2]), np.sin(self.start[2])
        relative = planar_pose7(c * dx + s * dy, -s * dx + c * dy, wrap_angle(self.pose[2] - self.start[2]))
        return {"pixels": {"rgb": self._frame.copy(), "goal": self._goal_frame.copy()}, "agent_pos": relative.astype(np.float32)}

    def _info(self) -> dict:
        position_error, heading_error = pose_errors(self.pose, self.goal)
        success = position_error < self.success_position_m and heading_error < self.success_heading_rad
        return {"is_success": bool(success), "position_error_m": position_error, "heading_error_rad": heading_error,
                "pose": self.pose.copy(), "goal_pose": self.goal.copy()}
