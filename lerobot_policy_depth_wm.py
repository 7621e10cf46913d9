"""Discovery shim: LeRobot imports a module named like each `lerobot_policy_*` distribution."""

import lerobot_depth_wm  # noqa: F401  (registers the `depth_lewm` policy type)
