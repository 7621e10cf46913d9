"""lerobot-depth-wm: depth-regularized JEPA world models (LeWM + depth teacher) as a LeRobot policy plugin.

Importing the package is cheap, so `depth-wm --help` answers at once. The `depth_lewm` policy type, its LR
schedule and its processor step register with LeRobot when LeRobot's plugin scan imports
`lerobot_policy_depth_wm`, when `register()` is called, or on first use of the names below
(`from lerobot_depth_wm import DepthLewmPolicy`).
"""

import importlib

from lerobot_depth_wm.common import moved
from lerobot_depth_wm.common.video_backend import quiet_torchcodec_probe

quiet_torchcodec_probe()  # before LeRobot's config defaults probe torchcodec (see common/video_backend.py)
moved.install()  # 0.1.0's module paths (lerobot_depth_wm.export, .hub, ...) keep working, with a warning

_EXPORTS = {  # public name -> the module that defines (and registers) it
    "DepthLewmConfig": "configuration_depth_lewm",
    "DepthLewmPolicy": "modeling_depth_lewm",
    "make_depth_lewm_pre_post_processors": "processor_depth_lewm",
}
__all__ = ["DepthLewmConfig", "DepthLewmPolicy", "make_depth_lewm_pre_post_processors", "register"]


def register() -> None:
    """Register `depth_lewm` (config type, LR schedule, processor step), the `depth_wm_goal` environment,
    and the checks and PyAV decoding of `--dataset.streaming=true` runs (train/streaming.py) with LeRobot;
    depth_lewm runs of lerobot-train also get their lock, complete checkpoints and resumes
    (train/checkpoints.py) and one-line data errors (train/data_guard.py). Idempotent."""
    for module in (*_EXPORTS.values(), "envs.config"):
        importlib.import_module(f"{__name__}.{module}")
    for module in ("streaming", "checkpoints", "data_guard"):
        importlib.import_module(f"{__name__}.train.{module}").install()


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    register()
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value
    return value
