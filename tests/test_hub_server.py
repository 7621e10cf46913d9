"""The local Hub server speaks the protocol of the real `huggingface_hub` client (real HTTP on 127.0.0.1).

These tests drive the server only through the public client API, so a protocol mistake shows up as a
client exception or a wrong file, as it would against huggingface.co.
"""

from __future__ import annotations

import pytest
from huggingface_hub import HfApi, hf_hub_download, snapshot_download
from huggingface_hub.errors import (
    EntryNotFoundError,
    LocalEntryNotFoundError,
    RepositoryNotFoundError,
    RevisionNotFoundError,
)

pytest_plugins = ["hub_fixtures"]


def _write_folder(root, files: dict[str, bytes]):
    for rel, data in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return root


def test_upload_folder_then_download_on_fresh_cache(local_hub, tmp_path, monkeypatch):
    files = {
        "config.json": b'{"type": "demo"}',
        "weights/model.bin": bytes(range(256)) * 40,
        "weights/deep/notes.txt": b"nested",
    }
    api = HfApi()
    url = api.create_repo("alice/files", exist_ok=True)
    assert url.repo_id == "alice/files" and url.startswith(local_hub.endpoint)
    commit = api.upload_folder(repo_id="alice/files", folder_path=_write_folder(tmp_path / "src", files))
    assert commit.oid == local_hub.server.repo("alice/files").branches["main"]

    info = api.model_info("alice/files")
    assert info.sha == commit.oid
    assert {s.rfilename for s in info.siblings} == {".gitattributes", *files}

    local_hub.fresh_cache(monkeypatch, "machine_b")
    path = hf_hub_download("alice/files", "weights/model.bin")
    assert path.startswith(str(local_hub.hf_home)) and open(path, "rb").read() == files["weights/model.bin"]

    snapshot = snapshot_download("alice/files")
    for rel, data in files.items():
        assert (tmp_path / "machine_b" / "hub").exists()
        assert open(f"{snapshot}/{rel}", "rb").read() == data


def test_revisions_tags_and_branches(local_hub, tmp_path):
    api = HfApi()
    api.create_repo("alice/revs", repo_type="dataset")
    first = api.upload_file(path_or_fileobj=b"v1", path_in_repo="x.txt", repo_id="alice/revs", repo_type="dataset")
    api.create_tag("alice/revs", tag="v1.0", repo_type="dataset")
    api.create_branch("alice/revs", branch="dev", repo_type="dataset")
    api.upload_file(path_or_fileobj=b"v2", path_in_repo="x.txt", repo_id="alice/revs", repo_type="dataset")

    refs = api.list_repo_refs("alice/revs", repo_type="dataset")
    assert {b.name for b in refs.branches} == {"main", "dev"}
    assert [(t.name, t.target_commit) for t in refs.tags] == [("v1.0", first.oid)]

    read = lambda rev: open(hf_hub_download("alice/revs", "x.txt", repo_type="dataset", revision=rev), "rb").read()  # noqa: E731
    assert read("main") == b"v2"
    assert read("v1.0") == b"v1"
    assert read("dev") == b"v1"
    assert read(first.oid) == b"v1"
    assert api.dataset_info("alice/revs", revision="v1.0").sha == first.oid

    api.delete_tag("alice/revs", tag="v1.0", repo_type="dataset")
    with pytest.raises(RevisionNotFoundError):
        api.delete_tag("alice/revs", tag="v1.0", repo_type="dataset")
    api.delete_branch("alice/revs", branch="dev", repo_type="dataset")
    assert {b.name for b in api.list_repo_refs("alice/revs", repo_type="dataset").branches} == {"main"}


def test_missing_repo_file_and_revision_raise_the_client_errors(local_hub):
    api = HfApi()
    with pytest.raises(RepositoryNotFoundError):
        api.model_info("nobody/nothing")
    api.create_repo("alice/empty")
    with pytest.raises(EntryNotFoundError):
        hf_hub_download("alice/empty", "model.safetensors")
    with pytest.raises(RevisionNotFoundError):
        hf_hub_download("alice/empty", ".gitattributes", revision="no-such-branch")
    with pytest.raises(RepositoryNotFoundError):
        snapshot_download("nobody/nothing")


def test_unchanged_files_are_not_recommitted_and_deletes_apply(local_hub, tmp_path):
    api = HfApi()
    api.create_repo("alice/sync")
    folder = _write_folder(tmp_path / "src", {"a.txt": b"a", "b/c.txt": b"c"})
    first = api.upload_folder(repo_id="alice/sync", folder_path=folder)
    # Same content again: the client learns the remote blob ids from preupload and skips the commit.
    again = api.upload_folder(repo_id="alice/sync", folder_path=folder)
    assert again.oid == first.oid
    api.upload_folder(repo_id="alice/sync", folder_path=folder, delete_patterns=["b/*"], allow_patterns=["a.txt"])
    assert set(local_hub.server.files("alice/sync")) == {".gitattributes", "a.txt"}


def test_invalid_model_card_yaml_is_refused_before_upload(local_hub):
    api = HfApi()
    api.create_repo("alice/card")
    with pytest.raises(ValueError, match="Invalid metadata"):
        api.upload_file(path_or_fileobj=b"---\ntags: [unclosed\n---\n# card\n", path_in_repo="README.md", repo_id="alice/card")
    assert "README.md" not in local_hub.server.files("alice/card")


def test_offline_mode_fails_before_anything_is_sent(local_hub, monkeypatch):
    import huggingface_hub.constants as hf_constants
    from huggingface_hub.errors import OfflineModeIsEnabled

    monkeypatch.setattr(hf_constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(OfflineModeIsEnabled):
        HfApi().create_repo("alice/offline")
    with pytest.raises(LocalEntryNotFoundError):
        hf_hub_download("alice/offline", "config.json")
    assert ("POST", "/api/repos/create") not in local_hub.server.state.requests
