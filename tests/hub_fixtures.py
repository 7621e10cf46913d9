"""Pytest fixtures that point the real `huggingface_hub` client (and LeRobot) at a local Hub server.

Use from a test module with `pytest_plugins = ["hub_fixtures"]`; request `local_hub`.

`huggingface_hub` and `lerobot` read HF_ENDPOINT, HF_HUB_OFFLINE and the cache folders from the environment
once, at import time (into module constants). The test session has usually imported both before this
fixture runs (and conftest sets HF_HUB_OFFLINE=1 for every other test), so the fixture sets the environment
variables (for subprocesses: `depth-wm`, `lerobot-train`) AND patches the import-time constants (for the
in-process client). Each test gets a fresh server storage and a fresh, empty HF_HOME / hub cache, so every
download really goes over HTTP.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest
from hub_server import LocalHubServer


@dataclass
class LocalHub:
    server: LocalHubServer
    endpoint: str
    hf_home: Path

    def fresh_cache(self, monkeypatch: pytest.MonkeyPatch, name: str) -> Path:
        """Switch to a new empty HF_HOME (a different machine pulling what was pushed)."""
        home = self.hf_home.parent / name
        use_hub_environment(monkeypatch, self.endpoint, home, offline=False)
        self.hf_home = home
        return home


def use_hub_environment(monkeypatch: pytest.MonkeyPatch, endpoint: str, hf_home: Path, offline: bool) -> None:
    """Point both the environment and the already-imported client constants at `endpoint` and `hf_home`."""
    from urllib.parse import urlsplit

    import huggingface_hub.constants as hf_constants
    import lerobot.datasets.dataset_metadata as lr_meta
    import lerobot.datasets.lerobot_dataset as lr_dataset
    import lerobot.utils.constants as lr_constants

    hf_home = Path(hf_home)
    hub_cache = hf_home / "hub"
    lerobot_home = hf_home / "lerobot"
    token_path = hf_home / "token"
    env = {
        "HF_ENDPOINT": endpoint,
        "HF_HUB_OFFLINE": "1" if offline else "0",
        "HF_HOME": str(hf_home),
        "HF_HUB_CACHE": str(hub_cache),
        "HF_LEROBOT_HOME": str(lerobot_home),
        "HF_TOKEN_PATH": str(token_path),
        "HF_HUB_DISABLE_TELEMETRY": "1",
        "NO_PROXY": "127.0.0.1,localhost",
    }
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    for key in ("HF_TOKEN", "HUGGING_FACE_HUB_TOKEN", "HUGGINGFACE_HUB_CACHE", "TRANSFORMERS_OFFLINE"):
        monkeypatch.delenv(key, raising=False)

    monkeypatch.setattr(hf_constants, "ENDPOINT", endpoint)
    monkeypatch.setattr(hf_constants, "HUGGINGFACE_CO_URL_TEMPLATE", endpoint + "/{repo_id}/resolve/{revision}/{filename}")
    monkeypatch.setattr(hf_constants, "HF_URL_HOSTS", hf_constants.HF_URL_HOSTS | {urlsplit(endpoint).hostname})
    monkeypatch.setattr(hf_constants, "HF_HUB_OFFLINE", offline)
    monkeypatch.setattr(hf_constants, "HF_HOME", str(hf_home))
    monkeypatch.setattr(hf_constants, "HF_HUB_CACHE", str(hub_cache))
    monkeypatch.setattr(hf_constants, "HF_TOKEN_PATH", str(token_path))
    monkeypatch.setattr(hf_constants, "HF_STORED_TOKENS_PATH", str(hf_home / "stored_tokens"))

    # Module-level HfApi objects (huggingface_hub.hf_api.api behind `upload_file`, `create_repo`, ...;
    # lerobot.datasets.utils.hub_api) captured the endpoint when they were created.
    import sys

    from huggingface_hub import HfApi

    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith(("huggingface_hub", "lerobot", "lerobot_depth_wm", "dataset_conversion")):
            continue
        for attr, value in list(vars(module).items()):
            if isinstance(value, HfApi):
                monkeypatch.setattr(value, "endpoint", endpoint)

    # LeRobot copies its cache folders into several modules at import time.
    for module in (lr_constants, lr_meta, lr_dataset):
        if hasattr(module, "HF_LEROBOT_HOME"):
            monkeypatch.setattr(module, "HF_LEROBOT_HOME", lerobot_home)
        if hasattr(module, "HF_LEROBOT_HUB_CACHE"):
            monkeypatch.setattr(module, "HF_LEROBOT_HUB_CACHE", lerobot_home / "hub")


class NonLocalRequestError(RuntimeError):
    """A Hub client call tried to leave 127.0.0.1 during a test."""


def _local_only_client_factory():
    """huggingface_hub's default client plus a hook that refuses any host but 127.0.0.1 (before DNS)."""
    from huggingface_hub.utils._http import default_client_factory

    def refuse_non_local(request):
        if request.url.host != "127.0.0.1":
            raise NonLocalRequestError(f"test tried to reach {request.url} (only 127.0.0.1 is allowed)")

    client = default_client_factory()
    client.event_hooks["request"] = [refuse_non_local, *client.event_hooks["request"]]
    return client


@pytest.fixture
def local_hub(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A running local Hub (fresh storage) with the client pointed at it and an empty cache (HF_HUB_OFFLINE=0).

    In this process every huggingface_hub request to another host than 127.0.0.1 raises NonLocalRequestError.
    """
    from huggingface_hub import set_client_factory
    from huggingface_hub.utils._http import default_client_factory

    set_client_factory(_local_only_client_factory)
    try:
        with LocalHubServer(tmp_path / "hub_storage") as server:
            hub = LocalHub(server=server, endpoint=server.endpoint, hf_home=tmp_path / "hf_home")
            use_hub_environment(monkeypatch, hub.endpoint, hub.hf_home, offline=False)
            assert os.environ["HF_ENDPOINT"].startswith("http://127.0.0.1:")
            yield hub
    finally:
        set_client_factory(default_client_factory)
