"""Offline training of a DTPolicy on trajectories: from scratch or k-shot LoRA fine-tuning.

Supervised action regression on random K-step windows (MSE on normalised
actions), AdamW with linear warmup and gradient clipping, seeded and
deterministic on CPU, with checkpoints (safetensors + JSON, never pickle)
that resume to the same result as an uninterrupted run.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from .io import atomic_save_file, load_weights
from .lora import is_adapted
from .sampler import SegmentSampler
from .statistics import fit_normalization as fit_statistics
from .statistics import typical_return
from .trajectory import Trajectory, check_trajectories

CHECKPOINT_WEIGHTS = "checkpoint.safetensors"
CHECKPOINT_STATE = "trainer_state.json"


@dataclass
class TrainConfig:
    """Optimisation settings (defaults: the paper's lr, weight decay and batch size).

    Args:
        steps: optimiser steps in total (a resumed run continues up to this number).
        batch_size: windows per step.
        learning_rate: peak AdamW learning rate.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warmup length (``None``: 10% of ``steps``).
        grad_clip: max gradient norm.
        seed: seeds the window sampler, dropout and new weights.
        checkpoint_dir: where to write checkpoints (``None``: no checkpoints).
        checkpoint_every: steps between checkpoints (the last step is always saved).
        progress: show a tqdm progress bar.
    """

    steps: int = 10_000
    batch_size: int = 64
    learning_rate: float = 1e-4
    weight_decay: float = 1e-5
    warmup_steps: int | None = None
    grad_clip: float = 0.25
    seed: int = 0
    checkpoint_dir: str | None = None
    checkpoint_every: int = 1000
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.warmup_steps is None:
            self.warmup_steps = self.steps // 10
        if self.learning_rate <= 0 or self.grad_clip <= 0 or self.warmup_steps < 0 or self.checkpoint_every < 1:
            raise ValueError(f"invalid TrainConfig: {self}")


@dataclass
class TrainResult:
    """Losses per step (this run's steps only) and the final step reached."""

    losses: list[float] = field(default_factory=list)
    step: int = 0
    resumed_from: int | None = None


class Trainer:
    """Trains a :class:`~dtpolicy.DTPolicy` in place.

    Args:
        policy: the policy to train. With a LoRA adapter on its backbone only
            the adapter, embeddings and head train; otherwise every weight does.
        trajectories: the demonstrations.
        config: optimisation settings.
        fit_normalization: fit observation/action/return statistics and the
            default target return from ``trajectories`` before training (for a
            new model); keep them as they are for fine-tuning.
        action_low, action_high: action bounds to store with fitted statistics.
    """

    def __init__(self, policy, trajectories: Sequence[Trajectory], config: TrainConfig | None = None,
                 fit_normalization: bool = True, action_low: Sequence[float] | None = None,
                 action_high: Sequence[float] | None = None) -> None:
        self.policy = policy
        self.config = config or TrainConfig()
        self.trajectories = check_trajectories(trajectories, policy.config.obs_dim, policy.config.act_dim)
        if fit_normalization:
            policy.config.normalization = fit_statistics(self.trajectories, action_low, action_high)
            policy.config.normalization.validate(policy.config.obs_dim, policy.config.act_dim)
            policy.config.target_return = typical_return(self.trajectories)
            policy.model.refresh_statistics()
        self.sampler = SegmentSampler(self.trajectories, policy.config.context_length)
        self.model = policy.model
        self.parameters = self._select_trainable()
        self.optimizer = torch.optim.AdamW(self.parameters, lr=self.config.learning_rate,
                                           weight_decay=self.config.weight_decay)

    def _select_trainable(self) -> list[torch.nn.Parameter]:
        adapted = is_adapted(self.model.backbone)
        chosen = []
        for name, param in self.model.named_parameters():
            train = not adapted or not name.startswith("backbone.") or "lora_" in name
            param.requires_grad_(train)
            if train:
                chosen.append(param)
        return chosen

    def _learning_rate(self, step: int) -> float:
        warmup = self.config.warmup_steps
        return self.config.learning_rate * (min(1.0, (step + 1) / warmup) if warmup else 1.0)

    #: the batch entry that marks which steps the loss covers
    loss_mask_key = "mask"

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """MSE between predicted and demonstrated normalised actions over the steps ``batch[loss_mask_key]`` marks."""
        model, device = self.model, self.policy.device
        batch = {k: v.to(device) for k, v in batch.items()}
        target = model.normalize_action(batch["actions"])
        prediction = model(model.normalize_return(batch["returns_to_go"]), model.normalize_obs(batch["observations"]),
                           target, batch["timesteps"], batch["mask"])
        mask = batch[self.loss_mask_key].unsqueeze(-1).to(prediction.dtype)
        return ((prediction - target) ** 2 * mask).sum() / (mask.sum() * prediction.shape[-1])

    def train(self, resume: bool = True) -> TrainResult:
        """Run up to ``config.steps`` steps, resuming from ``checkpoint_dir`` if it holds a checkpoint."""
        cfg = self.config
        torch.manual_seed(cfg.seed)
        rng = np.random.default_rng(cfg.seed)
        result = TrainResult()
        start = 0
        if resume and cfg.checkpoint_dir and (Path(cfg.checkpoint_dir) / CHECKPOINT_STATE).is_file():
            start = self._load_checkpoint(rng)
            result.resumed_from = start
        self.model.train()
        try:
            bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, disable=not cfg.progress,
                       desc="training", unit="step")
            for step in bar:
                for group in self.optimizer.param_groups:
                    group["lr"] = self._learning_rate(step)
                loss = self._batch_loss(rng)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.parameters, cfg.grad_clip)
                self.optimizer.step()
                value = float(loss.detach())
                if not np.isfinite(value):
                    raise FloatingPointError(f"training loss became {value} at step {step}")
                result.losses.append(value)
                bar.set_postfix(loss=f"{value:.4f}", refresh=False)
                done = step + 1
                if cfg.checkpoint_dir and (done % cfg.checkpoint_every == 0 or done == cfg.steps):
                    self._save_checkpoint(done, rng)
            result.step = cfg.steps
        finally:
            self.model.eval()
        self._finished()
        return result

    def _batch_loss(self, rng: np.random.Generator) -> torch.Tensor:
        return self.loss(self.sampler.sample(self.config.batch_size, rng))

    def _finished(self) -> None:
        if not is_adapted(self.model.backbone):
            self.policy.source = None  # weights no longer those of the folder they came from

    # ------------------------------------------------------------------ checkpoints
    def _save_checkpoint(self, step: int, rng: np.random.Generator) -> None:
        save_checkpoint(self.config, self.model, self.optimizer, step, rng, self.policy.config.to_dict())

    def _load_checkpoint(self, rng: np.random.Generator) -> int:
        return load_checkpoint(self.config, self.model, self.optimizer, rng, self.policy.config.to_dict())


def save_checkpoint(config: TrainConfig, model: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int,
                    rng: np.random.Generator, policy_config: Any) -> None:
    """Write model, optimiser and RNG state to ``config.checkpoint_dir`` (safetensors + JSON)."""
    folder = Path(config.checkpoint_dir)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"model.{k}": v for k, v in _unique_state(model).items()}
    opt = optimizer.state_dict()
    for index, state in opt["state"].items():
        for key, value in state.items():
            tensors[f"optim.{index}.{key}"] = torch.as_tensor(value)
    tensors["rng.torch"] = torch.get_rng_state()
    atomic_save_file(tensors, folder / CHECKPOINT_WEIGHTS)
    state = {
        "step": step,
        "param_groups": opt["param_groups"],
        "numpy_rng": rng.bit_generator.state,
        "train_config": asdict(config),
        "policy_config": policy_config,
    }
    tmp = folder / f".{CHECKPOINT_STATE}.tmp"
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, folder / CHECKPOINT_STATE)


def load_checkpoint(config: TrainConfig, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    rng: np.random.Generator, policy_config: Any) -> int:
    """Restore what :func:`save_checkpoint` wrote; returns the step it was taken at."""
    folder = Path(config.checkpoint_dir)
    state = json.loads((folder / CHECKPOINT_STATE).read_text())
    if state["policy_config"] != json.loads(json.dumps(policy_config)):
        raise ValueError(f"the checkpoint in {folder} was made for a different policy configuration; "
                         "use another checkpoint_dir or resume=False")
    tensors = load_weights(folder / CHECKPOINT_WEIGHTS)
    model_state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    if set(model_state) != set(_unique_state(model)):
        raise ValueError(f"the checkpoint in {folder} does not fit this model's weights")
    model.load_state_dict(model_state, strict=False)  # keys left out are aliases of shared tensors
    optim_state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, index, name = key.split(".", 2)
            optim_state.setdefault(int(index), {})[name] = value
    optimizer.load_state_dict({"state": optim_state, "param_groups": state["param_groups"]})
    torch.set_rng_state(tensors["rng.torch"])
    rng.bit_generator.state = state["numpy_rng"]
    return int(state["step"])


def _unique_state(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """``model.state_dict()`` with each shared tensor (e.g. a backbone used by several tasks) kept once."""
    seen: set[tuple[int, tuple[int, ...]]] = set()
    state = {}
    for key, value in model.state_dict().items():
        ident = (value.data_ptr(), tuple(value.shape))
        if value.numel() and ident in seen:
            continue
        seen.add(ident)
        state[key] = value
    return state
