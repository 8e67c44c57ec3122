"""DTPolicy: a Decision Transformer controller for a Gymnasium loop.

The policy owns a :class:`~dtpolicy.model.DecisionTransformer`, its rolling
inference context and its persistence; the algorithms that train it live in
:mod:`dtpolicy.training`.
"""

from __future__ import annotations

import copy
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from transformers import GPT2Model

from .config import DTConfig, LoraSettings
from .context import RollingContext
from .hub import Source, resolve
from .io import WeightsError, atomic_directory, atomic_save_file, load_into, load_weights
from .lora import (
    ADAPTER_CONFIG_NAME,
    ADAPTER_WEIGHTS_NAME,
    add_adapter,
    is_adapted,
    load_adapter,
    plain_backbone_state_dict,
)
from .model import DecisionTransformer, build_backbone, compact_backbone_config
from .modelcard import build_model_card
from .multitask import is_backbone_folder, load_backbone_weights
from .statistics import check_target_return, targets_for, typical_return
from .trajectory import Trajectory

WEIGHTS_NAME = "model.safetensors"
BACKBONE_WEIGHTS_NAME = "backbone.safetensors"


class DTPolicy:
    """A Decision Transformer policy: ``reset`` once per episode, then ``act`` every step.

    Args:
        config: architecture and statistics; see :class:`DTConfig`.
        device: torch device to run on.

    Example:
        >>> policy = DTPolicy.from_pretrained("he1")            # doctest: +SKIP
        >>> policy.reset()                                      # doctest: +SKIP
        >>> action = policy.act(obs, reward)                    # doctest: +SKIP
    """

    #: ``act`` accepts a batch of observations (one row per environment)
    supports_batch = True

    def __init__(self, config: DTConfig, device: str | torch.device = "cpu", *,
                 model: DecisionTransformer | None = None) -> None:
        if config.is_pretrained_backbone and config.lora is None:
            config.lora = LoraSettings()  # a pretrained backbone is always adapted, never trained in full
        self.config = config
        self.device = torch.device(device)
        if model is None:
            model = DecisionTransformer(config)
            if config.lora is not None:
                model.backbone = add_adapter(model.backbone, config.lora, config.backbone if
                                             config.is_pretrained_backbone else None)
        self.model = model.to(self.device).eval()
        self.source: Source | None = None
        self._context: RollingContext | None = None
        self._target: np.ndarray | float | None = None
        self._remaining: np.ndarray = np.zeros(0)
        self._t: np.ndarray = np.zeros(0, dtype=np.int64)
        self._batched = False

    # ------------------------------------------------------------------ inference
    def reset(self, target_return: float | Sequence[float] | np.ndarray | None = None) -> None:
        """Start new episodes; the next :meth:`act` call is their first step.

        Args:
            target_return: the return-to-go prompt. ``None`` uses the model's
                stored default (``config.target_return``); an array gives one
                prompt per environment of a batch.
        """
        self._target = check_target_return(target_return, self.config.target_return)
        self._context = None

    @torch.inference_mode()
    def act(self, obs: np.ndarray, reward: float | np.ndarray | None = None,
            episode_start: np.ndarray | Sequence[bool] | None = None) -> np.ndarray:
        """Choose the action for the current observation.

        Args:
            obs: shape (obs_dim,) for one environment or (n_envs, obs_dim) for a
                vectorised one.
            reward: what the previous action earned: a float, or shape (n_envs,).
                ``None`` on the first step after :meth:`reset`.
            episode_start: (n_envs,) bools marking environments whose ``obs``
                begins a new episode (vector envs reset themselves); their
                ``reward`` entry is ignored and their context starts afresh.

        Returns:
            the action, shape (act_dim,) or (n_envs, act_dim), float32.
        """
        if self._target is None:
            raise RuntimeError("call policy.reset() before policy.act() at the start of each episode")
        obs_arr = self._check_obs(obs)
        n_envs = obs_arr.shape[0]
        starts = self._episode_starts(n_envs, episode_start)
        if not starts.all():
            self._remaining[~starts] -= self._check_reward(reward, n_envs)[~starts]
            self._t[~starts] += 1
        if starts.any():
            self._context.clear(torch.from_numpy(starts).to(self.device))
            self._remaining[starts] = self._target_for(n_envs)[starts]
            self._t[starts] = 0

        model, context = self.model, self._context
        rtg = model.normalize_return(torch.from_numpy(self._remaining.astype(np.float32)).to(self.device))
        obs_t = model.normalize_obs(torch.from_numpy(obs_arr.astype(np.float32)).to(self.device))
        t = torch.from_numpy(self._t).to(self.device)
        context.push(rtg, obs_t, t, model.embed_steps(rtg[:, None], obs_t, t))
        prediction = model.predict_action(model.encode(*context.token_window())[:, -1])
        context.set_last_action(prediction, model.embed_actions(prediction, t))
        action = model.denormalize_action(prediction).cpu().numpy()
        return action if self._batched else action[0]

    def _check_obs(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float64)
        dim = self.config.obs_dim
        if arr.ndim not in (1, 2) or arr.shape[-1] != dim:
            raise ValueError(f"expected an observation of shape ({dim},) or (n_envs, {dim}), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"observation contains NaN or inf: {arr}")
        batched = arr.ndim == 2
        if self._context is not None and batched != self._batched:
            raise ValueError("act() switched between a single observation and a batch without reset()")
        self._batched = batched
        return arr if batched else arr[None]

    def _episode_starts(self, n_envs: int, episode_start: Any) -> np.ndarray:
        if self._context is None:  # first call after reset(): every env starts
            self._target_for(n_envs)  # validate before allocating anything
            self._context = RollingContext(n_envs, self.config.context_length, self.config.obs_dim,
                                           self.config.act_dim, self.model.n_embd, self.device)
            self._remaining = np.zeros(n_envs)
            self._t = np.zeros(n_envs, dtype=np.int64)
            return np.ones(n_envs, dtype=bool)
        if n_envs != self._context.n_envs:
            raise ValueError(f"act() got {n_envs} observations but the episode started with "
                             f"{self._context.n_envs}; call reset() to change the batch size")
        if episode_start is None:
            return np.zeros(n_envs, dtype=bool)
        starts = np.asarray(episode_start, dtype=bool).reshape(-1)
        if starts.shape != (n_envs,):
            raise ValueError(f"episode_start must have shape ({n_envs},), got {np.shape(episode_start)}")
        return starts

    def _check_reward(self, reward: Any, n_envs: int) -> np.ndarray:
        if reward is None:
            raise ValueError("act() needs the reward earned by the previous action (None only at the first step)")
        arr = np.asarray(reward, dtype=np.float64).reshape(-1)
        if arr.shape != (n_envs,):
            raise ValueError(f"expected {'a scalar reward' if n_envs == 1 else f'rewards of shape ({n_envs},)'}, "
                             f"got shape {np.shape(reward)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"reward contains NaN or inf: {reward}")
        return arr

    def _target_for(self, n_envs: int) -> np.ndarray:
        return targets_for(self._target, n_envs)

    # ------------------------------------------------------------------ training
    def finetune(self, trajectories: Sequence[Trajectory], steps: int = 300, batch_size: int = 64,
                 learning_rate: float = 1e-3, lora: LoraSettings | None = None, seed: int = 0,
                 progress: bool = True, update_target_return: bool = True, **train_kwargs: Any):
        """k-shot LoRA adaptation on a few demonstrations of a new task.

        Adds a LoRA adapter to the backbone (or keeps training the one it has);
        trainable are the adapter, the embeddings and the action head. The
        normalisation statistics stay those of the pretrained model. The files
        the policy was loaded from are not touched; save the result with
        :meth:`save_pretrained`, which writes it as an adapter.

        Args:
            trajectories: demonstrations of the new task.
            steps, batch_size, learning_rate, seed: optimisation settings.
            lora: adapter settings for a policy that has none yet (default ``LoraSettings()``).
            progress: show a tqdm progress bar.
            update_target_return: set the default prompt to the demonstrations' mean return.
            **train_kwargs: further :class:`~dtpolicy.training.TrainConfig` fields.

        Returns:
            the :class:`~dtpolicy.training.TrainResult`.
        """
        from .training import TrainConfig, Trainer

        if not is_adapted(self.model.backbone):
            settings = lora or LoraSettings()
            base = self.config.backbone if self.config.is_pretrained_backbone else None
            self.model.backbone = add_adapter(self.model.backbone, settings, base)
            self.config.lora = settings
            if not self.config.is_pretrained_backbone:
                portable = self.source is not None and self.source.is_portable
                self.config.base_policy = self.source.name if portable else None
                self.config.base_revision = self.source.revision if portable else None
        elif lora is not None and lora != self.config.lora:
            raise ValueError(f"this policy already has a LoRA adapter {self.config.lora}; cannot switch to {lora}")
        trainer = Trainer(self, trajectories, TrainConfig(steps=steps, batch_size=batch_size,
                                                          learning_rate=learning_rate, seed=seed,
                                                          progress=progress, **train_kwargs),
                          fit_normalization=False)
        result = trainer.train()
        if update_target_return:
            self.config.target_return = typical_return(trainer.trajectories)
        return result

    def parameter_counts(self) -> tuple[int, int]:
        """(all parameters, trainable parameters)."""
        params = list(self.model.parameters())
        return sum(p.numel() for p in params), sum(p.numel() for p in params if p.requires_grad)

    # ------------------------------------------------------------------ persistence
    def save_pretrained(self, path: str | os.PathLike, model_card_metadata: dict[str, Any] | None = None,
                        model_card_body: str | None = None) -> Path:
        """Write a Hub-style folder atomically (an existing folder is replaced whole).

        Files: ``config.json``; ``model.safetensors`` (embeddings and head);
        ``backbone.safetensors`` (the compact backbone, unless it comes from a
        named base policy); ``adapter_config.json`` + ``adapter_model.safetensors``
        when the backbone carries a LoRA adapter; ``README.md``, the model card.
        """
        path = Path(path)
        config = self.config
        with atomic_directory(path) as tmp:
            atomic_save_file(self.model.head_state_dict(), tmp / WEIGHTS_NAME, metadata={"format": "pt"})
            if not config.is_pretrained_backbone and not (config.lora and config.base_policy):
                atomic_save_file(plain_backbone_state_dict(self.model.backbone), tmp / BACKBONE_WEIGHTS_NAME,
                                 metadata={"format": "pt"})
            if is_adapted(self.model.backbone):
                peft_dir = Path(tempfile.mkdtemp(dir=tmp))
                self.model.backbone.save_pretrained(str(peft_dir))
                for name in (ADAPTER_CONFIG_NAME, ADAPTER_WEIGHTS_NAME):
                    os.replace(peft_dir / name, tmp / name)
                shutil.rmtree(peft_dir)
            config.save(tmp)
            n_all, n_trainable = self.parameter_counts()
            card = build_model_card(config, n_all, n_trainable, model_card_metadata, model_card_body)
            (tmp / "README.md").write_text(str(card))
        return path

    @classmethod
    def from_pretrained(cls, name_or_path: str | os.PathLike, revision: str | None = None,
                        device: str | torch.device = "cpu", cache_dir: str | None = None,
                        token: str | bool | None = None, local_files_only: bool = False) -> DTPolicy:
        """Load a policy from a local folder, a zoo name, or a Hugging Face Hub repo id (in that order).

        Args:
            name_or_path: folder, zoo name (see :func:`dtpolicy.available_models`) or ``owner/name``.
            revision: Hub branch, tag or commit to pin.
            device: torch device.
            cache_dir, token, local_files_only: passed to ``huggingface_hub.snapshot_download``.
        """
        source = resolve(name_or_path, revision, cache_dir, token, local_files_only)
        policy = cls._load_folder(source.folder, device, dict(cache_dir=cache_dir, token=token,
                                                               local_files_only=local_files_only))
        policy.source = source
        return policy

    @classmethod
    def _load_folder(cls, folder: Path, device: str | torch.device, hub_kwargs: dict[str, Any]) -> DTPolicy:
        if is_backbone_folder(folder):
            raise ValueError(f"{folder} holds a shared backbone, not a policy; load one of the task policies "
                             "built on it (their config.json names it as base_policy)")
        config = DTConfig.load(folder)
        backbone = cls._load_backbone(config, folder, hub_kwargs)
        if config.lora is not None:
            for name in (ADAPTER_CONFIG_NAME, ADAPTER_WEIGHTS_NAME):
                if not (folder / name).is_file():
                    raise WeightsError(f"{folder} declares a LoRA adapter but {name} is missing")
            backbone = load_adapter(backbone, folder)
        model = DecisionTransformer(config, backbone)
        state = load_weights(folder / WEIGHTS_NAME)
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [k for k in missing if not k.startswith("backbone.")]
        if missing or unexpected:
            raise WeightsError(f"weights in {folder / WEIGHTS_NAME} do not fit its config: "
                               f"missing {missing}, unexpected {unexpected}")
        return cls(config, device, model=model)

    @staticmethod
    def _load_backbone(config: DTConfig, folder: Path, hub_kwargs: dict[str, Any]) -> GPT2Model:
        if config.is_pretrained_backbone:
            return build_backbone(config)
        backbone = GPT2Model(compact_backbone_config(config))
        weights = folder / BACKBONE_WEIGHTS_NAME
        if not weights.is_file() and config.lora is not None and config.base_policy:
            base = resolve(config.base_policy, config.base_revision, **hub_kwargs)
            shape = lambda c: (c.n_layer, c.n_head, c.n_embd, c.context_length)  # noqa: E731
            if is_backbone_folder(base.folder):  # a backbone shared by several task families
                weights = load_backbone_weights(base.folder, shape(config))
            else:
                base_config = DTConfig.load(base.folder)
                if base_config.lora is not None or shape(base_config) != shape(config):
                    raise WeightsError(f"base policy {config.base_policy!r} does not fit this adapter: it needs a "
                                       f"full compact policy with (n_layer, n_head, n_embd, K) = {shape(config)}")
                weights = base.folder / BACKBONE_WEIGHTS_NAME
        load_into(backbone, load_weights(weights), weights)
        return backbone

    def push_to_hub(self, repo_id: str, private: bool | None = None, token: str | None = None,
                    commit_message: str = "Upload dtpolicy model", revision: str | None = None) -> str:
        """Save to a temporary folder and upload it to a Hub model repo (created if needed).

        An adapter over a named base policy uploads only the adapter, the
        embeddings and the head. Returns the commit's URL.
        """
        from huggingface_hub import HfApi

        api = HfApi(token=token)
        api.create_repo(repo_id, private=private, exist_ok=True, repo_type="model")
        with tempfile.TemporaryDirectory() as tmp:
            folder = self.save_pretrained(Path(tmp) / "model")
            info = api.upload_folder(repo_id=repo_id, folder_path=folder, commit_message=commit_message,
                                     revision=revision, repo_type="model")
        return str(getattr(info, "commit_url", info))

    # ------------------------------------------------------------------ misc
    def copy(self) -> DTPolicy:
        """An independent deep copy (weights, config, source)."""
        other = DTPolicy(copy.deepcopy(self.config), self.device, model=copy.deepcopy(self.model))
        other.source = self.source
        return other

    def __repr__(self) -> str:
        n_all, n_trainable = self.parameter_counts()
        origin = f", source={self.source.name!r}" if self.source else ""
        return (f"DTPolicy(obs_dim={self.config.obs_dim}, act_dim={self.config.act_dim}, "
                f"K={self.config.context_length}, backbone={self.config.backbone!r}, "
                f"lora={self.config.lora is not None}, params={n_all:,}{origin})")

