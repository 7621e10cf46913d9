"""Discovery shim: LeRobot imports a module named like each `lerobot_policy_*` distribution."""

import lerobot_depth_wm
from lerobot_depth_wm.common.errors import show_uncaught_as_one_line

lerobot_depth_wm.register()  # the `depth_lewm` policy type, its LR schedule and its processor step
show_uncaught_as_one_line()  # the plugin's user errors under lerobot-train & co.: one `ERROR: ...` line
