"""from_pretrained / push_to_hub against a loopback stand-in for the Hugging Face Hub."""

import json

import numpy as np
import pytest
from _toy import random_trajectories
from test_persistence import actions, trained

from dtpolicy import DTPolicy, LoraSettings, UnknownModelError


def test_push_then_load_with_revision_pinning(hub_server, tmp_path):
    first = trained(steps=2)
    first.push_to_hub("alice/toy-dt", commit_message="first")
    sha1 = hub_server.head("alice/toy-dt")
    second = trained(steps=6)
    second.push_to_hub("alice/toy-dt", commit_message="second")
    assert hub_server.head("alice/toy-dt") != sha1
    assert "model.safetensors" in hub_server.files("alice/toy-dt")

    latest = DTPolicy.from_pretrained("alice/toy-dt")
    assert latest.source.kind == "hub" and latest.source.revision == hub_server.head("alice/toy-dt")
    assert np.array_equal(actions(latest), actions(second))
    pinned = DTPolicy.from_pretrained("alice/toy-dt", revision=sha1)
    assert np.array_equal(actions(pinned), actions(first))

    # served from the local cache once the Hub is gone
    hub_server.close()
    cached = DTPolicy.from_pretrained("alice/toy-dt", revision=sha1, local_files_only=True)
    assert np.array_equal(actions(cached), actions(first))


def test_adapter_pushed_alone_resolves_its_base_on_the_hub(hub_server):
    trained().push_to_hub("alice/base")
    policy = DTPolicy.from_pretrained("alice/base")
    policy.finetune(random_trajectories(3, 20, seed=9), steps=3, progress=False, lora=LoraSettings(r=2))
    assert policy.config.base_policy == "alice/base"
    assert policy.config.base_revision == hub_server.head("alice/base")
    policy.push_to_hub("bob/adapter")
    files = hub_server.files("bob/adapter")
    assert "backbone.safetensors" not in files and "adapter_model.safetensors" in files
    assert json.loads(files["adapter_config.json"])["r"] == 2
    loaded = DTPolicy.from_pretrained("bob/adapter")
    assert np.array_equal(actions(loaded), actions(policy))


def test_unknown_repo_and_revision(hub_server):
    with pytest.raises(UnknownModelError, match="no Hub repo 'alice/nothing'"):
        DTPolicy.from_pretrained("alice/nothing")
    trained().push_to_hub("alice/toy-dt")
    with pytest.raises(UnknownModelError, match="has no revision 'v9'"):
        DTPolicy.from_pretrained("alice/toy-dt", revision="v9")
    hub_server.add_files("alice/not-a-policy", {"weights.bin": b"x"})
    with pytest.raises(UnknownModelError, match="not a dtpolicy model"):
        DTPolicy.from_pretrained("alice/not-a-policy")
