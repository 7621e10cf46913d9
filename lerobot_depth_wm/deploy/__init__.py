"""Deployment: the merged export, ONNX, the compiled frame step and AOTInductor packages."""
