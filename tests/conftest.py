"""Shared test setup: offline Hub guard and a factory for tiny LeRobotDataset v3 folders.

`make_dataset(...)` writes a real dataset with the project's dataset contract (docs/architecture.md):
rgb video, native depth map (mm), 7-d state, 3-d action, 6-d delta_pose. The scene is a smooth colour
pattern that shifts with the integrated motion, so frames depend on actions; depth is a ramp in [0.2, 3] m
with a few invalid (0) pixels.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing may reach the Hub unless a test says so

import numpy as np
import pytest

TESTS_DIR = Path(__file__).parent
REPO_ROOT = TESTS_DIR.parent
sys.path.insert(0, str(TESTS_DIR))  # helper modules (hub_fixtures, eval_fixtures, ...) import by name

from eval_fixtures import DEPTH_KEY, RGB_KEY, contract_features  # noqa: E402


def load_script(name: str):
    """scripts/<name>.py as a module, so a test runs its main() in this process (no second interpreter to start)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"{name}_script", REPO_ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session", autouse=True)
def temporary_files_stay_in_the_session_folder(tmp_path_factory):
    """The temp dir of the tests and of every subprocess they start is a folder of pytest's own (which it
    rotates), not /tmp: LeRobot leaves a config copy there per `PreTrainedConfig.from_pretrained` (in
    lerobot-train subprocesses; our own loader leaves none, tests/test_export.py) and torchrun a log folder
    per launch. Inductor's compile cache stays where it is by default (it is a cache)."""
    import tempfile

    from torch._inductor.runtime.cache_dir_utils import cache_dir

    patch = pytest.MonkeyPatch()
    patch.setenv("TORCHINDUCTOR_CACHE_DIR", os.environ.get("TORCHINDUCTOR_CACHE_DIR") or cache_dir())
    folder = str(tmp_path_factory.mktemp("tmp"))
    patch.setenv("TMPDIR", folder)
    patch.setattr(tempfile, "tempdir", folder)
    yield
    patch.undo()


@dataclass(frozen=True)
class TinyDataset:
    """Where `make_dataset` wrote a dataset, and its shape."""

    root: Path
    repo_id: str
    fps: int
    image_size: int
    n_episodes: int
    n_frames: int
    with_depth: bool

    def load(self, **kwargs):
        """Open it with LeRobotDataset (PyAV decoding; torchcodec needs system FFmpeg here)."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        return LeRobotDataset(self.repo_id, root=self.root, video_backend="pyav", **kwargs)


def write_tiny_dataset(
    root: Path,
    repo_id: str = "local/tiny",
    *,
    n_episodes: int = 2,
    n_frames: int = 16,
    image_size: int = 32,
    with_depth: bool = True,
    depth_dtype: str = "video",
    fps: int = 10,
    seed: int = 0,
) -> TinyDataset:
    """Write a LeRobotDataset v3 folder at `root` (which must not exist) and return its description."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    rng = np.random.default_rng(seed)
    S = image_size
    ds = LeRobotDataset.create(
        repo_id, fps=fps, features=contract_features(S, with_depth=with_depth, depth_dtype=depth_dtype), root=root, use_videos=True
    )
    yy, xx = np.meshgrid(np.linspace(0, 1, S), np.linspace(0, 1, S), indexing="ij")
    dt = 1.0 / fps
    for _ in range(n_episodes):
        x = y = yaw = 0.0
        phase = rng.uniform(0, 2 * np.pi, size=3)
        for i in range(n_frames):
            action = np.array(
                [0.5 + 0.3 * np.sin(0.3 * i + phase[0]), 0.1 * np.cos(0.2 * i + phase[1]), 0.2 * np.sin(0.25 * i + phase[2])],
                dtype=np.float32,
            )
            u, v = xx + x, yy + y
            rgb = np.stack(
                [0.5 + 0.5 * np.sin(6 * u + phase[0]), 0.5 + 0.5 * np.sin(5 * v + phase[1]), 0.5 + 0.5 * np.cos(4 * (u + v))],
                axis=-1,
            )
            frame = {
                RGB_KEY: (rgb * 255).astype(np.uint8),
                "observation.state": np.array([x, y, 0.0, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)], dtype=np.float32),
                "action": action,
                "delta_pose": np.array([action[0] * dt, action[1] * dt, 0.0, 0.0, 0.0, action[2] * dt], dtype=np.float32),
                "task": "drive",
            }
            if with_depth:
                depth_m = 0.2 + 2.8 * ((yy + 0.5 * np.sin(3 * u)) % 1.0)  # (S, S) metres
                depth_mm = (depth_m * 1000).astype(np.uint16)
                depth_mm[rng.random((S, S)) < 0.02] = 0  # invalid pixels
                frame[DEPTH_KEY] = depth_mm[..., None]
            ds.add_frame(frame)
            x += action[0] * dt * np.cos(yaw) - action[1] * dt * np.sin(yaw)
            y += action[0] * dt * np.sin(yaw) + action[1] * dt * np.cos(yaw)
            yaw += action[2] * dt
        ds.save_episode()
    ds.finalize()
    return TinyDataset(Path(root), repo_id, fps, S, n_episodes, n_frames, with_depth)


@pytest.fixture
def make_dataset(tmp_path_factory):
    """Factory: `make_dataset(n_episodes=2, n_frames=16, image_size=32, with_depth=True, depth_dtype="video",
    fps=10, seed=0, name="tiny")` -> TinyDataset (a fresh folder per call)."""
    counter = iter(range(10_000))

    def make(name: str = "tiny", **kwargs) -> TinyDataset:
        root = tmp_path_factory.mktemp("datasets") / f"{name}_{next(counter)}"
        return write_tiny_dataset(root, repo_id=f"local/{name}", **kwargs)

    return make


# Tiny model sizes for unit tests (seconds on 2 CPU cores); the shipped CPU config is configs/depth_lewm_cpu.json.
TINY_MODEL = dict(
    image_size=32,
    patch_size=8,
    encoder_depth=2,
    encoder_heads=2,
    encoder_mlp_dim=64,
    embed_dim=32,
    projector_hidden_dim=64,
    predictor_depth=2,
    predictor_heads=2,
    predictor_head_dim=16,
    predictor_mlp_dim=64,
    action_mlp_dim=32,
    sigreg_num_projections=64,
    replinear_rank=4,
    cem_samples=32,
    cem_elites=4,
    cem_iterations=3,
)


@dataclass
class PolicyKit:
    """A policy built the way lerobot-train builds it, with its processors and a clip dataset."""

    policy: object
    preprocessor: object
    postprocessor: object
    dataset: object  # LeRobotDataset with the policy's delta timestamps

    def batch(self, indices=(0, 1, 2, 3)) -> dict:
        """A preprocessed training batch of clips starting at `indices` (collated like the DataLoader)."""
        import torch

        items = [self.dataset[i] for i in indices]
        batch = torch.utils.data.default_collate(items)
        return self.preprocessor(batch)

    def frame_step_cases(self, merged) -> tuple[tuple, tuple]:
        """Real inputs of three frame steps (newest frame, past latents, action blocks) and the merged policy's
        float32 outputs for them (latent, prediction), from clips 0, 5 and 20: the deployed steps' reference."""
        import torch

        batch = self.batch([0, 5, 20])  # real clips: (3, 4, 3, 32, 32) frames
        frames, blocks = batch["observation.images.rgb"], merged.action_blocks(batch["action"])
        N = merged.config.history_size
        with torch.no_grad():
            z = merged.encode(frames[:, :N])
            prediction = merged.predict(z, blocks)[:, -1]
        assert prediction.abs().max() > 1e-2  # a real signal, not two zeros agreeing
        return (frames[:, N - 1], z[:, : N - 1], blocks), (z[:, -1], prediction)

    def save_trained_like(self, folder) -> object:
        """Save the policy as a training checkpoint would hold it: the zero-initialised RepLinear `branch_b`
        and AdaLN-zero modulation weights made non-zero (so merging and conditioning matter), BatchNorm
        statistics moved by one training forward, processors beside it. Returns the policy (train mode)."""
        import torch

        torch.manual_seed(0)
        with torch.no_grad():
            for name, p in self.policy.named_parameters():
                if name.endswith("branch_b") or "adaLN_modulation" in name:
                    p.normal_(std=0.05)
        self.policy.train()
        self.policy.forward(self.batch())
        for part in (self.policy, self.preprocessor, self.postprocessor):
            part.save_pretrained(folder)
        return self.policy


@pytest.fixture
def policy_kit():
    """Factory: `policy_kit(tiny_dataset, **config_overrides)` -> PolicyKit (TINY_MODEL sizes by default)."""

    def make(ds: TinyDataset, **overrides) -> PolicyKit:
        from lerobot.datasets.factory import resolve_delta_timestamps
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        from lerobot_depth_wm import DepthLewmConfig

        params = {**TINY_MODEL, "image_size": ds.image_size, "device": "cpu", "push_to_hub": False, **overrides}
        if not ds.with_depth and "depth_weight" not in overrides:
            params["depth_weight"] = 0.0
        cfg = DepthLewmConfig(**params)
        meta = ds.load().meta
        policy = make_policy(cfg, ds_meta=meta)
        pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        dataset = ds.load(delta_timestamps=resolve_delta_timestamps(cfg, meta))
        return PolicyKit(policy, pre, post, dataset)

    return make


@pytest.fixture(scope="session")
def tiny_rgbd(tmp_path_factory) -> TinyDataset:
    """Session-wide read-only dataset: 2 episodes x 16 frames, 32 px RGB + depth (do not write into it)."""
    return write_tiny_dataset(tmp_path_factory.mktemp("shared") / "rgbd", "local/rgbd")


@pytest.fixture(scope="session")
def tiny_rgb(tmp_path_factory) -> TinyDataset:
    """Session-wide read-only dataset without depth: 2 episodes x 16 frames, 32 px RGB."""
    return write_tiny_dataset(tmp_path_factory.mktemp("shared") / "rgb", "local/rgb", with_depth=False)
