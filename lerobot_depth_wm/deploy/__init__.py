"""Deployment: the merged export (export), the deployed model steps (steps), and those steps as ONNX
(onnx_export), compiled for CPU latency (compiled_step) and as AOTInductor packages (aoti_export)."""

from lerobot_depth_wm.common.moved import package_getattr

__getattr__ = package_getattr(__name__)  # 0.1.0's `lerobot_depth_wm.deploy.compiled_frame_step` & co., with a warning
