"""A small in-memory stand-in for the Hugging Face Hub, for tests.

Stdlib only (``http.server`` + ``threading``). It speaks enough of the Hub's HTTP API for the real,
unpatched ``huggingface_hub`` client (written against 2.x) to work when ``HF_ENDPOINT`` points at it:

* ``HfApi.create_repo`` / ``delete_repo`` / ``repo_info`` / ``model_info`` / ``repo_exists``
* ``HfApi.upload_folder`` / ``upload_file`` / ``create_commit`` / ``delete_file``: the preupload
  endpoint answers ``"regular"`` for every file, so contents travel base64-encoded inside the
  ndjson commit payload; no LFS and no Xet is ever involved.
* ``snapshot_download`` / ``hf_hub_download`` / ``list_repo_tree`` / ``list_repo_files`` /
  ``get_paths_info`` / ``list_repo_commits`` / ``list_repo_refs`` / ``create_branch`` / ``create_tag``

Every commit gets a fresh 40-hex sha; branch names (``main``) resolve to their latest commit, tags
and commit shas (full, or an unambiguous prefix of 7+ hex digits) to a fixed one, so revision
pinning behaves like on the Hub. Errors carry the ``X-Error-Code`` headers the client maps to
``RepositoryNotFoundError``, ``RevisionNotFoundError`` and ``RemoteEntryNotFoundError``.

Contents live in memory: ``{commit sha: {path: bytes}}`` per repo.

Usage::

    with HubServer() as hub:
        hub.configure_client(monkeypatch, home=tmp_path)   # env + huggingface_hub.constants
        sha = hub.add_files("org/repo", {"config.json": b"{}"})

In pytest, use the ``hub_server`` fixture from ``tests/conftest.py`` instead.
"""

from __future__ import annotations

import base64
import hashlib
import itertools
import json
import os
import re
import sys
import threading
from dataclasses import dataclass, field
from datetime import datetime, timezone
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, quote, unquote, urlsplit

__all__ = ["DEFAULT_USER", "HubServer", "git_blob_sha1"]

DEFAULT_USER = "dummy-user"
"""Namespace given to repos created without one (``create_repo("name")``), as the Hub would."""

_TYPE_PLURALS = {"models": "model", "datasets": "dataset", "spaces": "space", "kernels": "kernel"}
_URL_PREFIXES = {"dataset": "datasets/", "space": "spaces/", "kernel": "kernels/"}
_API_ACTIONS = {
    "revision", "tree", "paths-info", "preupload", "commit", "commits", "refs", "branch", "tag",
}
_SHA_RE = re.compile(r"[0-9a-f]{40}")
_SHORT_SHA_RE = re.compile(r"[0-9a-f]{7,40}")


def git_blob_sha1(data: bytes) -> str:
    """The git blob id of ``data``: what the Hub uses as ETag/oid of a regular (non-LFS) file."""
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


@dataclass
class _Commit:
    sha: str
    files: dict[str, bytes]
    parent: str | None
    title: str
    message: str
    date: str


@dataclass
class _Repo:
    repo_type: str
    repo_id: str
    created_at: str
    commits: dict[str, _Commit] = field(default_factory=dict)
    branches: dict[str, str] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)

    def resolve(self, revision: str) -> str | None:
        """Commit sha for a branch, tag, full sha or unambiguous sha prefix; None if unknown."""
        if revision in self.branches:
            return self.branches[revision]
        if revision in self.tags:
            return self.tags[revision]
        if revision in self.commits:
            return revision
        if _SHORT_SHA_RE.fullmatch(revision):
            matches = [sha for sha in self.commits if sha.startswith(revision)]
            if len(matches) == 1:
                return matches[0]
        return None


class _HubError(Exception):
    """Turned into an HTTP error response by the request handler."""

    def __init__(self, status: int, message: str, code: str | None = None, headers: dict[str, str] | None = None,
                 body: dict[str, Any] | None = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.code = code
        self.headers = headers or {}
        self.body = body or {}


class HubServer:
    """In-memory fake Hub listening on ``127.0.0.1`` (random free port), served from a daemon thread.

    Attributes:
        url: base URL, e.g. ``http://127.0.0.1:54321`` (what ``HF_ENDPOINT`` must be set to).
        endpoint: same as ``url``.
        requests: ``(method, path)`` of every request received, in order (path includes the query).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._lock = threading.RLock()
        self._repos: dict[tuple[str, str], _Repo] = {}
        self._counter = itertools.count(1)
        self.requests: list[tuple[str, str]] = []
        self._httpd = ThreadingHTTPServer((host, port), _Handler)
        self._httpd.daemon_threads = True
        self._httpd.hub = self  # type: ignore[attr-defined]
        self.url = f"http://{host}:{self._httpd.server_address[1]}"
        self.endpoint = self.url
        self._thread: threading.Thread | None = None
        self._monkeypatch: Any = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> HubServer:
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, name="fake-hub", daemon=True
            )
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and release the port. Idempotent; afterwards connections are refused."""
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self._httpd.server_close()
        _close_hf_session()

    def __enter__(self) -> HubServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ client configuration

    def configure_client(self, monkeypatch: Any, home: str | os.PathLike, token: str = "dummy") -> None:
        """Point ``huggingface_hub`` at this server, for the duration of a pytest ``monkeypatch``.

        Sets environment variables (for subprocesses and for a ``huggingface_hub`` not imported yet)
        *and* patches the values ``huggingface_hub`` already read from them at import time
        (``huggingface_hub.constants`` and module-level copies such as the ``HfApi`` instance behind
        ``huggingface_hub.create_repo``). Everything is undone by ``monkeypatch``'s teardown.
        """
        # Import first, so that monkeypatch records (and later restores) the pre-test values rather
        # than values computed from the environment we are about to set.
        import huggingface_hub  # noqa: F401
        import huggingface_hub.file_download  # noqa: F401
        import huggingface_hub.hf_api
        import huggingface_hub.utils._http as hf_http
        from huggingface_hub import constants

        self._monkeypatch = monkeypatch
        home = Path(home)
        hub_cache = home / "hub"
        env = {
            "HF_ENDPOINT": self.url,
            "HF_HOME": str(home),
            "HF_HUB_CACHE": str(hub_cache),
            "HF_ASSETS_CACHE": str(home / "assets"),
            "HF_XET_CACHE": str(home / "xet"),
            "HF_TOKEN_PATH": str(home / "token"),
            "HF_TOKEN": token,
            "HF_HUB_OFFLINE": "0",
            "HF_HUB_DISABLE_XET": "1",
            "HF_HUB_DISABLE_TELEMETRY": "1",
            "HF_HUB_DISABLE_UPDATE_CHECK": "1",
            "HF_HUB_DISABLE_IMPLICIT_TOKEN": "0",
        }
        for name, value in env.items():
            monkeypatch.setenv(name, value)
        for name in ("HUGGING_FACE_HUB_TOKEN", "HUGGINGFACE_HUB_CACHE", "HUGGINGFACE_ASSETS_CACHE",
                     "TRANSFORMERS_OFFLINE", "HUGGINGFACE_CO_STAGING", "HF_OIDC_RESOURCE", "HF_HUB_ENABLE_HF_TRANSFER"):
            monkeypatch.delenv(name, raising=False)
        no_proxy = ",".join(filter(None, [os.environ.get("NO_PROXY", ""), "127.0.0.1", "localhost"]))
        monkeypatch.setenv("NO_PROXY", no_proxy)
        monkeypatch.setenv("no_proxy", no_proxy)

        values = {
            "ENDPOINT": self.url,
            "HUGGINGFACE_CO_URL_TEMPLATE": self.url + "/{repo_id}/resolve/{revision}/{filename}",
            "HF_URL_HOSTS": frozenset(constants.HF_URL_HOSTS | {"127.0.0.1"}),
            "HF_HOME": str(home),
            "HF_HUB_CACHE": str(hub_cache),
            "HUGGINGFACE_HUB_CACHE": str(hub_cache),
            "default_cache_path": str(hub_cache),
            "HF_ASSETS_CACHE": str(home / "assets"),
            "HUGGINGFACE_ASSETS_CACHE": str(home / "assets"),
            "default_assets_cache_path": str(home / "assets"),
            "HF_XET_CACHE": str(home / "xet"),
            "HF_TOKEN_PATH": str(home / "token"),
            "HF_STORED_TOKENS_PATH": str(home / "stored_tokens"),
            "HF_HUB_OFFLINE": False,
            "HF_HUB_DISABLE_XET": True,
            "HF_HUB_DISABLE_TELEMETRY": True,
            "HF_HUB_DISABLE_UPDATE_CHECK": True,
            "HF_HUB_DISABLE_IMPLICIT_TOKEN": False,
            "_staging_mode": False,
        }
        old = {name: getattr(constants, name) for name in values if hasattr(constants, name)}
        for name in old:
            monkeypatch.setattr(constants, name, values[name])
        # Module-level copies taken at import time (`from ..constants import ENDPOINT, HF_HUB_CACHE`).
        for mod_name, module in list(sys.modules.items()):
            if module is None or module is constants or not mod_name.startswith("huggingface_hub"):
                continue
            namespace = getattr(module, "__dict__", {})
            for name, old_value in old.items():
                if name in namespace and type(namespace[name]) is type(old_value) and namespace[name] == old_value:
                    monkeypatch.setattr(module, name, values[name])
        # `huggingface_hub.create_repo`, `.upload_folder`, ... are bound methods of this instance,
        # whose endpoint was fixed when huggingface_hub.hf_api was imported.
        monkeypatch.setattr(huggingface_hub.hf_api.api, "endpoint", self.url)
        if hasattr(hf_http, "_HUB_ORIGINS"):
            origins = frozenset(hf_http._HUB_ORIGINS | {hf_http._url_origin(self.url)})
            monkeypatch.setattr(hf_http, "_HUB_ORIGINS", origins)
        # The shared httpx client may predate the proxy settings above; make the next call build a new one.
        _close_hf_session()

    def set_offline(self, offline: bool = True) -> None:
        """Toggle ``HF_HUB_OFFLINE`` for the client, env *and* ``huggingface_hub.constants``.

        Setting only the env var has no effect once ``huggingface_hub`` is imported. Needs
        :meth:`configure_client` to have been called (uses its monkeypatch).
        """
        if self._monkeypatch is None:
            raise RuntimeError("call configure_client(monkeypatch, ...) first")
        from huggingface_hub import constants

        self._monkeypatch.setenv("HF_HUB_OFFLINE", "1" if offline else "0")
        self._monkeypatch.setattr(constants, "HF_HUB_OFFLINE", offline)

    # ------------------------------------------------------------------ direct state access (test helpers)

    def create_repo(self, repo_id: str, repo_type: str = "model", exist_ok: bool = True) -> None:
        """Create an empty repo (one initial empty commit on ``main``) without going through HTTP."""
        with self._lock:
            if (repo_type, repo_id) in self._repos:
                if not exist_ok:
                    raise ValueError(f"repo {repo_type}:{repo_id} already exists")
                return
            self._new_repo(repo_type, repo_id)

    def add_files(self, repo_id: str, files: dict[str, bytes | str], *, repo_type: str = "model",
                  branch: str = "main", message: str = "Add files", delete: tuple[str, ...] | list[str] = ()) -> str:
        """Commit ``files`` (``{path: bytes}``; str is utf-8 encoded) on top of ``branch``; return the new sha.

        Creates the repo (and the branch) if needed. Paths in ``delete`` are removed in the same commit.
        """
        with self._lock:
            repo = self._repos.get((repo_type, repo_id)) or self._new_repo(repo_type, repo_id)
            base = repo.branches.get(branch) or repo.branches.get("main")
            tree = dict(repo.commits[base].files) if base else {}
            for path in delete:
                tree.pop(path, None)
            for path, data in files.items():
                tree[path.strip("/")] = data.encode() if isinstance(data, str) else bytes(data)
            return self._commit(repo, branch, tree, message)

    def set_ref(self, repo_id: str, name: str, revision: str, *, repo_type: str = "model", tag: bool = True) -> str:
        """Point a tag (or, with ``tag=False``, a branch) ``name`` at ``revision``; return the commit sha."""
        with self._lock:
            repo = self._get_repo(repo_type, repo_id)
            sha = self._resolve(repo, revision)
            (repo.tags if tag else repo.branches)[name] = sha
            return sha

    def head(self, repo_id: str, revision: str = "main", *, repo_type: str = "model") -> str:
        """Commit sha that ``revision`` currently resolves to."""
        with self._lock:
            repo = self._get_repo(repo_type, repo_id)
            return self._resolve(repo, revision)

    def files(self, repo_id: str, revision: str = "main", *, repo_type: str = "model") -> dict[str, bytes]:
        """Copy of the ``{path: bytes}`` contents of ``repo_id`` at ``revision``."""
        with self._lock:
            repo = self._get_repo(repo_type, repo_id)
            return dict(repo.commits[self._resolve(repo, revision)].files)

    def commits(self, repo_id: str, branch: str = "main", *, repo_type: str = "model") -> list[str]:
        """Commit shas reachable from ``branch``, oldest first."""
        with self._lock:
            repo = self._get_repo(repo_type, repo_id)
            return [c.sha for c in reversed(self._history(repo, self._resolve(repo, branch)))]

    def repo_ids(self, repo_type: str = "model") -> list[str]:
        with self._lock:
            return sorted(rid for (rtype, rid) in self._repos if rtype == repo_type)

    # ------------------------------------------------------------------ internals (call with lock held)

    def _new_repo(self, repo_type: str, repo_id: str) -> _Repo:
        repo = _Repo(repo_type=repo_type, repo_id=repo_id, created_at=_now())
        self._repos[(repo_type, repo_id)] = repo
        self._commit(repo, "main", {}, "initial commit")
        return repo

    def _commit(self, repo: _Repo, branch: str, tree: dict[str, bytes], message: str) -> str:
        parent = repo.branches.get(branch) or (repo.branches.get("main") if repo.branches else None)
        digest = hashlib.sha1()
        digest.update(f"{repo.repo_type}:{repo.repo_id}\n{parent}\n{next(self._counter)}\n{message}\n".encode())
        for path in sorted(tree):
            digest.update(f"{path}\0{git_blob_sha1(tree[path])}\n".encode())
        sha = digest.hexdigest()
        title, _, body = message.partition("\n")
        repo.commits[sha] = _Commit(sha=sha, files=tree, parent=parent, title=title, message=body.strip(), date=_now())
        repo.branches[branch] = sha
        return sha

    def _get_repo(self, repo_type: str, repo_id: str) -> _Repo:
        repo = self._repos.get((repo_type, repo_id))
        if repo is None:
            raise _HubError(404, "Repository not found", "RepoNotFound")
        return repo

    def _resolve(self, repo: _Repo, revision: str) -> str:
        sha = repo.resolve(revision)
        if sha is None:
            raise _HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        return sha

    def _history(self, repo: _Repo, sha: str | None) -> list[_Commit]:
        out = []
        while sha is not None:
            commit = repo.commits[sha]
            out.append(commit)
            sha = commit.parent
        return out

    def _repo_url(self, repo: _Repo) -> str:
        return f"{self.url}/{_URL_PREFIXES.get(repo.repo_type, '')}{repo.repo_id}"


def _close_hf_session() -> None:
    """Drop huggingface_hub's shared httpx client (keep-alive connections, proxy settings), if loaded."""
    hf_http = sys.modules.get("huggingface_hub.utils._http")
    if hf_http is not None:
        hf_http.close_session()


# ---------------------------------------------------------------------- HTTP layer


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_version = "FakeHub/1.0"
    timeout = 30  # idle keep-alive connections
    disable_nagle_algorithm = True  # headers and body are separate writes: avoid 40 ms delayed-ACK stalls

    @property
    def hub(self) -> HubServer:
        return self.server.hub  # type: ignore[attr-defined]

    def log_message(self, format: str, *args: Any) -> None:
        """Keep test output quiet."""

    # --- dispatch

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_PUT(self) -> None:
        self._dispatch("PUT")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

    def _dispatch(self, method: str) -> None:
        self.hub.requests.append((method, self.path))
        try:
            body = self._read_body()
            split = urlsplit(self.path)
            segments = [unquote(s) for s in split.path.split("/") if s != ""]
            query = parse_qs(split.query, keep_blank_values=True)
            with self.hub._lock:
                self._route(method, segments, query, body)
        except _HubError as err:
            self._send_error(err)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True
        except Exception as exc:  # pragma: no cover - a bug in the fake server: make it visible
            self._send_error(_HubError(500, f"fake hub internal error: {exc!r}"))

    def _read_body(self) -> bytes:
        if self.headers.get("Transfer-Encoding", "").lower() == "chunked":
            chunks = []
            while True:
                size = int(self.rfile.readline().split(b";")[0].strip() or b"0", 16)
                if size == 0:
                    while self.rfile.readline() not in (b"\r\n", b"\n", b""):
                        pass
                    break
                chunks.append(self.rfile.read(size))
                self.rfile.readline()
            return b"".join(chunks)
        length = int(self.headers.get("Content-Length") or 0)
        return self.rfile.read(length) if length else b""

    def _route(self, method: str, seg: list[str], query: dict[str, list[str]], body: bytes) -> None:
        hub = self.hub
        if seg[:1] == ["api"]:
            rest = seg[1:]
            if rest == ["repos", "create"] and method == "POST":
                return self._create_repo(_json(body))
            if rest == ["repos", "delete"] and method == "DELETE":
                return self._delete_repo(_json(body))
            if rest == ["validate-yaml"] and method == "POST":
                return self._send_json({"errors": [], "warnings": []})
            if rest[:1] == ["whoami-v2"]:
                return self._send_json({
                    "type": "user", "id": "0" * 24, "name": DEFAULT_USER, "fullname": "Dummy User",
                    "orgs": [], "auth": {"type": "access_token",
                                         "accessToken": {"displayName": "dummy", "role": "write"}},
                })
            if rest and rest[0] in _TYPE_PLURALS and len(rest) >= 2:
                return self._repo_api(method, _TYPE_PLURALS[rest[0]], rest[1:], query, body)
            raise _HubError(404, f"fake hub: no API route for {method} {self.path}")

        # File download: /[datasets/|spaces/]{repo_id}/resolve/{revision}/{path}
        repo_type = "model"
        if seg and seg[0] in _TYPE_PLURALS and seg[0] != "models":
            repo_type, seg = _TYPE_PLURALS[seg[0]], seg[1:]
        for n in (2, 1):
            if len(seg) > n + 2 and seg[n] == "resolve" and method in ("GET", "HEAD"):
                repo_id = "/".join(seg[:n])
                if n == 2 or (repo_type, repo_id) in hub._repos:
                    return self._resolve_file(method, repo_type, repo_id, seg[n + 1], "/".join(seg[n + 2:]))
        raise _HubError(404, f"fake hub: no route for {method} {self.path}")

    # --- repo management

    def _create_repo(self, payload: dict) -> None:
        hub = self.hub
        repo_type = payload.get("type") or "model"
        name = payload.get("name")
        if not name:
            raise _HubError(400, "missing repo name")
        repo_id = f"{payload.get('organization') or DEFAULT_USER}/{name}"
        if (repo_type, repo_id) in hub._repos:
            url = hub._repo_url(hub._repos[(repo_type, repo_id)])
            # the client reads "url" from this 409 body when create_repo(exist_ok=True)
            raise _HubError(409, f"You already created this {repo_type} repo", body={"url": url})
        repo = hub._new_repo(repo_type, repo_id)
        self._send_json({"url": hub._repo_url(repo), "name": repo_id, "id": repo_id})

    def _delete_repo(self, payload: dict) -> None:
        repo_type = payload.get("type") or "model"
        repo_id = "/".join(filter(None, [payload.get("organization"), payload.get("name")]))
        if repo_id and "/" not in repo_id:
            repo_id = f"{DEFAULT_USER}/{repo_id}"
        self.hub._get_repo(repo_type, repo_id)
        del self.hub._repos[(repo_type, repo_id)]
        self._send_json({})

    def _repo_api(self, method: str, repo_type: str, rest: list[str], query: dict, body: bytes) -> None:
        hub = self.hub
        # repo ids are "name" or "namespace/name": decide by the position of the action segment
        if len(rest) >= 2 and (rest[1] not in _API_ACTIONS or (repo_type, f"{rest[0]}/{rest[1]}") in hub._repos):
            repo_id, rest = f"{rest[0]}/{rest[1]}", rest[2:]
        else:
            repo_id, rest = rest[0], rest[1:]
        repo = hub._get_repo(repo_type, repo_id)
        action = rest[0] if rest else None
        revision = rest[1] if len(rest) > 1 else "main"
        subpath = "/".join(rest[2:])

        if action is None and method == "GET":
            return self._send_json(self._info(repo, "main"))
        if action == "revision" and method == "GET":
            return self._send_json(self._info(repo, revision))
        if action == "tree" and method == "GET":
            recursive = _truthy(query.get("recursive", ["false"])[0])
            return self._send_json(self._tree(repo, revision, subpath, recursive))
        if action == "paths-info" and method == "POST":
            return self._send_json(self._paths_info(repo, revision, body))
        if action == "preupload" and method == "POST":
            return self._preupload(repo, revision, _json(body))
        if action == "commit" and method == "POST":
            if _truthy(query.get("create_pr", ["0"])[0]):
                raise _HubError(400, "fake hub: create_pr is not supported")
            return self._commit(repo, revision, body)
        if action == "commits" and method == "GET":
            sha = hub._resolve(repo, revision)
            return self._send_json([
                {"id": c.sha, "title": c.title, "message": c.message, "date": c.date,
                 "authors": [{"user": DEFAULT_USER}]}
                for c in hub._history(repo, sha)
            ])
        if action == "refs" and method == "GET":
            def ref(kind: str, name: str, sha: str) -> dict:
                return {"name": name, "ref": f"refs/{kind}/{name}", "targetCommit": sha}
            return self._send_json({
                "branches": [ref("heads", n, s) for n, s in repo.branches.items()],
                "tags": [ref("tags", n, s) for n, s in repo.tags.items()],
                "converts": [], "pullRequests": [],
            })
        if action == "branch" and len(rest) == 2:
            name = rest[1]
            if method == "POST":
                if name in repo.branches:
                    raise _HubError(409, f"Branch {name} already exists")
                start = _json(body).get("startingPoint") or "main"
                repo.branches[name] = hub._resolve(repo, start)
                return self._send_json({})
            if method == "DELETE":
                if repo.branches.pop(name, None) is None:
                    raise _HubError(404, f"Invalid rev id: {name}", "RevisionNotFound")
                return self._send_json({})
        if action == "tag" and len(rest) == 2:
            if method == "POST":
                tag = _json(body).get("tag")
                if not tag:
                    raise _HubError(400, "missing tag name")
                if tag in repo.tags:
                    raise _HubError(409, f"Tag {tag} already exists")
                repo.tags[tag] = hub._resolve(repo, rest[1])
                return self._send_json({})
            if method == "DELETE":
                if repo.tags.pop(rest[1], None) is None:
                    raise _HubError(404, f"Invalid rev id: {rest[1]}", "RevisionNotFound")
                return self._send_json({})
        raise _HubError(404, f"fake hub: no API route for {method} {self.path}")

    def _info(self, repo: _Repo, revision: str) -> dict:
        hub = self.hub
        sha = hub._resolve(repo, revision)
        commit = repo.commits[sha]
        namespace = repo.repo_id.split("/")[0] if "/" in repo.repo_id else None
        info: dict[str, Any] = {
            "_id": hashlib.sha1(repo.repo_id.encode()).hexdigest()[:24],
            "id": repo.repo_id,
            "author": namespace,
            "sha": sha,
            "lastModified": commit.date,
            "createdAt": repo.created_at,
            "private": False,
            "disabled": False,
            "gated": False,
            "downloads": 0,
            "likes": 0,
            "tags": [],
            "siblings": [{"rfilename": p} for p in sorted(commit.files)],
            "usedStorage": sum(len(v) for v in commit.files.values()),
        }
        if repo.repo_type == "model":
            info["modelId"] = repo.repo_id
        return info

    @staticmethod
    def _file_entry(path: str, data: bytes) -> dict:
        return {"type": "file", "oid": git_blob_sha1(data), "size": len(data), "path": path}

    @staticmethod
    def _dir_entry(path: str, files: dict[str, bytes]) -> dict:
        inner = "".join(f"{p}\0{git_blob_sha1(d)}\n" for p, d in sorted(files.items()) if p.startswith(path + "/"))
        return {"type": "directory", "oid": hashlib.sha1(inner.encode()).hexdigest(), "size": 0, "path": path}

    def _tree(self, repo: _Repo, revision: str, subpath: str, recursive: bool) -> list[dict]:
        files = repo.commits[self.hub._resolve(repo, revision)].files
        prefix = subpath.strip("/") + "/" if subpath.strip("/") else ""
        dirs: set[str] = set()
        entries = []
        for path in sorted(files):
            if not path.startswith(prefix):
                continue
            rel_parts = path[len(prefix):].split("/")
            for i in range(1, len(rel_parts)):
                if recursive or i == 1:
                    dirs.add(prefix + "/".join(rel_parts[:i]))
            if recursive or len(rel_parts) == 1:
                entries.append(self._file_entry(path, files[path]))
        if prefix and not entries and not dirs:
            raise _HubError(404, f"Entry not found: {subpath}", "EntryNotFound")
        return [self._dir_entry(d, files) for d in sorted(dirs)] + entries

    def _paths_info(self, repo: _Repo, revision: str, body: bytes) -> list[dict]:
        files = repo.commits[self.hub._resolve(repo, revision)].files
        ctype = self.headers.get("Content-Type", "")
        if "json" in ctype:
            paths = _json(body).get("paths", [])
        else:
            paths = parse_qs(body.decode(), keep_blank_values=True).get("paths", [])
        out = []
        for path in paths:
            path = path.strip("/")
            if path in files:
                out.append(self._file_entry(path, files[path]))
            elif any(p.startswith(path + "/") for p in files):
                out.append(self._dir_entry(path, files))
        return out

    # --- uploads

    def _preupload(self, repo: _Repo, revision: str, payload: dict) -> None:
        sha = repo.resolve(revision)
        if sha is None and revision not in repo.branches:
            raise _HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")
        files = repo.commits[sha].files if sha else {}
        self._send_json({
            "files": [
                {
                    "path": f["path"],
                    "uploadMode": "regular",  # never "lfs": contents come inline in the commit payload
                    "shouldIgnore": False,
                    "oid": git_blob_sha1(files[f["path"]]) if f["path"] in files else None,
                }
                for f in payload.get("files", [])
            ],
            "commitOid": sha,
        })

    def _commit(self, repo: _Repo, branch: str, body: bytes) -> None:
        hub = self.hub
        if branch not in repo.branches:
            raise _HubError(404, f"Invalid rev id: {branch} (not a branch)", "RevisionNotFound")
        head = repo.branches[branch]
        tree = dict(repo.commits[head].files)
        header: dict = {}
        for line in body.splitlines():
            if not line.strip():
                continue
            item = json.loads(line)
            key, value = item.get("key"), item.get("value") or {}
            if key == "header":
                header = value
            elif key == "file":
                if value.get("encoding", "base64") != "base64":
                    raise _HubError(400, f"fake hub: unsupported encoding {value.get('encoding')!r}")
                tree[value["path"].strip("/")] = base64.b64decode(value["content"])
            elif key == "deletedFile":
                if tree.pop(value["path"].strip("/"), None) is None:
                    raise _HubError(404, f"Entry not found: {value['path']}", "EntryNotFound")
            elif key == "deletedFolder":
                prefix = value["path"].strip("/") + "/"
                doomed = [p for p in tree if p.startswith(prefix)]
                if not doomed:
                    raise _HubError(404, f"Entry not found: {value['path']}", "EntryNotFound")
                for p in doomed:
                    del tree[p]
            elif key == "lfsFile":
                raise _HubError(400, "fake hub: LFS files are not supported (preupload always answers 'regular')")
            else:
                raise _HubError(400, f"fake hub: unknown commit operation {key!r}")
        parent = header.get("parentCommit")
        if parent and not head.startswith(parent):
            raise _HubError(412, f"Parent commit {parent} is not the head of {branch} ({head})")
        message = header.get("summary") or "Commit"
        if header.get("description"):
            message += "\n\n" + header["description"]
        sha = hub._commit(repo, branch, tree, message)
        self._send_json({
            "success": True,
            "commitOid": sha,
            "commitUrl": f"{hub._repo_url(repo)}/commit/{sha}",
            "pullRequestUrl": None,
            "hookOutput": "",
        })

    # --- downloads

    def _resolve_file(self, method: str, repo_type: str, repo_id: str, revision: str, path: str) -> None:
        hub = self.hub
        repo = hub._get_repo(repo_type, repo_id)
        sha = hub._resolve(repo, revision)
        files = repo.commits[sha].files
        if path not in files:
            raise _HubError(404, f"Entry not found: {path}", "EntryNotFound", headers={"X-Repo-Commit": sha})
        data = files[path]
        headers = {
            "X-Repo-Commit": sha,
            "ETag": f'"{git_blob_sha1(data)}"',
            "Accept-Ranges": "bytes",
            "Content-Disposition": f"inline; filename*=UTF-8''{quote(path.rsplit('/', 1)[-1])}",
        }
        status, payload = 200, data
        match = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range", "").strip())
        if match and (match.group(1) or match.group(2)):
            if match.group(1):
                start = int(match.group(1))
                end = int(match.group(2)) if match.group(2) else len(data) - 1
            else:  # suffix range: last N bytes
                start, end = max(len(data) - int(match.group(2)), 0), len(data) - 1
            end = min(end, len(data) - 1)
            if start >= len(data) or start > end:
                raise _HubError(416, "Range not satisfiable", headers={"Content-Range": f"bytes */{len(data)}"})
            status, payload = 206, data[start:end + 1]
            headers["Content-Range"] = f"bytes {start}-{end}/{len(data)}"
        self._send(status, payload, "application/octet-stream", headers, head_only=(method == "HEAD"))

    # --- responses

    def _send(self, status: int, body: bytes, content_type: str, headers: dict[str, str] | None = None,
              head_only: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for name, value in (headers or {}).items():
            self.send_header(name, value)
        self.end_headers()
        if not head_only and body:
            self.wfile.write(body)

    def _send_json(self, obj: Any, status: int = 200) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json; charset=utf-8",
                   head_only=(self.command == "HEAD"))

    def _send_error(self, err: _HubError) -> None:
        headers = dict(err.headers)
        if err.code:
            headers["X-Error-Code"] = err.code
        headers["X-Error-Message"] = err.message.encode("ascii", "replace").decode()
        body = json.dumps({"error": err.message, **err.body}).encode()
        self._send(err.status, body, "application/json; charset=utf-8", headers, head_only=(self.command == "HEAD"))


def _json(body: bytes) -> dict:
    if not body:
        return {}
    try:
        value = json.loads(body)
    except ValueError as exc:
        raise _HubError(400, f"invalid JSON body: {exc}") from exc
    return value if isinstance(value, dict) else {}


def _truthy(value: str) -> bool:
    return value.strip().lower() in ("1", "true", "yes", "on")
