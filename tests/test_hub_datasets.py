"""LeRobot's own dataset push and load against the local Hub: what `depth-wm convert --push-to-hub` and
`depth-wm eval --dataset NAME=REPO_ID` rely on."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest_plugins = ["hub_fixtures"]

H = W = 32
FPS = 10


def make_tiny_dataset(root, repo_id: str, n_episodes: int = 2, n_frames: int = 12):
    """A LeRobotDataset v3.0 with the project's feature layout (RGB video, native depth map, state, action)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.images.rgb": {"dtype": "video", "shape": (H, W, 3), "names": ["height", "width", "channels"]},
        "observation.images.depth": {
            "dtype": "image",
            "shape": (H, W, 1),
            "names": ["height", "width", "channels"],
            "info": {"is_depth_map": True},
        },
        "observation.state": {"dtype": "float32", "shape": (7,), "names": None},
        "action": {"dtype": "float32", "shape": (3,), "names": None},
    }
    dataset = LeRobotDataset.create(
        repo_id, fps=FPS, features=features, root=root, robot_type="rover", video_backend="pyav"
    )
    rng = np.random.default_rng(0)
    for _ in range(n_episodes):
        for t in range(n_frames):
            dataset.add_frame(
                {
                    "observation.images.rgb": np.full((H, W, 3), 10 * t, dtype=np.uint8),
                    "observation.images.depth": np.full((H, W, 1), 500 + 100 * t, dtype=np.uint16),
                    "observation.state": rng.standard_normal(7).astype(np.float32),
                    "action": rng.standard_normal(3).astype(np.float32),
                    "task": "drive",
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return dataset


def test_lerobot_dataset_push_then_load_by_repo_id_on_fresh_cache(local_hub, tmp_path, monkeypatch):
    from huggingface_hub import HfApi
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    from lerobot_depth_wm.hub.datasets import push_dataset

    local = make_tiny_dataset(tmp_path / "local_ds", "alice/tiny_rover")
    assert push_dataset(local, tags=["depth-wm-test"]) == "alice/tiny_rover"  # LeRobot's own push_to_hub inside

    refs = HfApi().list_repo_refs("alice/tiny_rover", repo_type="dataset")
    assert CODEBASE_VERSION in {t.name for t in refs.tags}  # LeRobot resolves the version from this tag
    remote_files = local_hub.server.files("alice/tiny_rover", repo_type="dataset")
    assert "meta/info.json" in remote_files and "README.md" in remote_files
    assert any(p.startswith("videos/") for p in remote_files) and any(p.startswith("data/") for p in remote_files)

    local_hub.fresh_cache(monkeypatch, "other_machine")
    pulled = LeRobotDataset("alice/tiny_rover", video_backend="pyav")  # no root: LeRobot's own Hub download into the fresh cache
    assert str(pulled.root).startswith(str(local_hub.hf_home))
    assert pulled.num_episodes == local.num_episodes and pulled.num_frames == local.num_frames
    assert pulled.meta.features["observation.images.depth"]["info"]["is_depth_map"] is True
    for index in (0, 5, 17):
        a, b = local[index], pulled[index]
        for key in ("observation.state", "action", "observation.images.depth", "observation.images.rgb"):
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=f"{key} differs at frame {index}")


def test_dataset_folder_push_and_lerobot_card_check_stays_on_the_endpoint(local_hub, tmp_path):
    """LeRobot's push validates the dataset card at https://huggingface.co whatever HF_ENDPOINT says (a
    huggingface_hub quirk); plain push_to_hub therefore leaves 127.0.0.1, push_dataset does not."""
    from hub_fixtures import NonLocalRequestError

    from lerobot_depth_wm.hub.datasets import push_dataset

    local = make_tiny_dataset(tmp_path / "ds", "alice/plain", n_episodes=1, n_frames=4)
    with pytest.raises(NonLocalRequestError, match="huggingface.co"):
        local.push_to_hub()

    push_dataset(tmp_path / "ds", "alice/from_folder", private=True)
    repo = local_hub.server.repo("alice/from_folder", repo_type="dataset")
    assert repo.private and "v3.0" in repo.tags
    assert "meta/info.json" in local_hub.server.files("alice/from_folder", repo_type="dataset")
