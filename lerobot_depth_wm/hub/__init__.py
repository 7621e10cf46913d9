"""The Hugging Face Hub: repo ids and errors (access), dataset pushes (datasets), the files and card of a model
repo (model_repo, model_card, card_metrics), and `depth-wm push` / `pull` (push_pull)."""

from lerobot_depth_wm.common.moved import package_getattr

__getattr__ = package_getattr(__name__)  # 0.1.0's `lerobot_depth_wm.hub.push_pretrained` & co., with a warning
