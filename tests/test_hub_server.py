"""The fake Hub in tests/hub_server.py works with the real, unpatched huggingface_hub client."""

import json
import os
import subprocess
import sys
from pathlib import Path

import huggingface_hub
import pytest
from hub_server import HubServer
from huggingface_hub import HfApi, constants, hf_hub_download, snapshot_download
from huggingface_hub.errors import (
    EntryNotFoundError,
    LocalEntryNotFoundError,
    RemoteEntryNotFoundError,
    RepositoryNotFoundError,
    RevisionNotFoundError,
)

REPO = "acme/policy"
CONFIG = {"d_model": 64, "n_layers": 2}
WEIGHTS = bytes(range(256)) * 17 + b"\x00\xff"  # binary, not valid utf-8


def _snapshot_files(folder: str) -> dict[str, bytes]:
    root = Path(folder)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _upload(tmp_path: Path, files: dict[str, bytes], message: str) -> str:
    folder = tmp_path / message.replace(" ", "_")
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    info = HfApi().upload_folder(repo_id=REPO, folder_path=folder, commit_message=message)
    return info.oid


def test_fixture_points_client_at_server(hub_server):
    assert hub_server.url == hub_server.endpoint
    assert hub_server.url.startswith("http://127.0.0.1:")
    assert os.environ["HF_ENDPOINT"] == hub_server.url
    assert constants.ENDPOINT == hub_server.url
    assert os.environ["HF_TOKEN"] == "dummy"
    assert constants.HF_HUB_OFFLINE is False
    assert constants.HF_HUB_DISABLE_XET is True
    assert Path(constants.HF_HUB_CACHE).parent == Path(os.environ["HF_HOME"])
    assert HfApi().endpoint == hub_server.url


def test_upload_then_download_roundtrip(hub_server, tmp_path):
    api = HfApi()
    url = api.create_repo(REPO, exist_ok=True, token="dummy")
    assert url.repo_id == REPO
    api.create_repo(REPO, exist_ok=True, token="dummy")  # 409 swallowed
    files = {"config.json": json.dumps(CONFIG).encode(), "weights/model.bin": WEIGHTS}
    sha = _upload(tmp_path, files, "first upload")
    assert len(sha) == 40 and hub_server.head(REPO) == sha
    assert hub_server.files(REPO) == files

    folder = snapshot_download(REPO)
    assert Path(folder).name == sha
    assert Path(folder).is_relative_to(constants.HF_HUB_CACHE)
    assert _snapshot_files(folder) == files
    assert json.loads((Path(folder) / "config.json").read_text()) == CONFIG

    path = hf_hub_download(REPO, "weights/model.bin", cache_dir=tmp_path / "cache2")
    assert Path(path).read_bytes() == WEIGHTS
    assert api.list_repo_files(REPO) == ["config.json", "weights/model.bin"]
    assert api.model_info(REPO).sha == sha


def test_revision_pinning(hub_server, tmp_path):
    HfApi().create_repo(REPO, exist_ok=True)
    first = _upload(tmp_path, {"config.json": b'{"v": 1}', "weights.bin": WEIGHTS}, "v1")
    second = _upload(tmp_path, {"config.json": b'{"v": 2}'}, "v2")
    assert first != second and hub_server.commits(REPO)[-2:] == [first, second]

    cache = tmp_path / "cache"
    old = snapshot_download(REPO, revision=first, cache_dir=cache)
    new = snapshot_download(REPO, cache_dir=cache)
    main = snapshot_download(REPO, revision="main", cache_dir=cache)
    short = snapshot_download(REPO, revision=first[:7], cache_dir=tmp_path / "cache_short")
    assert Path(old).name == first and Path(new).name == second and main == new
    assert Path(short).name == first
    assert _snapshot_files(old) == {"config.json": b'{"v": 1}', "weights.bin": WEIGHTS}
    assert _snapshot_files(new) == {"config.json": b'{"v": 2}', "weights.bin": WEIGHTS}
    pinned = hf_hub_download(REPO, "config.json", revision=first, cache_dir=tmp_path / "c3")
    assert Path(pinned).read_bytes() == b'{"v": 1}'

    hub_server.set_ref(REPO, "v1.0", first)
    tagged = snapshot_download(REPO, revision="v1.0", cache_dir=cache)
    assert Path(tagged).name == first


def test_errors_are_huggingface_hub_exceptions(hub_server, tmp_path):
    sha = hub_server.add_files(REPO, {"config.json": b"{}"})
    cache = tmp_path / "cache"
    with pytest.raises(RepositoryNotFoundError):
        snapshot_download("acme/missing", cache_dir=cache)
    with pytest.raises(RepositoryNotFoundError):
        hf_hub_download("acme/missing", "config.json", cache_dir=cache)
    with pytest.raises(RepositoryNotFoundError):
        HfApi().upload_folder(repo_id="acme/missing", folder_path=tmp_path, commit_message="x")
    with pytest.raises(RevisionNotFoundError):
        snapshot_download(REPO, revision="no-such-branch", cache_dir=cache)
    with pytest.raises(RevisionNotFoundError):
        snapshot_download(REPO, revision="f" * 40, cache_dir=cache)
    with pytest.raises(RevisionNotFoundError):
        hf_hub_download(REPO, "config.json", revision="no-such-branch", cache_dir=cache)
    with pytest.raises(RemoteEntryNotFoundError) as info:
        hf_hub_download(REPO, "missing.json", cache_dir=cache)
    assert isinstance(info.value, EntryNotFoundError)
    assert info.value.response.headers["X-Repo-Commit"] == sha


def test_local_files_only_reuses_cache(hub_server, tmp_path):
    sha = hub_server.add_files(REPO, {"config.json": b'{"a": 1}', "w.bin": WEIGHTS})
    cache = tmp_path / "cache"
    online = snapshot_download(REPO, cache_dir=cache)
    hub_server.requests.clear()

    offline = snapshot_download(REPO, cache_dir=cache, local_files_only=True)
    pinned = snapshot_download(REPO, revision=sha, cache_dir=cache, local_files_only=True)
    assert offline == online == pinned
    assert _snapshot_files(offline) == {"config.json": b'{"a": 1}', "w.bin": WEIGHTS}
    assert hub_server.requests == []  # served from cache without any network call

    hub_server.set_offline()  # HF_HUB_OFFLINE=1 (env + constants)
    assert snapshot_download(REPO, cache_dir=cache) == online
    assert hub_server.requests == []
    with pytest.raises(LocalEntryNotFoundError):
        snapshot_download(REPO, cache_dir=tmp_path / "empty", local_files_only=True)


def test_hub_going_away_falls_back_to_cache(hub_server, tmp_path):
    hub_server.add_files(REPO, {"config.json": b"{}"})
    cache = tmp_path / "cache"
    online = snapshot_download(REPO, cache_dir=cache)
    hub_server.close()
    assert snapshot_download(REPO, cache_dir=cache) == online


def test_module_level_helpers_and_commit_api(hub_server, tmp_path):
    import huggingface_hub

    huggingface_hub.create_repo("solo", exist_ok=True)  # no namespace: lands under the token's user
    assert hub_server.repo_ids() == ["dummy-user/solo"]
    api = HfApi()
    api.upload_file(path_or_fileobj=b"hello", path_in_repo="a/b.txt", repo_id="dummy-user/solo")
    api.delete_file("a/b.txt", repo_id="dummy-user/solo")
    assert hub_server.files("dummy-user/solo") == {}
    with pytest.raises(EntryNotFoundError):
        api.delete_file("a/b.txt", repo_id="dummy-user/solo")
    sha = hub_server.add_files("dummy-user/solo", {"x/y.txt": "text", "z.txt": b"z"})
    tree = {f.path for f in api.list_repo_tree("dummy-user/solo", recursive=True)}
    assert tree == {"x", "x/y.txt", "z.txt"}
    assert [c.commit_id for c in api.list_repo_commits("dummy-user/solo")][0] == sha
    assert api.repo_exists("dummy-user/solo") and not api.repo_exists("dummy-user/nope")
    assert api.file_exists("dummy-user/solo", "x/y.txt") and not api.file_exists("dummy-user/solo", "q")


def test_upload_with_xet_enabled_client(hub_server, tmp_path, monkeypatch):
    """With hf_xet installed and not disabled, upload_folder takes the pipelined path: still all 'regular'."""
    pytest.importorskip("hf_xet")
    monkeypatch.setattr(constants, "HF_HUB_DISABLE_XET", False)
    HfApi().create_repo(REPO, exist_ok=True)
    sha = _upload(tmp_path, {"config.json": b"{}", "w.bin": WEIGHTS}, "xet path")
    assert hub_server.head(REPO) == sha
    assert hub_server.files(REPO) == {"config.json": b"{}", "w.bin": WEIGHTS}
    # same content again: client skips unchanged files (server returns their git oids) => no new commit
    assert _upload(tmp_path, {"config.json": b"{}", "w.bin": WEIGHTS}, "xet path") == sha


def test_configure_client_is_undone_by_monkeypatch(tmp_path):
    def state():
        return (constants.ENDPOINT, constants.HUGGINGFACE_CO_URL_TEMPLATE, constants.HF_HUB_CACHE,
                constants.HF_HUB_DISABLE_XET, huggingface_hub.hf_api.api.endpoint,
                os.environ.get("HF_ENDPOINT"), os.environ.get("HF_TOKEN"))

    before = state()
    with pytest.MonkeyPatch.context() as mp, HubServer() as server:
        server.configure_client(mp, home=tmp_path)
        assert huggingface_hub.hf_api.api.endpoint == constants.ENDPOINT == server.url
        assert state() != before
    assert state() == before


def test_subprocess_inherits_env(hub_server, tmp_path):
    """A child process (e.g. a CLI under test) imports huggingface_hub fresh and reads the env vars."""
    sha = hub_server.add_files(REPO, {"config.json": b'{"k": 1}'})
    code = (
        "import sys; from pathlib import Path; from huggingface_hub import snapshot_download; "
        "p = Path(snapshot_download(sys.argv[1])); print(p.name, (p / 'config.json').read_text())"
    )
    out = subprocess.run([sys.executable, "-c", code, REPO], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.split(maxsplit=1) == [sha, '{"k": 1}\n']
