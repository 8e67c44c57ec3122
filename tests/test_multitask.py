"""A backbone shared by several task families, per-task adapters, and their persistence."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from _toy import random_trajectories

from dtpolicy import DTPolicy, TrainConfig
from dtpolicy.config import ConfigError
from dtpolicy.io import WeightsError
from dtpolicy.multitask import (
    BackboneConfig,
    MultiTaskTrainer,
    adapter_policy,
    is_backbone_folder,
    save_backbone,
    shared_policies,
    train_adapter,
)
from dtpolicy.recipes import Recipe, SharedRecipe, load_recipe

SHAPE = dict(n_layer=1, n_head=2, n_embd=32, context_length=8)


def build(seed: int = 0):
    torch.manual_seed(seed)
    backbone = BackboneConfig(tasks=["a", "b"], **SHAPE)
    configs = {"a": backbone.task_config(3, 2, "a", max_timestep=64),
               "b": backbone.task_config(5, 1, "b", max_timestep=64)}
    data = {"a": random_trajectories(4, 20, 3, 2, seed=1), "b": random_trajectories(4, 20, 5, 1, seed=2)}
    return backbone, shared_policies(backbone, configs), data


def weights(policies):
    return {f"{t}.{k}": v.clone() for t, p in policies.items() for k, v in p.model.state_dict().items()}


def test_tasks_share_one_backbone_and_all_of_it_trains():
    _, policies, data = build()
    assert policies["a"].model.backbone is policies["b"].model.backbone
    before = weights(policies)
    result = MultiTaskTrainer(policies, data, TrainConfig(steps=3, progress=False)).train()
    assert len(result.losses) == 3 and all(np.isfinite(result.losses))
    after = weights(policies)
    for key in ("a.backbone.h.0.attn.c_attn.weight", "a.embed_obs.proj.weight", "b.predict_action.net.0.weight"):
        assert not torch.equal(before[key], after[key]), key
    assert torch.equal(after["a.backbone.h.0.attn.c_attn.weight"], after["b.backbone.h.0.attn.c_attn.weight"])
    # statistics are fitted per task
    assert policies["b"].config.normalization.obs_mean != policies["a"].config.normalization.obs_mean[:1] * 5


def test_multitask_resume_matches_uninterrupted_run(tmp_path):
    _, full, data = build(seed=3)
    reference = MultiTaskTrainer(full, data, TrainConfig(steps=6, warmup_steps=2, progress=False)).train()
    cfg = dict(warmup_steps=2, progress=False, checkpoint_dir=str(tmp_path / "ckpt"), checkpoint_every=2)
    _, first, _ = build(seed=3)
    trainer = MultiTaskTrainer(first, data, TrainConfig(steps=6, **cfg))
    calls = []
    real = trainer._batch_loss

    def crash(rng):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(rng)

    trainer._batch_loss = crash
    with pytest.raises(KeyboardInterrupt):
        trainer.train()
    _, resumed_policies, _ = build(seed=42)
    resumed = MultiTaskTrainer(resumed_policies, data, TrainConfig(steps=6, **cfg)).train()
    assert resumed.resumed_from == 2
    assert resumed.losses == reference.losses[2:]
    final, ref = weights(resumed_policies), weights(full)
    assert all(torch.equal(final[k], ref[k]) for k in ref)
    assert resumed_policies["a"].model.backbone is resumed_policies["b"].model.backbone


def test_adapters_over_a_saved_backbone_round_trip(tmp_path):
    backbone, policies, data = build()
    MultiTaskTrainer(policies, data, TrainConfig(steps=2, progress=False)).train()
    save_backbone(policies, backbone, tmp_path / "base")
    assert is_backbone_folder(tmp_path / "base") and not is_backbone_folder(tmp_path)
    shared_before = {k: v.clone() for k, v in policies["a"].model.backbone.state_dict().items()}
    adapted = adapter_policy(policies["a"], str(tmp_path / "base"))
    train_adapter(adapted, data["a"], TrainConfig(steps=2, progress=False, learning_rate=1e-2))
    # the shared module is untouched by the adapter
    assert all(torch.equal(v, policies["a"].model.backbone.state_dict()[k]) for k, v in shared_before.items())
    adapted.save_pretrained(tmp_path / "a")
    files = {p.name for p in (tmp_path / "a").iterdir()}
    assert "backbone.safetensors" not in files and "adapter_model.safetensors" in files
    loaded = DTPolicy.from_pretrained(tmp_path / "a")
    obs = np.random.default_rng(0).normal(size=(6, 3))
    for policy in (adapted, loaded):
        policy.reset(target_return=-1.0)
    for step in range(6):
        reward = None if step == 0 else -0.5
        np.testing.assert_allclose(adapted.act(obs[step], reward), loaded.act(obs[step], reward), atol=1e-6)


def test_backbone_folder_is_not_a_policy_and_shapes_are_checked(tmp_path):
    backbone, policies, data = build()
    save_backbone(policies, backbone, tmp_path / "base")
    with pytest.raises(ValueError, match="shared backbone, not a policy"):
        DTPolicy.from_pretrained(tmp_path / "base")
    adapted = adapter_policy(policies["b"], str(tmp_path / "base"))
    adapted.save_pretrained(tmp_path / "b")
    wrong = BackboneConfig(tasks=["a"], n_layer=2, n_head=2, n_embd=32, context_length=8)
    wrong.save(tmp_path / "base")
    with pytest.raises(WeightsError, match="n_layer, n_head, n_embd, K"):
        DTPolicy.from_pretrained(tmp_path / "b")


def test_config_validation():
    with pytest.raises(ConfigError, match="divisible"):
        BackboneConfig(n_head=3, n_embd=32)
    with pytest.raises(ConfigError, match="set by the shared backbone"):
        BackboneConfig().task_config(1, 1, n_layer=4)
    _, policies, data = build()
    with pytest.raises(ValueError, match="trajectories cover"):
        MultiTaskTrainer(policies, {"a": data["a"]})


def test_recipe_kind_follows_the_file(tmp_path):
    shared = SharedRecipe(name="base", tasks=["he1", "ac4"])
    shared.save(tmp_path / "s")
    single = Recipe(name="he1", task="he1")
    single.save(tmp_path / "p")
    assert isinstance(load_recipe(tmp_path / "s"), SharedRecipe)
    assert isinstance(load_recipe(tmp_path / "p"), Recipe)
    (tmp_path / "bad.json").write_text(json.dumps({"name": "x", "tasks": ["he1"], "oops": 1}))
    with pytest.raises(ValueError, match="oops"):
        load_recipe(tmp_path / "bad.json")
