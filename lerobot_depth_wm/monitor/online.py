"""`SurpriseMonitor`: feed frames and executed actions one at a time, get the world model's surprise.

For a live robot (e.g. inside a ROS node): at every camera frame t call `step(frame, action)` with the raw
action executed since the previous frame (`v_forward v_left yaw_rate` in REP-103 units, as the converter
derives it from commands or odometry; None for the first frame and after a gap, which restarts the history). Every `frameskip` frames is a model step:
the frame is encoded and, once `history_size` latents are held, its surprise is

    surprise_t = mean_D (predict(z_{t-N..t-1}, a_{t-N..t-1})[-1] - enc(frame_t))^2

the squared error of `policy.surprise` (eval/surprise.py) computed incrementally: each frame is encoded
once. Actions are normalised with the checkpoint's saved preprocessor. Memory is constant: N latents and
N * frameskip actions.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import torch

from dataset_conversion.depth import crop_resize_rgb


class SurpriseMonitor:
    """Online surprise of a depth_lewm world model.

    Args:
        policy: a pretrained folder (or Hub repo id) of a depth_lewm policy, or an `EvalModel`.
        device: torch device (default: cuda when available).
    Example:
        monitor = SurpriseMonitor("outputs/demo/export/depth_reg")
        for frame, action in stream:            # frame (H, W, 3) uint8 RGB, action (3,) or None
            s = monitor.step(frame, action)      # None until the history is full
    """

    def __init__(self, policy, device: str | None = None):
        if isinstance(policy, (str, Path)):
            from lerobot_depth_wm.eval.data import load_policy, parse_source

            policy = load_policy(parse_source(f"model={policy}"), device)
        self.model = policy
        self.history_size = policy.history_size
        self.frameskip = policy.frameskip
        self.image_size = policy.image_size[0]
        self.reset()

    def reset(self) -> None:
        """Forget the history (call at a stream discontinuity: a new episode, a gap)."""
        self._latents: deque[torch.Tensor] = deque(maxlen=self.history_size)  # (D,) each, one per model step
        self._actions: deque[np.ndarray] = deque(maxlen=self.history_size * self.frameskip)  # (A,) raw
        self._frames_seen = 0

    @torch.inference_mode()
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
        z = self.model.encode(torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1)[None])[0]  # (D,)
        surprise = None
        n_actions = self.history_size * self.frameskip
        if len(self._latents) == self.history_size and len(self._actions) == n_actions:
            history = torch.stack(list(self._latents))[None]  # (1, N, D)
            actions = torch.from_numpy(self.model.normalize_actions(np.stack(self._actions)))[None]  # (1, N f, A)
            predicted = self.model.predict(history, actions)[0, -1]  # (D,) the prediction of this frame
            surprise = float((predicted - z).pow(2).mean())
        self._latents.append(z)
        return surprise
