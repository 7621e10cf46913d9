"""A small Hugging Face Hub-protocol server on 127.0.0.1, for tests (the test machines have no internet).

It implements exactly the endpoints that the real `huggingface_hub` 1.x client calls for the operations this
project uses, with the same URL layout, JSON shapes and headers as huggingface.co:

    POST   /api/repos/create                           create_repo (409 when it exists -> exist_ok)
    POST   /api/repos/delete                           delete_repo
    POST   /api/validate-yaml                          README.md front matter check before a commit
    GET    /api/{type}s/{ns}/{name}[/revision/{rev}]   model_info / dataset_info / repo_info (with siblings)
    GET    /api/{type}s/{ns}/{name}/tree/{rev}[/{dir}] list_repo_tree (snapshot_download), recursive or not
    GET    /api/{type}s/{ns}/{name}/refs               list_repo_refs (LeRobotDataset version lookup)
    POST   /api/{type}s/{ns}/{name}/preupload/{rev}    upload modes: always "regular" (content inline)
    POST   /api/{type}s/{ns}/{name}/commit/{rev}       NDJSON commit: header, file (base64), deletedFile/Folder
    POST   /api/{type}s/{ns}/{name}/branch/{branch}    create_branch (409 when it exists)
    DELETE /api/{type}s/{ns}/{name}/branch/{branch}    delete_branch
    POST   /api/{type}s/{ns}/{name}/tag/{rev}          create_tag (409 when it exists)
    DELETE /api/{type}s/{ns}/{name}/tag/{tag}          delete_tag (404 RevisionNotFound when missing)
    HEAD   /[datasets/]{ns}/{name}/resolve/{rev}/{path}  file metadata: ETag, X-Repo-Commit, Content-Length
    GET    /[datasets/]{ns}/{name}/resolve/{rev}/{path}  file content (Range "bytes=N-" for resumed downloads,
                                                   "bytes=N-M" for streamed reads)

Errors carry the `X-Error-Code` header the client maps to its exception types (RepoNotFound,
RevisionNotFound, EntryNotFound). Storage: one content-addressed blob folder (git blob SHA-1, the id the
client compares to skip unchanged files) under a temporary directory; repositories, commits, branches and
tags live in memory. There is no authentication: every request is accepted (private repos are only
flagged as private).

Usage:
    with LocalHubServer(storage_dir) as hub:   # binds a free port on 127.0.0.1
        os.environ["HF_ENDPOINT"] = hub.endpoint
"""

from __future__ import annotations

import base64
import hashlib
import json
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

import yaml

# URL segment used by the API for each repo type, and the prefix of its web/resolve URLs.
API_TYPES = {"models": "model", "datasets": "dataset", "spaces": "space"}
WEB_PREFIX = {"model": "", "dataset": "datasets/", "space": "spaces/"}
GITATTRIBUTES = b"*.safetensors filter=lfs diff=lfs merge=lfs -text\n*.mp4 filter=lfs diff=lfs merge=lfs -text\n"


def git_blob_sha1(data: bytes) -> str:
    """The id git (and the Hub) gives a regular file: sha1 of `blob <size>\\0<content>`."""
    return hashlib.sha1(b"blob %d\x00" % len(data) + data).hexdigest()


class HubHTTPError(Exception):
    """An error answer: HTTP status, the client-facing `X-Error-Code`, and a message."""

    def __init__(self, status: int, message: str, error_code: str | None = None, extra: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.error_code, self.extra = status, message, error_code, extra or {}


@dataclass
class Commit:
    oid: str
    parent: str | None
    message: str
    date: str
    files: dict[str, str]  # path in repo -> blob sha1


@dataclass
class Repo:
    repo_type: str
    repo_id: str
    private: bool
    commits: dict[str, Commit] = field(default_factory=dict)
    branches: dict[str, str] = field(default_factory=dict)  # name -> commit oid
    tags: dict[str, str] = field(default_factory=dict)  # name -> commit oid

    def resolve(self, revision: str) -> Commit:
        """Branch, tag or full commit id -> commit (404 RevisionNotFound otherwise)."""
        oid = self.branches.get(revision) or self.tags.get(revision)
        if oid is None and revision in self.commits:
            oid = revision
        if oid is None:
            raise HubHTTPError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        return self.commits[oid]


class HubState:
    """Repositories and blobs. All mutations hold `lock` (the server answers requests on threads)."""

    def __init__(self, storage_dir: Path):
        self.blob_dir = Path(storage_dir) / "blobs"
        self.blob_dir.mkdir(parents=True, exist_ok=True)
        self.repos: dict[tuple[str, str], Repo] = {}
        self.lock = threading.RLock()
        self.requests: list[tuple[str, str]] = []  # (method, path) log, for tests that check what was called

    # -- blobs --------------------------------------------------------------------------------------------
    def put_blob(self, data: bytes) -> str:
        oid = git_blob_sha1(data)
        path = self.blob_dir / oid
        if not path.exists():
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(data)
            tmp.replace(path)
        return oid

    def blob_path(self, oid: str) -> Path:
        return self.blob_dir / oid

    # -- repos --------------------------------------------------------------------------------------------
    def get_repo(self, repo_type: str, repo_id: str) -> Repo:
        repo = self.repos.get((repo_type, repo_id))
        if repo is None:
            raise HubHTTPError(404, f"Repository not found: {repo_type} {repo_id}", "RepoNotFound")
        return repo

    def create_repo(self, repo_type: str, repo_id: str, private: bool) -> Repo:
        with self.lock:
            if (repo_type, repo_id) in self.repos:
                raise HubHTTPError(409, f"You already created this {repo_type} repo", None)
            repo = Repo(repo_type=repo_type, repo_id=repo_id, private=private)
            # Like the Hub: a new repo starts with one commit holding `.gitattributes`.
            self._commit(repo, "main", "initial commit", {".gitattributes": self.put_blob(GITATTRIBUTES)})
            self.repos[(repo_type, repo_id)] = repo
            return repo

    def _commit(self, repo: Repo, branch: str, message: str, files: dict[str, str], parent: str | None = None):
        date = datetime.now(UTC).isoformat().replace("+00:00", "Z")
        payload = json.dumps([repo.repo_id, parent, message, date, sorted(files.items()), time.monotonic_ns()])
        oid = hashlib.sha1(payload.encode()).hexdigest()
        repo.commits[oid] = Commit(oid=oid, parent=parent, message=message, date=date, files=dict(files))
        repo.branches[branch] = oid
        return repo.commits[oid]

    def commit(self, repo: Repo, branch: str, lines: list[dict]) -> Commit:
        """Apply one NDJSON commit payload (already parsed) on top of `branch`."""
        with self.lock:
            if not lines or lines[0].get("key") != "header":
                raise HubHTTPError(400, "The first NDJSON line of a commit must be its header")
            header = lines[0]["value"]
            if branch not in repo.branches:
                raise HubHTTPError(404, f"Branch {branch} does not exist", "RevisionNotFound")
            head = repo.commits[repo.branches[branch]]
            if header.get("parentCommit") not in (None, head.oid):
                raise HubHTTPError(412, f"Parent commit {header['parentCommit']} is not the head of {branch}")
            files = dict(head.files)
            for line in lines[1:]:
                key, value = line.get("key"), line.get("value", {})
                path = value.get("path", "")
                if key == "file":
                    if value.get("encoding") != "base64":
                        raise HubHTTPError(400, f"Unsupported encoding for {path}: {value.get('encoding')}")
                    files[path] = self.put_blob(base64.b64decode(value["content"]))
                elif key == "deletedFile":
                    if files.pop(path, None) is None:
                        raise HubHTTPError(404, f"A file with this name doesn't exist: {path}", "EntryNotFound")
                elif key == "deletedFolder":
                    prefix = path.rstrip("/") + "/"
                    files = {p: o for p, o in files.items() if not p.startswith(prefix)}
                elif key == "lfsFile":
                    raise HubHTTPError(400, f"This server only accepts regular uploads, got an LFS pointer for {path}")
                else:
                    raise HubHTTPError(400, f"Unsupported commit operation {key!r}")
            return self._commit(repo, branch, header.get("summary", ""), files, parent=head.oid)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    protocol_version = "HTTP/1.1"

    # -- plumbing -----------------------------------------------------------------------------------------
    def log_message(self, format, *args):  # noqa: A002 - signature of the base class
        pass  # keep pytest output clean; the request log is in HubState.requests

    def _body(self) -> bytes:
        return self._raw_body

    def _read_body(self) -> bytes:
        if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
            chunks = []
            while True:
                size = int(self.rfile.readline().strip(), 16)
                if size == 0:
                    self.rfile.readline()
                    return b"".join(chunks)
                chunks.append(self.rfile.read(size))
                self.rfile.readline()
        return self.rfile.read(int(self.headers.get("Content-Length") or 0))

    def _json_body(self) -> dict:
        body = self._body()
        return json.loads(body) if body else {}

    def _send(self, status: int, body: bytes = b"", headers: dict | None = None, head_only: bool = False):
        self.send_response(status)
        headers = {"Content-Type": "application/json", **(headers or {})}
        headers.setdefault("Content-Length", str(len(body)))
        for key, value in headers.items():
            self.send_header(key, value)
        self.end_headers()
        if not head_only and body:
            self.wfile.write(body)

    def _send_json(self, payload, status: int = 200):
        self._send(status, json.dumps(payload).encode())

    def _send_error(self, err: HubHTTPError, head_only: bool = False, headers: dict | None = None):
        headers = dict(headers or {})
        if err.error_code:
            headers["X-Error-Code"] = err.error_code
        headers["X-Error-Message"] = err.message
        body = json.dumps({"error": err.message, **err.extra}).encode()
        self._send(err.status, body, headers, head_only=head_only)

    def _dispatch(self, method: str):
        state = self.server.state
        url = urlsplit(self.path)
        segments = [unquote(s) for s in url.path.strip("/").split("/")] if url.path.strip("/") else []
        query = {k: v[-1] for k, v in parse_qs(url.query).items()}
        state.requests.append((method, url.path))
        # Read the whole body first, so that an early error answer leaves the kept-alive connection clean.
        self._raw_body = self._read_body() if method in ("POST", "DELETE") else b""
        extra_headers: dict = {}
        try:
            if segments[:1] == ["api"]:
                self._api(method, segments[1:], query)
            else:
                self._resolve(method, segments, extra_headers)
        except HubHTTPError as err:
            self._send_error(err, head_only=method == "HEAD", headers=extra_headers)
        except (ValueError, KeyError, json.JSONDecodeError) as err:
            self._send_error(HubHTTPError(400, f"Bad request: {err}"), head_only=method == "HEAD")

    def do_GET(self):
        self._dispatch("GET")

    def do_HEAD(self):
        self._dispatch("HEAD")

    def do_POST(self):
        self._dispatch("POST")

    def do_DELETE(self):
        self._dispatch("DELETE")

    # -- /api -------------------------------------------------------------------------------------------
    def _api(self, method: str, seg: list[str], query: dict):
        state = self.server.state
        if seg == ["repos", "create"] and method == "POST":
            body = self._json_body()
            repo_type = body.get("type") or "model"
            repo_id = self._repo_id_from_payload(body)
            private = body.get("visibility") == "private" or bool(body.get("private"))
            url = f"{self.server.endpoint}/{WEB_PREFIX[repo_type]}{repo_id}"
            try:
                state.create_repo(repo_type, repo_id, private)
            except HubHTTPError as err:
                err.extra = {"url": url}
                raise
            return self._send_json({"url": url, "name": repo_id, "id": repo_id})
        if seg == ["repos", "delete"] and method == "POST":
            body = self._json_body()
            repo_type = body.get("type") or "model"
            repo_id = self._repo_id_from_payload(body)
            with state.lock:
                state.get_repo(repo_type, repo_id)
                del state.repos[(repo_type, repo_id)]
            return self._send_json({})
        if seg == ["validate-yaml"] and method == "POST":
            return self._validate_yaml(self._json_body())
        if len(seg) < 3 or seg[0] not in API_TYPES:
            raise HubHTTPError(404, f"Unknown API route /api/{'/'.join(seg)}")
        repo_type, repo_id, rest = API_TYPES[seg[0]], f"{seg[1]}/{seg[2]}", seg[3:]
        repo = state.get_repo(repo_type, repo_id)

        if method == "GET" and not rest:
            return self._send_json(self._info(repo, repo.resolve("main")))
        if method == "GET" and rest[0] == "revision" and len(rest) == 2:
            return self._send_json(self._info(repo, repo.resolve(rest[1])))
        if method == "GET" and rest[0] == "tree" and len(rest) >= 2:
            recursive = query.get("recursive", "false").lower() in ("1", "true")
            return self._send_json(self._tree(repo.resolve(rest[1]), "/".join(rest[2:]), recursive))
        if method == "GET" and rest == ["refs"]:
            return self._send_json(self._refs(repo))
        if method == "POST" and rest[0] == "preupload" and len(rest) == 2:
            head = repo.resolve(rest[1])
            files = self._json_body()["files"]
            answer = [
                {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False, "oid": head.files.get(f["path"])}
                for f in files
            ]
            return self._send_json({"files": answer, "commitOid": head.oid})
        if method == "POST" and rest[0] == "commit" and len(rest) == 2:
            if query.get("create_pr"):
                raise HubHTTPError(400, "This server does not support pull requests (create_pr)")
            lines = [json.loads(line) for line in self._body().splitlines() if line.strip()]
            commit = state.commit(repo, rest[1], lines)
            url = f"{self.server.endpoint}/{WEB_PREFIX[repo_type]}{repo_id}/commit/{commit.oid}"
            return self._send_json({"commitUrl": url, "commitOid": commit.oid, "pullRequestUrl": None})
        if rest[0] == "branch" and len(rest) == 2:
            return self._branch(method, repo, rest[1])
        if rest[0] == "tag" and len(rest) == 2:
            return self._tag(method, repo, rest[1])
        raise HubHTTPError(404, f"Unknown API route /api/{'/'.join(seg)}")

    @staticmethod
    def _repo_id_from_payload(body: dict) -> str:
        name, organization = body.get("name"), body.get("organization")
        if not name:
            raise HubHTTPError(400, "Missing repo name")
        if organization is None:
            if "/" not in name:
                raise HubHTTPError(400, f"Repo id {name!r} needs a namespace (user/name): this server has no users")
            return name
        return f"{organization}/{name}"

    def _validate_yaml(self, body: dict):
        content = body.get("content", "")
        errors = []
        if content.startswith("---"):
            parts = content.split("---", 2)
            try:
                meta = yaml.safe_load(parts[1]) if len(parts) == 3 else None
                if meta is not None and not isinstance(meta, dict):
                    errors.append({"message": "YAML metadata must be a mapping"})
            except yaml.YAMLError as err:
                errors.append({"message": f"Invalid YAML: {err}"})
        status = 400 if errors else 200
        return self._send_json({"errors": errors, "warnings": []}, status=status)

    def _info(self, repo: Repo, commit: Commit) -> dict:
        state = self.server.state
        siblings = [
            {"rfilename": path, "size": state.blob_path(oid).stat().st_size, "blobId": oid}
            for path, oid in sorted(commit.files.items())
        ]
        return {
            "_id": repo.repo_id,
            "id": repo.repo_id,
            "author": repo.repo_id.split("/")[0],
            "sha": commit.oid,
            "lastModified": commit.date,
            "private": repo.private,
            "disabled": False,
            "gated": False,
            "downloads": 0,
            "likes": 0,
            "tags": sorted(repo.tags),
            "siblings": siblings,
        }

    def _tree(self, commit: Commit, directory: str, recursive: bool) -> list[dict]:
        state = self.server.state
        prefix = directory.strip("/") + "/" if directory.strip("/") else ""
        if prefix and not any(p.startswith(prefix) for p in commit.files):
            raise HubHTTPError(404, f"Folder {directory} not found", "EntryNotFound")
        entries, folders = [], set()
        for path, oid in sorted(commit.files.items()):
            if not path.startswith(prefix):
                continue
            parts = path[len(prefix) :].split("/")
            # every folder between the listed directory and the file (recursive) or just the first one
            for depth in range(1, len(parts) if recursive else min(2, len(parts))):
                folders.add(prefix + "/".join(parts[:depth]))
            if recursive or len(parts) == 1:
                entries.append({"type": "file", "oid": oid, "size": state.blob_path(oid).stat().st_size, "path": path})
        tree_oid = lambda p: hashlib.sha1(f"{commit.oid}:{p}".encode()).hexdigest()  # noqa: E731
        entries += [{"type": "directory", "oid": tree_oid(p), "size": 0, "path": p} for p in sorted(folders)]
        return entries

    @staticmethod
    def _refs(repo: Repo) -> dict:
        as_refs = lambda refs, kind: [  # noqa: E731
            {"name": name, "ref": f"refs/{kind}/{name}", "targetCommit": oid} for name, oid in sorted(refs.items())
        ]
        return {
            "branches": as_refs(repo.branches, "heads"),
            "tags": as_refs(repo.tags, "tags"),
            "converts": [],
            "pullRequests": [],
        }

    def _branch(self, method: str, repo: Repo, branch: str):
        with self.server.state.lock:
            if method == "POST":
                if branch in repo.branches:
                    raise HubHTTPError(409, f"Branch {branch} already exists")
                start = self._json_body().get("startingPoint") or "main"
                repo.branches[branch] = repo.resolve(start).oid
                return self._send_json({})
            if method == "DELETE":
                if branch == "main":
                    raise HubHTTPError(403, "The main branch cannot be deleted")
                if repo.branches.pop(branch, None) is None:
                    raise HubHTTPError(404, f"Branch {branch} not found", "RevisionNotFound")
                return self._send_json({})
        raise HubHTTPError(405, f"{method} not allowed on branches")

    def _tag(self, method: str, repo: Repo, name: str):
        with self.server.state.lock:
            if method == "POST":  # `name` is the revision to tag
                tag = self._json_body()["tag"]
                if tag in repo.tags:
                    raise HubHTTPError(409, f"Tag {tag} already exists")
                repo.tags[tag] = repo.resolve(name).oid
                return self._send_json({})
            if method == "DELETE":
                if repo.tags.pop(name, None) is None:
                    raise HubHTTPError(404, f"Tag {name} not found", "RevisionNotFound")
                return self._send_json({})
        raise HubHTTPError(405, f"{method} not allowed on tags")

    # -- /{repo}/resolve/{rev}/{path} -------------------------------------------------------------------
    def _resolve(self, method: str, seg: list[str], extra_headers: dict):
        if method not in ("GET", "HEAD"):
            raise HubHTTPError(405, f"{method} not allowed on {self.path}")
        repo_type = "model"
        if seg[:1] in (["datasets"], ["spaces"]):
            repo_type, seg = API_TYPES[seg[0]], seg[1:]
        if len(seg) < 5 or seg[2] != "resolve":
            raise HubHTTPError(404, f"Not found: {self.path}")
        repo = self.server.state.get_repo(repo_type, f"{seg[0]}/{seg[1]}")
        commit = repo.resolve(seg[3])
        extra_headers["X-Repo-Commit"] = commit.oid
        filename = "/".join(seg[4:])
        oid = commit.files.get(filename)
        if oid is None:
            raise HubHTTPError(404, f"Entry not found: {filename}", "EntryNotFound")
        data_path = self.server.state.blob_path(oid)
        size = data_path.stat().st_size
        start, stop, status = 0, size, 200  # stop: one past the last byte sent
        range_header = self.headers.get("Range", "")
        if range_header.startswith("bytes="):  # "N-" (resumed download) or "N-M" (reads)
            first, _, last = range_header[len("bytes=") :].partition("-")
            start, status = int(first), 206
            stop = min(size, int(last) + 1) if last else size
        headers = {
            "Content-Type": "application/octet-stream",
            "ETag": f'"{oid}"',
            "X-Repo-Commit": commit.oid,
            "Accept-Ranges": "bytes",
            "Content-Length": str(stop - start),
        }
        if status == 206:
            headers["Content-Range"] = f"bytes {start}-{stop - 1}/{size}"
        if method == "HEAD":
            return self._send(200, b"", headers, head_only=True)
        with data_path.open("rb") as f:
            f.seek(start)
            self._send(status, f.read(stop - start), headers)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, state: HubState):
        super().__init__(("127.0.0.1", 0), _Handler)
        self.state = state
        self.endpoint = f"http://127.0.0.1:{self.server_address[1]}"


class LocalHubServer:
    """Runs the Hub-protocol server on a free port of 127.0.0.1 in a background thread."""

    def __init__(self, storage_dir: str | Path):
        self.state = HubState(Path(storage_dir))
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def endpoint(self) -> str:
        assert self._server is not None, "server not started"
        return self._server.endpoint

    def start(self) -> LocalHubServer:
        self._server = _Server(self.state)
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, name="local-hub", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._thread.join(timeout=5)
            self._server = None

    def __enter__(self) -> LocalHubServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- inspection helpers for tests -----------------------------------------------------------------------
    def files(self, repo_id: str, repo_type: str = "model", revision: str = "main") -> dict[str, bytes]:
        """The content of every file of a repo at `revision` (read straight from storage, not over HTTP)."""
        with self.state.lock:
            commit = self.state.get_repo(repo_type, repo_id).resolve(revision)
            return {p: self.state.blob_path(o).read_bytes() for p, o in commit.files.items()}

    def repo(self, repo_id: str, repo_type: str = "model") -> Repo:
        return self.state.get_repo(repo_type, repo_id)
