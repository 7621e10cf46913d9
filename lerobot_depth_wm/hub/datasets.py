"""`LeRobotDataset` pushes (`depth-wm convert ... --push-to-hub`): LeRobot's own push, with this project's
Hub errors and the dataset card check sent to the configured endpoint.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.hub.access import check_repo_id, fail_fast_if_offline, hub_errors

if TYPE_CHECKING:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset


@contextlib.contextmanager
def _card_validation_on_configured_endpoint() -> Iterator[None]:
    """huggingface_hub's `RepoCard.validate` posts to https://huggingface.co whatever HF_ENDPOINT says.

    LeRobotDataset.push_to_hub calls it, so pushing to a self-hosted Hub from a machine without internet
    fails after the data upload. Within this context the check goes to the configured endpoint instead.
    """
    from huggingface_hub import RepoCard, constants
    from huggingface_hub.utils import get_session, hf_raise_for_status

    if constants.ENDPOINT.rstrip("/") == "https://huggingface.co":
        yield
        return
    original = RepoCard.validate

    def validate(self, repo_type: str | None = None) -> None:
        body = {"repoType": repo_type or self.repo_type, "content": str(self)}
        response = get_session().post(f"{constants.ENDPOINT}/api/validate-yaml", json=body)
        if response.status_code == 400:
            raise ValueError(response.text)
        hf_raise_for_status(response)

    RepoCard.validate = validate
    try:
        yield
    finally:
        RepoCard.validate = original


def push_dataset(
    dataset: LeRobotDataset | str | Path,
    repo_id: str | None = None,
    *,
    private: bool = False,
    branch: str | None = None,
    tags: list[str] | None = None,
    push_videos: bool = True,
) -> str:
    """Push a LeRobotDataset (an open one, or a local dataset folder) with LeRobot's own `push_to_hub`.

    A folder needs `repo_id` (LeRobot does not store the repo id inside the dataset). Creates the dataset
    repo if missing, uploads data, videos and meta, writes the dataset card and tags the codebase version
    (v3.0) that `LeRobotDataset(repo_id)` resolves. Returns the dataset repo id.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if not isinstance(dataset, LeRobotDataset):
        if repo_id is None:
            raise ConfigError(f"Pushing dataset folder {dataset}: give the Hub repo id (OWNER/NAME) to push it to.")
        check_repo_id(repo_id)
        root = Path(dataset)
        if not (root / "meta" / "info.json").is_file():
            raise ConfigError(f"{root} is not a LeRobotDataset folder (no meta/info.json).")
        dataset = LeRobotDataset(repo_id, root=root)
    elif repo_id is not None and repo_id != dataset.repo_id:
        raise ConfigError(f"Dataset was opened as {dataset.repo_id!r} but repo_id={repo_id!r} was given.")
    repo_id = check_repo_id(dataset.repo_id)
    note = f"The local dataset in {dataset.root} is unchanged."
    fail_fast_if_offline(repo_id, note)
    with hub_errors("Uploading dataset to", repo_id, local_note=note), _card_validation_on_configured_endpoint():
        dataset.push_to_hub(
            branch=branch,
            tags=list(dict.fromkeys(["depth-wm", *(tags or [])])),
            private=private,
            push_videos=push_videos,
        )
    return repo_id
