"""Tiny datasets following the dataset contract, for the evaluation tests (no converter needed).

A robot drives over a textured ground plane; the camera sees a window of the texture that moves with the
robot's pose, so frames, actions and `delta_pose` are consistent with each other. Two `style`s give two
visually different domains (colour palette, texture scale) for the cross-domain metrics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

FPS = 10
RGB_KEY = "observation.images.rgb"
DEPTH_KEY = "observation.images.depth"


def contract_features(size: int, *, with_depth: bool = True, depth_dtype: str = "image") -> dict:
    """The feature schema of docs/architecture.md (dataset contract) at `size` x `size` pixels.

    Depth is LeRobot's native depth map, stored as lossless images (`depth_dtype="image"`) or video.
    """
    features = {
        RGB_KEY: {"dtype": "video", "shape": (size, size, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (7,), "names": ["x", "y", "z", "qx", "qy", "qz", "qw"]},
        "action": {"dtype": "float32", "shape": (3,), "names": ["v_forward", "v_left", "yaw_rate"]},
        "delta_pose": {"dtype": "float32", "shape": (6,), "names": ["dx", "dy", "dz", "droll", "dpitch", "dyaw"]},
    }
    if with_depth:
        features[DEPTH_KEY] = {
            "dtype": depth_dtype,
            "shape": (size, size, 1),
            "names": ["height", "width", "channels"],
            "info": {"is_depth_map": True},
        }
    return features


def _texture(rng: np.random.Generator, style: str, n: int = 256) -> np.ndarray:
    """A smooth periodic colour texture (n, n, 3) in [0, 1]."""
    freqs = rng.integers(1, 6 if style == "field" else 12, size=(6, 2))
    yy, xx = np.meshgrid(np.arange(n) / n, np.arange(n) / n, indexing="ij")
    base = np.zeros((n, n))
    for fy, fx in freqs:
        base += np.sin(2 * np.pi * (fy * yy + fx * xx) + rng.uniform(0, 2 * np.pi))
    base = (base - base.min()) / (base.max() - base.min())
    palette = np.array([[0.2, 0.5, 0.1], [0.8, 0.7, 0.3]]) if style == "field" else np.array([[0.4, 0.2, 0.5], [0.9, 0.6, 0.6]])
    return palette[0] * (1 - base[..., None]) + palette[1] * base[..., None]


def _render(texture: np.ndarray, x: float, y: float, yaw: float, size: int) -> np.ndarray:
    """The camera's view: a rotated window of the texture centred on the robot, uint8 (size, size, 3)."""
    n = texture.shape[0]
    scale = 40.0  # texture pixels per metre
    u = (np.arange(size) - size / 2) / size * 48.0  # texture pixels across the view
    gy, gx = np.meshgrid(u, u, indexing="ij")
    c, s = np.cos(yaw), np.sin(yaw)
    tx = (x * scale + c * (-gy) - s * gx).astype(np.int64) % n
    ty = (y * scale + s * (-gy) + c * gx).astype(np.int64) % n
    return (texture[ty, tx] * 255).astype(np.uint8)


def make_contract_dataset(
    root: Path,
    *,
    style: str = "field",
    n_episodes: int = 3,
    n_frames: int = 30,
    size: int = 32,
    seed: int = 0,
    repo_id: str | None = None,
) -> Path:
    """Write a finalised LeRobotDataset v3.0 at `root` (which must not exist) and return `root`."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    texture = _texture(rng, style)
    ds = LeRobotDataset.create(
        repo_id=repo_id or f"local/{style}",
        fps=FPS,
        features=contract_features(size),
        root=root,
        use_videos=True,
    )
    dt = 1.0 / FPS
    for _ in range(n_episodes):
        x = y = yaw = 0.0
        v0, phase = rng.uniform(0.5, 1.5), rng.uniform(0, 2 * np.pi)
        for t in range(n_frames):
            v = v0 + 0.3 * np.sin(0.15 * t + phase)
            w = 0.8 * np.sin(0.2 * t + phase + rng.uniform(0, 0.3))
            vl = 0.1 * rng.standard_normal()
            action = np.array([v, vl, w], dtype=np.float32)
            # body-frame motion t -> t+1 (constant velocities over dt)
            delta = np.array([v * dt, vl * dt, 0.0, 0.0, 0.0, w * dt], dtype=np.float32)
            half = yaw / 2
            state = np.array([x, y, 0.0, 0.0, 0.0, np.sin(half), np.cos(half)], dtype=np.float32)
            depth = np.full((size, size, 1), 1.0 + 0.01 * t, dtype=np.float32)
            ds.add_frame(
                {
                    RGB_KEY: _render(texture, x, y, yaw, size),
                    DEPTH_KEY: depth,
                    "observation.state": state,
                    "action": action,
                    "delta_pose": delta,
                    "task": "drive",
                }
            )
            x += np.cos(yaw) * delta[0] - np.sin(yaw) * delta[1]
            y += np.sin(yaw) * delta[0] + np.cos(yaw) * delta[1]
            yaw += delta[5]
        ds.save_episode()
    ds.finalize()
    return Path(root)


class LinearDynamicsModel:
    """A latent world model with known dynamics z_{t+1} = A z_t + B a_block (the `EvalModel` interface).

    Used to give the rollout and surprise metrics inputs whose answer is known: latents generated by the
    same dynamics are predicted exactly.
    """

    def __init__(self, dim: int = 8, action_dim: int = 3, history_size: int = 3, frameskip: int = 1, seed: int = 0):
        import torch

        g = torch.Generator().manual_seed(seed)
        q, _ = torch.linalg.qr(torch.randn(dim, dim, generator=g, dtype=torch.float64))
        self.A = 0.98 * q  # a slightly contracting rotation: stable over long rollouts
        self.B = 0.3 * torch.randn(dim, frameskip * action_dim, generator=g, dtype=torch.float64)
        self.history_size = history_size
        self.frameskip = frameskip
        self.action_dim = action_dim

    def _blocks(self, actions):
        b, t, a = actions.shape
        return actions.reshape(b, t // self.frameskip, self.frameskip * a).double()

    def step(self, z, block):
        return z @ self.A.T + block @ self.B.T

    def predict(self, latents, actions):
        blocks = self._blocks(actions)[:, : latents.shape[1]]
        return self.step(latents.double(), blocks).float()

    def rollout(self, latents, actions, horizon):
        import torch

        blocks = self._blocks(actions)
        n = latents.shape[1]
        z = latents.double()[:, -1]
        out = []
        for k in range(horizon):
            z = self.step(z, blocks[:, n - 1 + k])
            out.append(z)
        return torch.stack(out, dim=1).float()

    def generate(self, n_episodes: int, n_frames: int, seed: int = 0):
        """Latents (rows, D), actions (rows, A) and episode index (rows,) following these dynamics.

        With frameskip f, every f-th frame of an episode follows the dynamics from the previous model step
        (frames in between are filled the same way from their own predecessor f frames back).
        """
        import numpy as np
        import torch

        rng = np.random.default_rng(seed)
        dim = self.A.shape[0]
        lat, act, eps = [], [], []
        for ep in range(n_episodes):
            a = rng.standard_normal((n_frames, self.action_dim))
            z = np.zeros((n_frames, dim))
            z[: self.frameskip] = rng.standard_normal((self.frameskip, dim))
            for t in range(self.frameskip, n_frames):
                block = torch.as_tensor(a[t - self.frameskip : t].reshape(1, -1))
                z[t] = self.step(torch.as_tensor(z[t - self.frameskip][None]), block).numpy()[0]
            lat.append(z), act.append(a), eps.append(np.full(n_frames, ep))
        return (np.concatenate(lat).astype(np.float32), np.concatenate(act).astype(np.float32),
                np.concatenate(eps))


def save_untrained_policy(dataset_root: Path, out: Path, **overrides) -> Path:
    """A depth_lewm pretrained folder (config, weights, pre/post processors) built the way lerobot-train
    builds one, for `dataset_root`, without training. Returns `out`."""
    from conftest import TINY_MODEL
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_depth_wm import DepthLewmConfig

    meta = LeRobotDataset("local/x", root=dataset_root, video_backend="pyav").meta
    cfg = DepthLewmConfig(**{**TINY_MODEL, "device": "cpu", "push_to_hub": False, **overrides})
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return Path(out)


def save_random_dinov2(out: Path, image_size: int = 32) -> Path:
    """A small randomly initialised transformers Dinov2Model saved to `out` (the offline DINOv2 weights)."""
    from transformers import Dinov2Config, Dinov2Model

    cfg = Dinov2Config(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=64,
                       patch_size=8, image_size=image_size)
    Dinov2Model(cfg).save_pretrained(out)
    return Path(out)
