"""The Hub, as this project talks to it: repo id rules, errors that say what to do, one-commit uploads.

Network failures, offline mode and authorisation problems become `HubError`s naming the repo and the fix;
`local_note` says what happened locally (e.g. "Nothing was uploaded; ... is unchanged.").
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from lerobot_depth_wm.common.errors import ConfigError, HubError

# What a model repo may contain, for upload and for download (LeRobot's own push uses the same list plus
# *.yaml). Pickled weights are never fetched: unpickling runs arbitrary code.
ALLOWED_PATTERNS = ["*.safetensors", "*.json", "*.md"]
MAX_SHOWN_ID = 100  # longer repo ids are shortened in messages


def _endpoint() -> str:
    from huggingface_hub import constants

    return constants.ENDPOINT


def check_repo_id(repo_id: str) -> str:
    """`OWNER/NAME` with the Hub's character rules, or a ConfigError naming the problem."""
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    shown = repr(repo_id) if len(repo_id) <= MAX_SHOWN_ID else f"'{repo_id[:40]}...' ({len(repo_id)} characters)"
    try:
        validate_repo_id(repo_id)
    except HFValidationError as err:
        reason = str(err).replace(f": '{repo_id}'", "").replace(f"'{repo_id}'", "it")  # the id once is enough
        raise ConfigError(f"Invalid Hub repo id {shown}: {reason}") from None
    if repo_id.count("/") != 1:
        raise ConfigError(f"Hub repo id {shown} must be OWNER/NAME (your user or organisation, then a name).")
    return repo_id


@contextlib.contextmanager
def hub_errors(action: str, repo_id: str, *, local_note: str = "") -> Iterator[None]:
    """Turn huggingface_hub / network exceptions into a HubError that says what failed and what to do."""
    import httpx
    from huggingface_hub.errors import (
        EntryNotFoundError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        OfflineModeIsEnabled,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    where = f"{action} {repo_id!r} on {_endpoint()}"
    note = f" {local_note}" if local_note else ""
    try:
        yield
    except OfflineModeIsEnabled as err:
        raise HubError(
            f"{where}: offline mode is on (HF_HUB_OFFLINE=1). Set HF_HUB_OFFLINE=0 (or unset it) and retry.{note}"
        ) from err
    except (httpx.ConnectError, httpx.TimeoutException, httpx.NetworkError) as err:
        raise HubError(
            f"{where}: cannot reach the Hub ({err}). Check your network connection and HF_ENDPOINT, then retry.{note}"
        ) from err
    except RevisionNotFoundError as err:
        raise HubError(f"{where}: revision not found. List branches and tags with `hf repos branch list`.{note}") from err
    except RepositoryNotFoundError as err:
        raise HubError(
            f"{where}: repository not found (or private and you are not logged in). Check the id, or run "
            f"`hf auth login` with a token that can read it.{note}"
        ) from err
    except EntryNotFoundError as err:
        raise HubError(f"{where}: a file is missing in the repository ({err}).{note}") from err
    except LocalEntryNotFoundError as err:
        raise HubError(f"{where}: not in the local cache and the Hub cannot be reached ({err}).{note}") from err
    except HfHubHTTPError as err:
        status = err.response.status_code if err.response is not None else None
        if status in (401, 403):
            raise HubError(
                f"{where}: not authorised (HTTP {status}). Run `hf auth login` with a write token for this "
                f"namespace.{note}"
            ) from err
        raise HubError(f"{where}: the Hub answered HTTP {status}: {err}.{note}") from err


def fail_fast_if_offline(repo_id: str, note: str) -> None:
    """Offline mode is known before any work: say so instead of failing after staging."""
    from huggingface_hub import constants

    if constants.is_offline_mode():
        raise HubError(
            f"Uploading to {repo_id!r}: offline mode is on (HF_HUB_OFFLINE=1). Set HF_HUB_OFFLINE=0 (or unset it) "
            f"and retry. {note}".rstrip()
        )


def upload_folder(folder: Path, repo_id: str, *, private: bool | None, revision: str | None, message: str, note: str):
    """Create the repo (and branch) if needed and upload `folder` as one commit. Returns the CommitInfo."""
    from huggingface_hub import HfApi

    api = HfApi()
    with hub_errors("Uploading to", repo_id, local_note=note):
        api.create_repo(repo_id=repo_id, private=private, exist_ok=True)
        if revision and revision != "main":
            api.create_branch(repo_id=repo_id, branch=revision, exist_ok=True)
        return api.upload_folder(
            repo_id=repo_id,
            repo_type="model",
            folder_path=folder,
            revision=revision,
            commit_message=message,
            allow_patterns=ALLOWED_PATTERNS,
        )


def _fail_fast_if_offline(repo_id: str, note: str) -> None:
    from huggingface_hub import constants

    if constants.is_offline_mode():
        raise HubError(
            f"Uploading to {repo_id!r}: offline mode is on (HF_HUB_OFFLINE=1). Set HF_HUB_OFFLINE=0 (or unset it) "
            f"and retry.{note}"
        )
