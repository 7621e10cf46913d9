"""lerobot-depth-wm: depth-regularized JEPA world models (LeWM + depth teacher) as a LeRobot policy plugin.

Importing the package registers the `depth_lewm` policy type, its LR schedule and its processor step.
"""

from lerobot_depth_wm.configuration_depth_lewm import DepthLewmConfig
from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy
from lerobot_depth_wm.processor_depth_lewm import make_depth_lewm_pre_post_processors

__all__ = ["DepthLewmConfig", "DepthLewmPolicy", "make_depth_lewm_pre_post_processors"]
