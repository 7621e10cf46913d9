"""`SurpriseMonitor`: feed frames and executed actions one at a time, get the world model's surprise.

For a live robot (e.g. inside a ROS node): at every camera frame t call `step(frame, action)` with the raw
action executed since the previous frame (`v_forward v_left yaw_rate` in REP-103 units, as the converter
derives it from commands or odometry; None for the first frame and after a gap, which restarts the history). Every `frameskip` frames is a model step:
the frame is encoded and, once `history_size` latents are held, its surprise is

    surprise_t = mean_D (predict(z_{t-N..t-1}, a_{t-N..t-1})[-1] - enc(frame_t))^2

the squared error of `policy.surprise` (eval/surprise.py) computed incrementally: each frame is encoded
once. Actions are normalised with the checkpoint's saved preprocessor. Memory is constant: N latents and
N * frameskip actions.

`compile=True` (CPU) runs each model step as one graph, `SurpriseStep` (encode the new frame, predict it from
the history), compiled by torch.compile with frozen weights as the deployed frame step is (deploy/compiled_step.py; bf16
where the CPU has AMX under precision "auto", checked against the float32 model at start-up, eager with a
warning where no C++ compiler exists). Compiling takes 1-2.5 minutes for the paper's 224-px model on 2 cores,
once per process; the step is then 1.4x faster there (benchmarks/RESULTS.md, "Online surprise monitor"). A
policy folder exported with `depth-wm export ... --aoti-monitor` holds that step compiled ahead of time for its
CPU (`surprise_step.pt2`, deploy/aoti_export.py): it is loaded in seconds instead.
"""

from __future__ import annotations

import warnings
from collections import deque
from pathlib import Path

import numpy as np
import torch

from dataset_conversion.depth import crop_resize_rgb
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.deploy.steps import SurpriseStep


def compiled_monitor_step(model, precision: str = "auto", max_autotune: bool = True):
    """The compiled SurpriseStep of an `EvalModel` on the CPU: its folder's AOTInductor package
    (surprise_step.pt2 from `export --aoti-monitor`) if one is there, built for this CPU and torch in the
    precision asked and within its tolerance of the float32 policy (aoti_export.try_package); otherwise
    compiled in this process, with a warning saying why the package was not used. A deploy.DeployedStep."""
    from lerobot_depth_wm.deploy.aoti_export import has_package, package_files, try_package
    from lerobot_depth_wm.deploy.compiled_step import compiled_frame_step

    policy, folder = model.policy.eval(), Path(model.path)
    if has_package(folder, SurpriseStep):
        loaded, problem = try_package(folder, policy, SurpriseStep, precision)
        if loaded is not None:
            return loaded
        warnings.warn(f"SurpriseMonitor: not using {folder / package_files(SurpriseStep)[0]}: {problem}. "
                      "Compiling the step in this process instead; `depth-wm export CHECKPOINT OUT --aoti-monitor` "
                      "on this machine avoids that.",
                      stacklevel=3)
    return compiled_frame_step(policy, precision, max_autotune=max_autotune, step=SurpriseStep)


class SurpriseMonitor:
    """Online surprise of a depth_lewm world model.

    Args:
        policy: a pretrained folder (or Hub repo id) of a depth_lewm policy, or an `EvalModel`.
        device: torch device (default: cuda when available).
        compile: run each model step as one compiled graph (CPU only; see the module docstring).
        precision: of the compiled step, "auto" (bf16 on CPUs with AMX, else fp32), "bf16" or "fp32".
        max_autotune: let inductor time its GEMM kernels while compiling (a faster step; False compiles 2-3x
            sooner).
    Example:
        monitor = SurpriseMonitor("outputs/demo/export/depth_reg")
        for frame, action in stream:            # frame (H, W, 3) uint8 RGB, action (3,) or None
            s = monitor.step(frame, action)      # None until the history is full
    """

    def __init__(self, policy, device: str | None = None, compile: bool = False, precision: str = "auto",
                 max_autotune: bool = True):
        if compile and device not in (None, "cpu"):
            raise ConfigError(f"compile=True compiles the monitor's step for the CPU; got device={device!r}. "
                              "Pass device='cpu', or leave compile off on a GPU.")
        if isinstance(policy, (str, Path)):
            from lerobot_depth_wm.eval.data import load_policy, parse_source

            policy = load_policy(parse_source(f"model={policy}"), "cpu" if compile else device)
        self.model = policy
        self.history_size = policy.history_size
        self.frameskip = policy.frameskip
        self.image_size = policy.image_size[0]
        self.compiled_step = None  # deploy.DeployedStep of SurpriseStep when compile=True
        if compile:
            self.compiled_step = compiled_monitor_step(policy, precision, max_autotune)
            # zero history and action blocks, for the steps before the history is full (made once)
            self._placeholders = tuple(t.zero_() for t in SurpriseStep.example_inputs(policy.policy.config, 1)[1:])
        self.reset()

    def reset(self) -> None:
        """Forget the history (call at a stream discontinuity: a new episode, a gap)."""
        self._latents: deque[torch.Tensor] = deque(maxlen=self.history_size)  # (D,) each, one per model step
        self._actions: deque[np.ndarray] = deque(maxlen=self.history_size * self.frameskip)  # (A,) raw
        self._frames_seen = 0

    def step(self, frame: np.ndarray, action: np.ndarray | None = None) -> float | None:
        """One camera frame (H, W, 3) uint8 RGB and the raw action executed since the previous frame.

        Returns the surprise of this frame, or None (not a model step, or fewer than history_size latents).
        """
        if action is None:  # the first frame, or after a discontinuity: the history restarts here
            self.reset()
        else:
            self._actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
        self._frames_seen += 1
        if (self._frames_seen - 1) % self.frameskip:
            return None
        if frame.shape[:2] != (self.image_size, self.image_size):
            frame = crop_resize_rgb(frame, self.image_size)  # the converter's centred crop + resize
        image = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1)[None]  # (1, 3, S, S) uint8
        full = len(self._latents) == self.history_size and len(self._actions) == self.history_size * self.frameskip
        if full:
            history = torch.stack(list(self._latents))[None]  # (1, N, D)
            actions = torch.from_numpy(self.model.normalize_actions(np.stack(self._actions)))[None]  # (1, N f, A)
        if self.compiled_step is not None:
            z, predicted = self._compiled(image, history if full else None, actions if full else None)
        else:
            with torch.inference_mode():
                z = self.model.encode(image)[0]  # (D,)
                predicted = self.model.predict(history, actions)[0, -1] if full else None  # (D,) this frame's prediction
        self._latents.append(z)
        return float((predicted - z).pow(2).mean()) if full else None

    def _compiled(self, image: torch.Tensor, history: torch.Tensor | None, actions: torch.Tensor | None):
        """(1, 3, S, S) uint8, (1, N, D), (1, N f, A) normalised -> z (D,), the prediction (D,) through the
        compiled step; until the history is full it runs on placeholders and only z is used.

        Runs outside inference mode (the step enters it): inputs made inside it are inference tensors, which
        fail the compiled graph's guards and would compile it a second time at the first frame."""
        if history is None:  # one graph for every step: the prediction is discarded
            history, blocks = self._placeholders
        else:
            blocks = self.model.policy.action_blocks(actions)  # (1, N, f A)
        z, predicted = self.compiled_step(image.float() / 255.0, history, blocks)
        return z[0], predicted[0]
