"""lerobot-depth-wm: depth-regularized JEPA world models (LeWM + depth teacher) as a LeRobot policy plugin.

Importing the package registers the `depth_lewm` policy type, its LR schedule and its processor step.
"""

from lerobot_depth_wm.video_backend import quiet_torchcodec_probe

quiet_torchcodec_probe()  # before LeRobot's config defaults probe torchcodec (see video_backend.py)

from lerobot_depth_wm.configuration_depth_lewm import DepthLewmConfig  # noqa: E402
from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy  # noqa: E402
from lerobot_depth_wm.processor_depth_lewm import make_depth_lewm_pre_post_processors  # noqa: E402

__all__ = ["DepthLewmConfig", "DepthLewmPolicy", "make_depth_lewm_pre_post_processors"]
