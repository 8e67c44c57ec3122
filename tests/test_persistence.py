import hashlib
import json

import numpy as np
import pytest
import torch
from _toy import random_trajectories, tiny_policy
from transformers import GPT2Config, GPT2Model

from dtpolicy import (
    AdapterMismatchError,
    DTConfig,
    DTPolicy,
    LoraSettings,
    TrainConfig,
    Trainer,
    UnknownModelError,
    WeightsError,
    available_models,
)
from dtpolicy.hub import ZOO_PATH_ENV


def actions(policy, n_steps=15, seed=0, obs_dim=3):
    rng = np.random.default_rng(seed)
    policy.reset()
    out = [policy.act(rng.normal(size=obs_dim))]
    for _ in range(n_steps - 1):
        out.append(policy.act(rng.normal(size=obs_dim), float(rng.normal())))
    return np.stack(out)


def trained(steps=3, **kw):
    policy = tiny_policy(**kw)
    Trainer(policy, random_trajectories(4, 20), TrainConfig(steps=steps, progress=False)).train()
    return policy


def digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture
def zoo(tmp_path, monkeypatch):
    root = tmp_path / "zoo"
    trained().save_pretrained(root / "toy")
    monkeypatch.setenv(ZOO_PATH_ENV, str(root))
    return root


def test_save_load_is_bit_identical(tmp_path):
    policy = trained()
    folder = policy.save_pretrained(tmp_path / "m")
    assert sorted(p.name for p in folder.iterdir()) == ["README.md", "backbone.safetensors", "config.json",
                                                          "model.safetensors"]
    loaded = DTPolicy.from_pretrained(folder)
    assert np.array_equal(actions(policy), actions(loaded))
    assert loaded.config == policy.config and loaded.source.kind == "local"
    card = (folder / "README.md").read_text()
    assert card.startswith("---\n") and "library_name: dtpolicy" in card
    assert json.loads((folder / "config.json").read_text())["normalization"]["obs_std"]


def test_save_is_atomic(tmp_path, monkeypatch):
    policy = trained()
    folder = policy.save_pretrained(tmp_path / "m")
    before = digest(folder)
    other = trained(steps=5)

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(DTConfig, "save", broken)
    with pytest.raises(OSError, match="disk full"):
        other.save_pretrained(folder)
    assert digest(folder) == before
    assert [p.name for p in tmp_path.iterdir()] == ["m"]  # no scratch folders left behind


def test_missing_and_corrupt_weights(tmp_path):
    folder = trained().save_pretrained(tmp_path / "m")
    (folder / "model.safetensors").write_bytes(b"\x00garbage")
    with pytest.raises(WeightsError, match="model.safetensors is corrupt"):
        DTPolicy.from_pretrained(folder)
    (folder / "model.safetensors").unlink()
    with pytest.raises(WeightsError, match="model.safetensors is missing"):
        DTPolicy.from_pretrained(folder)
    folder = trained().save_pretrained(tmp_path / "m2")
    config = json.loads((folder / "config.json").read_text())
    config["n_embd"] = 64
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(WeightsError, match="do not fit"):
        DTPolicy.from_pretrained(folder)


def test_zoo_names_and_unknown_names(zoo, tmp_path):
    assert "toy" in available_models()
    policy = DTPolicy.from_pretrained("toy")
    assert policy.source.kind == "zoo" and policy.source.name == "toy"
    with pytest.raises(UnknownModelError, match=r"available zoo names: \[.*'toy'.*\]"):
        DTPolicy.from_pretrained("he9")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UnknownModelError, match="no config.json"):
        DTPolicy.from_pretrained(tmp_path / "empty")


def test_finetuned_adapter_over_zoo_base(zoo, tmp_path):
    before = digest(zoo / "toy")
    policy = DTPolicy.from_pretrained("toy")
    base_actions = actions(policy)
    result = policy.finetune(random_trajectories(3, 20, seed=5), steps=4, progress=False, lora=LoraSettings(r=4))
    assert len(result.losses) == 4
    assert policy.config.base_policy == "toy"
    assert digest(zoo / "toy") == before  # the files it came from are untouched
    folder = policy.save_pretrained(tmp_path / "adapter")
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["README.md", "adapter_config.json", "adapter_model.safetensors", "config.json",
                     "model.safetensors"]
    loaded = DTPolicy.from_pretrained(folder)
    assert np.array_equal(actions(policy), actions(loaded))
    assert not np.array_equal(base_actions, actions(loaded))
    assert "base_model: toy" in (folder / "README.md").read_text()
    # finetuning again continues the same adapter and still loads
    loaded.finetune(random_trajectories(3, 20, seed=6), steps=2, progress=False)
    again = DTPolicy.from_pretrained(loaded.save_pretrained(tmp_path / "adapter2"))
    assert np.array_equal(actions(loaded), actions(again))


def test_finetune_of_unsaved_policy_is_self_contained(tmp_path):
    policy = trained()
    policy.finetune(random_trajectories(3, 20, seed=5), steps=2, progress=False, lora=LoraSettings(r=2))
    folder = policy.save_pretrained(tmp_path / "m")
    assert (folder / "backbone.safetensors").is_file() and (folder / "adapter_model.safetensors").is_file()
    assert np.array_equal(actions(policy), actions(DTPolicy.from_pretrained(folder)))


def test_finetune_trains_only_adapter_embeddings_and_head():
    policy = trained()
    backbone_before = {k: v.clone() for k, v in policy.model.backbone.state_dict().items()}
    policy.finetune(random_trajectories(3, 20, seed=5), steps=3, progress=False, lora=LoraSettings(r=2))
    after = policy.model.backbone.get_base_model().state_dict()
    for key, value in backbone_before.items():
        name = key.replace("attn.c_attn.", "attn.c_attn.base_layer.") if "c_attn" in key else key
        assert torch.equal(after[name], value), key
    trainable = {n for n, p in policy.model.named_parameters() if p.requires_grad}
    assert trainable and all("lora_" in n or not n.startswith("backbone.") for n in trainable)


def test_adapter_that_does_not_fit_its_base(zoo, tmp_path):
    policy = DTPolicy.from_pretrained("toy")
    policy.finetune(random_trajectories(3, 20), steps=1, progress=False, lora=LoraSettings(r=2))
    folder = policy.save_pretrained(tmp_path / "adapter")
    trained(n_embd=64).save_pretrained(tmp_path / "bigbase")
    config = json.loads((folder / "config.json").read_text())
    config["base_policy"] = str(tmp_path / "bigbase")
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(WeightsError, match="does not fit this adapter"):
        DTPolicy.from_pretrained(folder)
    # same base dims in the config, but a foreign adapter file
    config["base_policy"] = "toy"
    (folder / "config.json").write_text(json.dumps(config))
    big = trained(n_embd=64)
    big.finetune(random_trajectories(3, 20), steps=1, progress=False, lora=LoraSettings(r=2))
    big_folder = big.save_pretrained(tmp_path / "bigadapter")
    (folder / "adapter_model.safetensors").write_bytes((big_folder / "adapter_model.safetensors").read_bytes())
    with pytest.raises(AdapterMismatchError, match="does not fit its base backbone"):
        DTPolicy.from_pretrained(folder)
    (folder / "adapter_config.json").unlink()
    with pytest.raises(WeightsError, match="adapter_config.json is missing"):
        DTPolicy.from_pretrained(folder)


@pytest.fixture
def tiny_gpt2(tmp_path):
    """A tiny pretrained-style GPT-2 checkpoint folder, standing in for openai-community/gpt2."""
    torch.manual_seed(1)
    model = GPT2Model(GPT2Config(n_layer=2, n_head=2, n_embd=32, n_positions=64, vocab_size=50))
    model.save_pretrained(tmp_path / "gpt2-tiny")
    return tmp_path / "gpt2-tiny"


def test_paper_recipe_pretrained_backbone_with_lora(tiny_gpt2, tmp_path):
    config = DTConfig(obs_dim=3, act_dim=2, backbone=str(tiny_gpt2), context_length=8,
                      lora=LoraSettings(r=4, alpha=8))
    policy = DTPolicy(config)
    frozen = {k: v.clone() for k, v in policy.model.backbone.get_base_model().state_dict().items() if "lora_" not in k}
    Trainer(policy, random_trajectories(4, 20), TrainConfig(steps=3, learning_rate=1e-2, progress=False)).train()
    after = policy.model.backbone.get_base_model().state_dict()
    assert all(torch.equal(after[k], v) for k, v in frozen.items())  # language weights frozen
    n_all, n_trainable = policy.parameter_counts()
    assert 0 < n_trainable < n_all
    folder = policy.save_pretrained(tmp_path / "m")
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["README.md", "adapter_config.json", "adapter_model.safetensors", "config.json",
                     "model.safetensors"]
    loaded = DTPolicy.from_pretrained(folder)
    assert np.array_equal(actions(policy), actions(loaded))
    assert f"base_model: {tiny_gpt2}" in (folder / "README.md").read_text()


def test_pretrained_backbone_defaults_to_lora_and_checks_positions(tiny_gpt2):
    policy = DTPolicy(DTConfig(obs_dim=3, act_dim=2, backbone=str(tiny_gpt2), context_length=8))
    assert policy.config.lora == LoraSettings()
    with pytest.raises(ValueError, match="has 64 positions; context_length=30 needs 90"):
        DTPolicy(DTConfig(obs_dim=3, act_dim=2, backbone=str(tiny_gpt2), context_length=30))
    with pytest.raises(OSError, match="could not load the pretrained GPT-2 backbone"):
        DTPolicy(DTConfig(obs_dim=3, act_dim=2, backbone=str(tiny_gpt2) + "-missing"))



def test_saved_files_get_ordinary_permissions(tmp_path):
    import os
    import stat

    umask = os.umask(0o022)
    try:
        folder = trained().save_pretrained(tmp_path / "m")
    finally:
        os.umask(umask)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o755
    assert {stat.S_IMODE(p.stat().st_mode) for p in folder.iterdir()} == {0o644}


def test_bundled_zoo_entries_load_offline():
    names = [n for n in available_models() if n in ("he1", "ac4", "cm3", "cdr", "burgers")]
    assert names, "the bundled zoo is empty"
    for name in names:
        policy = DTPolicy.from_pretrained(name)
        assert policy.source.kind == "zoo" and policy.config.task == name
        policy.reset()
        action = policy.act(np.zeros(policy.config.obs_dim))
        assert action.shape == (policy.config.act_dim,) and np.all(np.isfinite(action))


def test_every_bundled_entry_loads_and_shared_adapters_use_the_shared_backbone():
    names = available_models()
    assert {"he1", "ac4", "cm3", "cdr", "burgers"} <= set(names)
    assert "backbone" not in names  # a shared backbone is not a policy
    backbones = {}
    for name in names:
        policy = DTPolicy.from_pretrained(name)
        assert name.startswith(policy.config.task)
        if name.endswith("-shared"):
            assert policy.config.base_policy == "backbone" and policy.config.lora is not None
            backbones[name] = {k: v for k, v in policy.model.gpt2.state_dict().items() if "lora_" not in k}
        policy.reset()
        assert np.all(np.isfinite(policy.act(np.zeros(policy.config.obs_dim))))
    first, *rest = backbones.values()
    for other in rest:  # one backbone under every adapter
        assert all(torch.equal(first[k], other[k]) for k in first)
