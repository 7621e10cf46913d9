"""Training losses of depth-regularized LeWM: prediction MSE, SIGReg, depth alignment."""

from lerobot_depth_wm.losses.depth_alignment import depth_alignment_loss
from lerobot_depth_wm.losses.prediction import prediction_loss
from lerobot_depth_wm.losses.sigreg import SIGReg

__all__ = ["SIGReg", "depth_alignment_loss", "prediction_loss"]
