import sys
from pathlib import Path

import pytest

# --- fake Hugging Face Hub (tests/hub_server.py) -------------------------------------------------
# Importable whether or not tests/ is a package and whatever pytest's import mode.
if str(Path(__file__).parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).parent))

from hub_server import HubServer  # noqa: E402


@pytest.fixture
def hub_server(monkeypatch, tmp_path_factory):
    """A fresh in-memory Hub on 127.0.0.1, with huggingface_hub pointed at it for this test.

    Yields a ``HubServer``: ``.url`` / ``.endpoint`` (same value), ``.add_files(repo_id, {path: bytes})
    -> commit sha``, ``.files(repo_id, revision)``, ``.head(...)``, ``.commits(...)``, ``.set_ref(...)``,
    ``.set_offline(bool)``, ``.requests`` and ``.close()`` (simulates the Hub going away).
    Sets HF_ENDPOINT, HF_HOME / HF_HUB_CACHE (a fresh temp dir), HF_TOKEN=dummy, HF_HUB_OFFLINE=0,
    HF_HUB_DISABLE_XET=1, HF_HUB_DISABLE_TELEMETRY=1 (env and huggingface_hub.constants).
    """
    with HubServer() as server:
        server.configure_client(monkeypatch, home=tmp_path_factory.mktemp("hf_home"))
        yield server
# --- end fake Hugging Face Hub -------------------------------------------------------------------
