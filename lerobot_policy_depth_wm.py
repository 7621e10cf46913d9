"""Discovery shim: LeRobot imports a module named like each `lerobot_policy_*` distribution."""

import lerobot_depth_wm

lerobot_depth_wm.register()  # the `depth_lewm` policy type, its LR schedule and its processor step
