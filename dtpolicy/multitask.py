"""One compact GPT-2 backbone shared by several task families ("a foundation model for control").

Each task family keeps its own embeddings, action head, normalisation and
timestep table (observation and action sizes differ between tasks); the
transformer in the middle is one module trained on all of them at once. A
LoRA adapter per task then specialises the shared backbone, and each task's
policy is saved as an adapter over the backbone folder, which it names as its
``base_policy`` (a zoo name, folder or Hub repo id).

    backbone/            config.json (BackboneConfig), backbone.safetensors, README.md
    he1/                 config.json (DTConfig, lora + base_policy), model.safetensors,
                         adapter_config.json, adapter_model.safetensors, README.md
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from transformers import GPT2Model

from .config import CONFIG_NAME, FORMAT_VERSION, ConfigError, DTConfig, LoraSettings, _check_keys, read_config
from .io import atomic_directory, atomic_save_file
from .lora import add_adapter
from .model import DecisionTransformer, compact_backbone_config
from .training import TrainConfig, Trainer, TrainResult, load_checkpoint, save_checkpoint
from .trajectory import Trajectory

BACKBONE_MODEL_TYPE = "dtpolicy-backbone"
BACKBONE_WEIGHTS_NAME = "backbone.safetensors"
SHAPE_FIELDS = ("n_layer", "n_head", "n_embd", "context_length")


@dataclass
class BackboneConfig:
    """A shared compact backbone: its GPT-2 shape and the task families it was trained on.

    Args:
        n_layer, n_head, n_embd: GPT-2 size.
        context_length: K, in steps (the backbone has ``3 K`` positions).
        dropout: dropout inside the backbone.
        tasks: task families trained jointly.
    """

    n_layer: int = 3
    n_head: int = 2
    n_embd: int = 64
    context_length: int = 20
    dropout: float = 0.1
    tasks: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in SHAPE_FIELDS:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"BackboneConfig.{name} must be a positive integer, got {value!r}")
        if self.n_embd % self.n_head:
            raise ConfigError(f"BackboneConfig.n_embd ({self.n_embd}) must be divisible by n_head ({self.n_head})")

    def shape(self) -> tuple[int, ...]:
        """(n_layer, n_head, n_embd, context_length)."""
        return tuple(getattr(self, name) for name in SHAPE_FIELDS)

    def task_config(self, obs_dim: int, act_dim: int, task: str | None = None, **fields: Any) -> DTConfig:
        """A per-task :class:`DTConfig` over this backbone (embedding/head fields in ``fields``)."""
        clash = set(fields) & {*SHAPE_FIELDS, "dropout", "backbone"}
        if clash:
            raise ConfigError(f"{sorted(clash)} are set by the shared backbone, not per task")
        return DTConfig(obs_dim=obs_dim, act_dim=act_dim, task=task, n_layer=self.n_layer, n_head=self.n_head,
                        n_embd=self.n_embd, context_length=self.context_length, dropout=self.dropout, **fields)

    def save(self, folder: str | Path) -> Path:
        """Write ``config.json`` (with ``model_type`` ``dtpolicy-backbone``) into ``folder``."""
        path = Path(folder) / CONFIG_NAME
        data = {"format_version": FORMAT_VERSION, "model_type": BACKBONE_MODEL_TYPE, **asdict(self)}
        path.write_text(json.dumps(data, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, folder: str | Path) -> BackboneConfig:
        """Read ``config.json`` of a backbone folder."""
        data = read_config(folder)
        if data.get("model_type") != BACKBONE_MODEL_TYPE:
            raise ConfigError(f"{folder} holds a {data.get('model_type')!r} config, expected {BACKBONE_MODEL_TYPE!r}")
        data.pop("model_type")
        if data.pop("format_version", FORMAT_VERSION) > FORMAT_VERSION:
            raise ConfigError(f"{folder}: config is newer than this dtpolicy")
        _check_keys(cls, data, f"{folder}/{CONFIG_NAME}")
        return cls(**data)


def is_backbone_folder(folder: str | Path) -> bool:
    """Whether ``folder`` holds a shared backbone rather than a policy."""
    try:
        return read_config(folder).get("model_type") == BACKBONE_MODEL_TYPE
    except (FileNotFoundError, ConfigError):
        return False


def shared_policies(backbone_config: BackboneConfig, task_configs: Mapping[str, DTConfig],
                    backbone: GPT2Model | None = None):
    """One :class:`~dtpolicy.DTPolicy` per task, all holding the *same* backbone module.

    Args:
        backbone_config: the shared shape.
        task_configs: per-task configs from :meth:`BackboneConfig.task_config`.
        backbone: an existing backbone to share (default: freshly initialised).
    """
    from .policy import DTPolicy

    for task, config in task_configs.items():
        if tuple(getattr(config, name) for name in SHAPE_FIELDS) != backbone_config.shape():
            raise ConfigError(f"task {task!r}: config shape does not match the shared backbone "
                              f"{dict(zip(SHAPE_FIELDS, backbone_config.shape(), strict=True))}")
    first = next(iter(task_configs.values()))
    shared = backbone if backbone is not None else GPT2Model(compact_backbone_config(first))
    return {task: DTPolicy(config, model=DecisionTransformer(config, shared)) for task, config in task_configs.items()}


class MultiTaskTrainer(Trainer):
    """Trains several task policies that share one backbone, one batch per task per step.

    The loss of a step is the mean of the task losses (each a full batch of
    ``config.batch_size`` windows from that task), so every task gets the same
    number of updates a per-task model would get. Normalisation statistics and
    default prompts are fitted per task. Checkpoints and resuming work as in
    :class:`~dtpolicy.training.Trainer`.

    Args:
        policies: task name -> policy, as built by :func:`shared_policies`.
        trajectories: task name -> demonstrations.
        config: optimisation settings.
        action_bounds: task name -> (low, high) action bounds to store.
    """

    def __init__(self, policies: Mapping[str, Any], trajectories: Mapping[str, Sequence[Trajectory]],
                 config: TrainConfig | None = None,
                 action_bounds: Mapping[str, tuple[Sequence[float] | None, Sequence[float] | None]] | None = None
                 ) -> None:
        if set(policies) != set(trajectories):
            raise ValueError(f"policies cover tasks {sorted(policies)} but trajectories cover {sorted(trajectories)}")
        self.config = config or TrainConfig()
        self.policies = dict(policies)
        bounds = action_bounds or {}
        quiet = replace(self.config, checkpoint_dir=None, progress=False)
        self.task_trainers = {
            task: Trainer(policy, trajectories[task], quiet, action_low=bounds.get(task, (None, None))[0],
                          action_high=bounds.get(task, (None, None))[1])
            for task, policy in self.policies.items()
        }
        self.model = nn.ModuleDict({task: policy.model for task, policy in self.policies.items()})
        unique: dict[int, nn.Parameter] = {}
        for param in self.model.parameters():
            unique.setdefault(id(param), param)
        self.parameters = list(unique.values())
        for param in self.parameters:
            param.requires_grad_(True)
        self.optimizer = torch.optim.AdamW(self.parameters, lr=self.config.learning_rate,
                                           weight_decay=self.config.weight_decay)

    def _batch_loss(self, rng: np.random.Generator) -> torch.Tensor:
        losses = [trainer.loss(trainer.sampler.sample(self.config.batch_size, rng))
                  for trainer in self.task_trainers.values()]
        return torch.stack(losses).mean()

    def _policy_configs(self) -> dict[str, Any]:
        return {task: policy.config.to_dict() for task, policy in self.policies.items()}

    def _save_checkpoint(self, step: int, rng: np.random.Generator) -> None:
        save_checkpoint(self.config, self.model, self.optimizer, step, rng, self._policy_configs())

    def _load_checkpoint(self, rng: np.random.Generator) -> int:
        return load_checkpoint(self.config, self.model, self.optimizer, rng, self._policy_configs())

    def _finished(self) -> None:
        for policy in self.policies.values():
            policy.source = None


def save_backbone(policies: Mapping[str, Any], backbone_config: BackboneConfig, folder: str | Path,
                  card: str | None = None) -> Path:
    """Write the shared backbone of ``policies`` (config, weights, card) atomically to ``folder``."""
    backbones = {id(policy.model.backbone) for policy in policies.values()}
    if len(backbones) != 1:
        raise ValueError("save_backbone needs policies that share one plain backbone module")
    backbone = next(iter(policies.values())).model.backbone
    folder = Path(folder)
    with atomic_directory(folder) as tmp:
        atomic_save_file(dict(backbone.state_dict()), tmp / BACKBONE_WEIGHTS_NAME, metadata={"format": "pt"})
        backbone_config.save(tmp)
        n_params = sum(p.numel() for p in backbone.parameters())
        (tmp / "README.md").write_text(card or _backbone_card(backbone_config, n_params))
    return folder


def _backbone_card(config: BackboneConfig, n_params: int) -> str:
    tags = "\n".join(f"- {t}" for t in ["dtpolicy", "decision-transformer", "control", *config.tasks])
    return (f"---\nlibrary_name: dtpolicy\ntags:\n{tags}\n---\n\n# Shared dtpolicy backbone\n\n"
            f"A compact GPT-2 backbone ({config.n_layer} layers x {config.n_embd}, {config.n_head} heads, "
            f"K = {config.context_length}, {n_params:,} parameters) trained jointly on {', '.join(config.tasks)}. "
            "It is not a policy on its own: each task's policy is a LoRA adapter with its own embeddings and "
            "head that names this folder as its `base_policy`; load one with `DTPolicy.from_pretrained`.\n")


def load_backbone_weights(folder: str | Path, expected_shape: tuple[int, ...]) -> Path:
    """Check a backbone folder fits ``expected_shape`` and return its weights file."""
    config = BackboneConfig.load(folder)
    if config.shape() != tuple(expected_shape):
        from .io import WeightsError

        raise WeightsError(f"shared backbone in {folder} has (n_layer, n_head, n_embd, K) = {config.shape()}, "
                           f"the adapter needs {tuple(expected_shape)}")
    return Path(folder) / BACKBONE_WEIGHTS_NAME


def adapter_policy(policy: Any, base_policy: str, lora: LoraSettings | None = None):
    """A copy of a shared-backbone task policy with its own backbone copy and a fresh LoRA adapter.

    The result is saved (by ``save_pretrained``) as an adapter over ``base_policy``.
    """
    from .policy import DTPolicy

    config = copy.deepcopy(policy.config)
    config.lora = lora or LoraSettings()
    config.base_policy = base_policy
    config.base_revision = None
    model = copy.deepcopy(policy.model)
    model.backbone = add_adapter(model.backbone, config.lora)
    return DTPolicy(config, policy.device, model=model)


def train_adapter(policy: Any, trajectories: Sequence[Trajectory], config: TrainConfig) -> TrainResult:
    """Train an adapted policy's LoRA adapter, embeddings and head (statistics stay fitted)."""
    return Trainer(policy, trajectories, config, fit_normalization=False).train()
