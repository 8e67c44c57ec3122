"""The exported PPO actor: a small numpy MLP with a Gaussian head, stored as safetensors + JSON (no pickle).

A :class:`BehaviourPolicy` reproduces what stable-baselines3's ``ActorCriticPolicy`` does with a Box(-1, 1) action
space on top of :class:`~dtpolicy.behaviour.vec_env.BatchedVecEnv`:

1. normalise the raw observation, ``z = clip((obs - obs_mean) / obs_std, -clip_obs, clip_obs)``;
2. ``mean = action_net(MLP(z))`` (the deterministic action, in normalised units);
3. stochastic mode: ``a = mean + exp(log_std) * eps`` with ``eps ~ N(0, I)`` from the policy's own seeded RNG;
4. ``clip(a, -1, 1)`` (SB3 clips to the action space) and multiply by ``action_scale`` (the task's action bound).

Folder layout written by :meth:`BehaviourPolicy.save`: ``config.json`` (architecture, normalisation, bounds,
free-form ``info`` such as task, training steps and returns) and ``model.safetensors`` (float32 tensors
``layers.{i}.weight``/``layers.{i}.bias`` (hidden layers), ``action.weight``, ``action.bias``, ``log_std``,
``obs_mean``, ``obs_std``, ``action_scale``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_directory

FORMAT = "dtpolicy-behaviour-v1"
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
ACTIVATIONS = ("tanh", "relu")

__all__ = ["BehaviourPolicy", "FORMAT", "write_folder_atomically"]


def write_folder_atomically(folder: str | os.PathLike, files: dict[str, bytes]) -> Path:
    """Write ``files`` (name -> bytes) into ``folder`` so that the folder appears complete or not at all.

    The files go to a sibling temporary folder that is renamed into place; an existing ``folder`` is replaced.
    """
    with atomic_directory(folder) as tmp:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
    return Path(folder)


class BehaviourPolicy:
    """A memoryless Gaussian MLP policy (the actor of a PPO agent) with the ``DTPolicy`` interface.

    Args:
        layers: hidden layers as ``(weight (out, in), bias (out,))`` pairs, applied with ``activation``.
        action_layer: ``(weight (act_dim, hidden), bias (act_dim,))`` giving the mean action (normalised units).
        log_std: ``(act_dim,)`` log standard deviation of the Gaussian (normalised units).
        action_scale: ``(act_dim,)`` action bound: the env action is ``action_scale * clip(a, -1, 1)``.
        obs_mean, obs_std: ``(obs_dim,)`` observation normalisation.
        clip_obs: normalised observations are clipped to ``[-clip_obs, clip_obs]``.
        activation: ``"tanh"`` or ``"relu"``.
        deterministic: act with the mean (True) or sample (False).
        seed: seed of the sampling RNG (``numpy.random.default_rng``).
        info: free-form JSON metadata (task, name, training steps, returns ...).
    """

    def __init__(self, layers: Sequence[tuple[np.ndarray, np.ndarray]], action_layer: tuple[np.ndarray, np.ndarray],
                 log_std: np.ndarray, action_scale: np.ndarray | Sequence[float] | float, obs_mean: np.ndarray,
                 obs_std: np.ndarray, clip_obs: float = 10.0, activation: str = "tanh", deterministic: bool = False,
                 seed: int | None = None, info: dict[str, Any] | None = None) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.layers = [(np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)) for w, b in layers]
        self.action_layer = (np.asarray(action_layer[0], dtype=np.float32),
                             np.asarray(action_layer[1], dtype=np.float32))
        self.obs_mean = np.asarray(obs_mean, dtype=np.float32).reshape(-1)
        self.obs_std = np.asarray(obs_std, dtype=np.float32).reshape(-1)
        act_dim = self.action_layer[0].shape[0]
        self.log_std = np.asarray(log_std, dtype=np.float32).reshape(act_dim)
        self.action_scale = np.broadcast_to(np.asarray(action_scale, dtype=np.float32), (act_dim,)).copy()
        self.clip_obs = float(clip_obs)
        self.activation = activation
        self.deterministic = bool(deterministic)
        self.info: dict[str, Any] = dict(info or {})
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._check_shapes()
        # float64 copies for the forward pass
        self._layers64 = [(w.astype(np.float64).T.copy(), b.astype(np.float64)) for w, b in self.layers]
        self._action64 = (self.action_layer[0].astype(np.float64).T.copy(), self.action_layer[1].astype(np.float64))

    def _check_shapes(self) -> None:
        size = self.obs_dim
        if self.obs_std.shape != (size,) or np.any(self.obs_std <= 0):
            raise ValueError(f"obs_std must be positive with shape ({size},), got {self.obs_std.shape}")
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
                raise ValueError(f"layer {i}: weight {w.shape} / bias {b.shape} do not take inputs of size {size}")
            size = w.shape[0]
        w, b = self.action_layer
        if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
            raise ValueError(f"action layer: weight {w.shape} / bias {b.shape} do not take inputs of size {size}")
        if np.any(self.action_scale <= 0) or not np.all(np.isfinite(self.action_scale)):
            raise ValueError(f"action_scale must be positive and finite, got {self.action_scale}")

    # ------------------------------------------------------------------ properties
    @property
    def obs_dim(self) -> int:
        """Observation size."""
        return int(self.obs_mean.shape[0])

    @property
    def act_dim(self) -> int:
        """Action size."""
        return int(self.action_layer[0].shape[0])

    @property
    def hidden_sizes(self) -> list[int]:
        """Widths of the hidden layers."""
        return [int(w.shape[0]) for w, _ in self.layers]

    @property
    def name(self) -> str:
        """``info["name"]`` (or ``"behaviour"``)."""
        return str(self.info.get("name", "behaviour"))

    # ------------------------------------------------------------------ inference
    def reset(self, target_return: float | Sequence[float] | np.ndarray | None = None,
              seed: int | None = None) -> None:
        """Start an episode. ``target_return`` is accepted for interface compatibility and ignored.

        ``seed`` (optional) reseeds the sampling RNG; otherwise it keeps running across episodes.
        """
        if seed is not None:
            self.seed = int(seed)
            self.rng = np.random.default_rng(self.seed)

    def normalized_mean(self, obs: np.ndarray) -> np.ndarray:
        """The Gaussian's mean in normalised action units (before clipping), ``(N, act_dim)`` for ``(N, obs_dim)``."""
        z = np.asarray(obs, dtype=np.float64)
        z = np.clip((z - self.obs_mean.astype(np.float64)) / self.obs_std.astype(np.float64),
                    -self.clip_obs, self.clip_obs)
        act = np.tanh if self.activation == "tanh" else (lambda v: np.maximum(v, 0.0))
        for w_t, b in self._layers64:
            z = act(z @ w_t + b)
        return z @ self._action64[0] + self._action64[1]

    def act(self, obs: np.ndarray, reward: float | np.ndarray | None = None,
            deterministic: bool | None = None) -> np.ndarray:
        """The env action for ``obs`` of shape ``(obs_dim,)`` or ``(n_envs, obs_dim)``; ``reward`` is ignored.

        Args:
            obs: raw observation(s) from the env.
            reward: ignored (the policy is memoryless).
            deterministic: overrides the policy's ``deterministic`` flag for this call.

        Returns:
            float64 actions of shape ``(act_dim,)`` or ``(n_envs, act_dim)``, within ``[-action_scale,
            action_scale]``.
        """
        arr = np.asarray(obs, dtype=np.float64)
        single = arr.ndim == 1
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.obs_dim:
            raise ValueError(f"observation shape {arr.shape}; expected ({self.obs_dim},) or (n_envs, {self.obs_dim})")
        batch = arr[None] if single else arr
        a = self.normalized_mean(batch)
        det = self.deterministic if deterministic is None else bool(deterministic)
        if not det:
            a = a + np.exp(self.log_std.astype(np.float64)) * self.rng.standard_normal(a.shape)
        u = np.clip(a, -1.0, 1.0) * self.action_scale.astype(np.float64)
        return u[0] if single else u

    # ------------------------------------------------------------------ persistence
    def config(self) -> dict[str, Any]:
        """The JSON config written by :meth:`save`."""
        return {
            "format": FORMAT,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "hidden_sizes": self.hidden_sizes,
            "activation": self.activation,
            "clip_obs": self.clip_obs,
            "action_scale": [float(v) for v in self.action_scale],
            "log_std": [float(v) for v in self.log_std],
            "obs_mean": [float(v) for v in self.obs_mean],
            "obs_std": [float(v) for v in self.obs_std],
            "action_transform": "env_action = action_scale * clip(mean + exp(log_std) * eps, -1, 1)",
            "info": self.info,
        }

    def tensors(self) -> dict[str, np.ndarray]:
        """The float32 arrays written to ``model.safetensors``."""
        out: dict[str, np.ndarray] = {}
        for i, (w, b) in enumerate(self.layers):
            out[f"layers.{i}.weight"], out[f"layers.{i}.bias"] = w, b
        out["action.weight"], out["action.bias"] = self.action_layer
        out["log_std"] = self.log_std
        out["obs_mean"], out["obs_std"], out["action_scale"] = self.obs_mean, self.obs_std, self.action_scale
        return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``config.json`` + ``model.safetensors`` into ``folder`` atomically (the folder is replaced)."""
        from safetensors.numpy import save

        config = json.dumps(self.config(), indent=2, sort_keys=True).encode()
        return write_folder_atomically(folder, {CONFIG_NAME: config, WEIGHTS_NAME: save(self.tensors())})

    @classmethod
    def load(cls, folder: str | os.PathLike, deterministic: bool = False, seed: int | None = None) -> BehaviourPolicy:
        """Read a folder written by :meth:`save` (safetensors + JSON only).

        Args:
            folder: the policy folder.
            deterministic: act with the mean action.
            seed: seed of the sampling RNG.
        """
        from safetensors.numpy import load_file

        folder = Path(folder)
        config_path, weights_path = folder / CONFIG_NAME, folder / WEIGHTS_NAME
        if not config_path.is_file() or not weights_path.is_file():
            raise FileNotFoundError(f"{folder} is not a behaviour policy folder (needs {CONFIG_NAME} and "
                                    f"{WEIGHTS_NAME})")
        config = json.loads(config_path.read_text())
        if config.get("format") != FORMAT:
            raise ValueError(f"{config_path} has format {config.get('format')!r}, expected {FORMAT!r}")
        t = load_file(str(weights_path))
        n_layers = len(config["hidden_sizes"])
        layers = [(t[f"layers.{i}.weight"], t[f"layers.{i}.bias"]) for i in range(n_layers)]
        return cls(layers, (t["action.weight"], t["action.bias"]), t["log_std"], t["action_scale"], t["obs_mean"],
                   t["obs_std"], clip_obs=config["clip_obs"], activation=config["activation"],
                   deterministic=deterministic, seed=seed, info=config.get("info", {}))

    # ------------------------------------------------------------------ SB3 bridge
    @classmethod
    def from_sb3(cls, policy: Any, action_scale: np.ndarray | Sequence[float] | float, obs_mean: np.ndarray,
                 obs_std: np.ndarray, clip_obs: float = 10.0, info: dict[str, Any] | None = None,
                 deterministic: bool = False, seed: int | None = None) -> BehaviourPolicy:
        """Copy the actor of a stable-baselines3 ``ActorCriticPolicy`` (MLP, Gaussian actions, no shared layers).

        ``obs_mean``/``obs_std``/``clip_obs`` are the normalisation the training env applied before the policy
        saw the observation (:class:`~dtpolicy.behaviour.vec_env.BatchedVecEnv`).
        """
        import torch

        net = policy.mlp_extractor.policy_net
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        acts = {type(m).__name__ for m in net if not isinstance(m, torch.nn.Linear)}
        if acts == {"Tanh"}:
            activation = "tanh"
        elif acts == {"ReLU"}:
            activation = "relu"
        else:
            raise ValueError(f"unsupported activations in the policy net: {sorted(acts)}")
        with torch.no_grad():
            layers = [(m.weight.detach().cpu().numpy().copy(), m.bias.detach().cpu().numpy().copy())
                      for m in linears]
            head = policy.action_net
            action_layer = (head.weight.detach().cpu().numpy().copy(), head.bias.detach().cpu().numpy().copy())
            log_std = policy.log_std.detach().cpu().numpy().copy()
        return cls(layers, action_layer, log_std, action_scale, obs_mean, obs_std, clip_obs=clip_obs,
                   activation=activation, deterministic=deterministic, seed=seed, info=info)

    def copy(self, deterministic: bool | None = None, seed: int | None = None) -> BehaviourPolicy:
        """An independent copy (same weights and info), optionally with another mode or seed."""
        return BehaviourPolicy(self.layers, self.action_layer, self.log_std, self.action_scale, self.obs_mean,
                               self.obs_std, clip_obs=self.clip_obs, activation=self.activation,
                               deterministic=self.deterministic if deterministic is None else deterministic,
                               seed=seed, info=json.loads(json.dumps(self.info)))

    def __repr__(self) -> str:
        mode = "deterministic" if self.deterministic else "stochastic"
        return (f"BehaviourPolicy({self.name!r}, obs_dim={self.obs_dim}, act_dim={self.act_dim}, "
                f"hidden={self.hidden_sizes}, {mode}, action_scale={self.action_scale.tolist()})")
