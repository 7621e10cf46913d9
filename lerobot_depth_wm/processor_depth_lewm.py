"""Pre/post processors of depth_lewm: LeRobot's standard steps plus depth map -> grayscale image.

Preprocessor: rename -> add batch dim -> device -> depth to grayscale -> normalise (state/action z-score;
VISUAL features untouched: ImageNet pixel normalisation happens inside the model).
Postprocessor: unnormalise actions -> cpu. Step names stay LeRobot's, so resume/fine-tune overrides
(`device_processor`, `normalizer_processor`, ...) find them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from lerobot_depth_wm.configuration_depth_lewm import DepthLewmConfig

MM_PER_M = 1000.0


def depth_to_grayscale(depth: Tensor, cutoff_m: float, unit: str = "mm", near_dark: bool = True) -> Tensor:
    """Metric depth (..., 1, H, W) -> grayscale image (..., 3, H, W) in [0, 1].

    Depth is converted to metres, clipped to [0, cutoff_m] and scaled to [0, 1]; invalid pixels (0, NaN,
    +/-inf, negative) count as far (1.0). With `near_dark` (the paper's polarity) near = 0 = black.
    """
    d = depth.float() / MM_PER_M if unit == "mm" else depth.float()
    invalid = ~torch.isfinite(d) | (d <= 0)
    g = (d / cutoff_m).clamp(0.0, 1.0).masked_fill(invalid, 1.0)
    if not near_dark:
        g = 1.0 - g
    return g.expand(*g.shape[:-3], 3, *g.shape[-2:]).contiguous()


@dataclass
@ProcessorStepRegistry.register(name="depth_lewm_depth_to_grayscale")
class DepthToGrayscaleProcessorStep(ObservationProcessorStep):
    """Replace the depth map under `depth_key` by its 3-channel grayscale rendering (see depth_to_grayscale).

    Attributes:
        depth_key: Observation key of the depth map, (..., 1, H, W).
        cutoff_m: Clip distance in metres (paper: 1 m).
        unit: "mm" or "m": the unit LeRobot hands the map in (`--dataset.depth_output_unit`).
        near_dark: Polarity: near = black (True, paper) or near = white.
    """

    depth_key: str = "observation.images.depth"
    cutoff_m: float = 1.0
    unit: str = "mm"
    near_dark: bool = True

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        depth = observation.get(self.depth_key)
        if isinstance(depth, Tensor) and depth.shape[-3] == 1:  # already converted maps (3 ch) pass through
            observation[self.depth_key] = depth_to_grayscale(depth, self.cutoff_m, self.unit, self.near_dark)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"depth_key": self.depth_key, "cutoff_m": self.cutoff_m, "unit": self.unit, "near_dark": self.near_dark}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = dict(features.get(PipelineFeatureType.OBSERVATION, {}))
        if self.depth_key in obs:
            ft = obs[self.depth_key]
            obs[self.depth_key] = PolicyFeature(type=ft.type, shape=(3, *ft.shape[1:]))
        return {**features, PipelineFeatureType.OBSERVATION: obs}


def make_depth_lewm_pre_post_processors(
    config: DepthLewmConfig,
    dataset_stats: dict[str, dict[str, Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's factory hook (`make_<type>_pre_post_processors`, found by naming convention)."""
    s = make_default_policy_processor_steps(config, dataset_stats)
    depth = DepthToGrayscaleProcessorStep(
        depth_key=config.depth_key,
        cutoff_m=config.depth_cutoff_m,
        unit=config.depth_unit,
        near_dark=config.depth_polarity == "near_dark",
    )
    return make_policy_processor_pipelines(
        input_steps=[s.rename_observations, s.add_batch_dim, s.to_device, depth, s.normalize],
        output_steps=[s.unnormalize, s.to_cpu],
    )
