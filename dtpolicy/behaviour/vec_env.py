"""Batched simulators built from task specs, and a stable-baselines3 ``VecEnv`` over them.

:func:`batched_env` turns a list of :class:`~dtpolicy.envs.TaskSpec` (one per row, repeats allowed) into one of
:mod:`dtpolicy.envs.batched`'s simulators: each distinct spec is built once as a
:class:`~dtpolicy.envs.ControlGymEnv` (so perturbations and PDE targets are exactly the adapter's) and the raw
controlgym envs are handed to :func:`~dtpolicy.envs.batched.from_envs`.

:class:`BatchedVecEnv` exposes such a batch to SB3: all rows share the horizon, so every row finishes at the same
step and the whole batch resets together. The time limit is reported as truncation (``TimeLimit.truncated``,
with ``terminal_observation``) so PPO bootstraps the value there. Actions live in ``Box(-1, 1)`` and are scaled by
the task's action bound; observations are normalised with fixed statistics (exported with the actor).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from ..envs import TaskSpec, make
from ..envs.batched import BatchedControlEnv, from_envs

__all__ = ["BatchedVecEnv", "DivergenceError", "batched_env"]


class DivergenceError(RuntimeError):
    """A training episode diverged (never expected with bounded actions)."""


_INNER_CACHE: dict[str, Any] = {}
_INNER_CACHE_SIZE = 128


def _inner_env(spec: TaskSpec) -> Any:
    """The raw controlgym env of ``spec``, built once (``from_envs`` only reads it, it never steps it)."""
    key = json.dumps(spec.to_dict(), sort_keys=True)
    if key not in _INNER_CACHE:
        if len(_INNER_CACHE) >= _INNER_CACHE_SIZE:
            _INNER_CACHE.pop(next(iter(_INNER_CACHE)))
        _INNER_CACHE[key] = make(spec.task, spec).inner
    return _INNER_CACHE[key]


def batched_env(task: str, specs: Sequence[TaskSpec], seed: int | Sequence[int] | None = None,
                rng: str = "per_row", divergence_threshold: float = 1e100) -> BatchedControlEnv:
    """A batched simulator with row ``i`` running ``specs[i]`` (specs may repeat).

    Args:
        task: the task name (all specs must belong to it).
        specs: one spec per row.
        seed: seeds the first reset (see ``BatchedControlEnv.reset``); ``None`` leaves the generators as built.
        rng: ``"per_row"`` (controlgym's streams: row ``i`` after ``reset(seed=s)`` is the controlgym episode of
            ``env.reset(seed=row_seeds[i])``) or ``"shared"`` (one generator; faster resets, used for training).
        divergence_threshold: a row whose ``max|x|`` exceeds this is flagged ``diverged``.
    """
    if not specs:
        raise ValueError("batched_env needs at least one spec")
    inners = []
    for spec in specs:
        if spec.task != task:
            raise ValueError(f"spec {spec.name} is not a {task} task")
        inners.append(_inner_env(spec))
    env = from_envs(inners, rng=rng, divergence_threshold=divergence_threshold)
    if seed is not None:
        env.reset(seed=seed)
    return env


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`~dtpolicy.envs.batched.BatchedControlEnv` whose rows reset together.

    Args:
        env: the batched simulator (``n_envs`` rows, one horizon).
        action_scale: ``(n_action,)`` or scalar bound: the simulator receives ``action_scale * clip(a, -1, 1)``.
        obs_mean, obs_std: fixed observation normalisation; the policy sees
            ``clip((obs - obs_mean) / obs_std, -clip_obs, clip_obs)`` as float32.
        clip_obs: clip of the normalised observation.
        seed: base seed; reset number ``k`` uses ``SeedSequence(seed, spawn_key=(k,))`` for the batch, so a run is
            reproducible. ``None``: the simulator's generators keep running.

    Attributes:
        episode_returns: raw (unnormalised) returns of every finished batch of episodes, a list of ``(n_envs,)``.
        n_resets: number of batch resets so far.
    """

    def __init__(self, env: BatchedControlEnv, action_scale: np.ndarray | Sequence[float] | float,
                 obs_mean: np.ndarray, obs_std: np.ndarray, clip_obs: float = 10.0, seed: int | None = None) -> None:
        self.env = env
        self.render_mode = None
        self.action_scale = np.broadcast_to(np.asarray(action_scale, dtype=float), (env.n_action,)).copy()
        self.obs_mean = np.asarray(obs_mean, dtype=float).reshape(env.n_observation)
        self.obs_std = np.asarray(obs_std, dtype=float).reshape(env.n_observation)
        self.clip_obs = float(clip_obs)
        self.base_seed = seed
        self.n_resets = 0
        self.episode_returns: list[np.ndarray] = []
        self._running = np.zeros(env.n_envs)
        self._actions: np.ndarray | None = None
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (env.n_observation,), dtype=np.float32)
        act_space = gymnasium.spaces.Box(-1.0, 1.0, (env.n_action,), dtype=np.float32)
        super().__init__(env.n_envs, obs_space, act_space)

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        z = np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
        return z.astype(np.float32)

    def reset(self) -> np.ndarray:
        """Start new episodes in every row; returns the normalised ``(n_envs, n_observation)`` observations."""
        seed = None
        if self.base_seed is not None:
            seed = int(np.random.SeedSequence(self.base_seed, spawn_key=(self.n_resets,)).generate_state(1)[0])
        obs, _ = self.env.reset(seed=seed)
        self.n_resets += 1
        self._running = np.zeros(self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return self._normalize(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (``(n_envs, n_action)`` in ``[-1, 1]``)."""
        self._actions = np.asarray(actions, dtype=float)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every row; at the horizon report truncation for all rows and reset the batch."""
        if self._actions is None:
            raise RuntimeError("step_async first")
        u = np.clip(self._actions.reshape(self.num_envs, -1), -1.0, 1.0) * self.action_scale
        obs, rewards, terminated, truncated, info = self.env.step(u)
        if np.any(info["diverged"]):
            rows = np.flatnonzero(info["diverged"]).tolist()
            raise DivergenceError(f"training rows {rows} diverged at step {self.env.step_count}")
        self._running += rewards
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            if not done.all():
                raise RuntimeError("rows of a BatchedVecEnv must finish together")
            self.episode_returns.append(self._running.copy())
            terminal = self._normalize(obs)
            for i in range(self.num_envs):
                infos[i] = {"terminal_observation": terminal[i], "TimeLimit.truncated": True,
                            "episode": {"r": float(self._running[i]), "l": int(self.env.step_count)}}
            next_obs = self.reset()
        else:
            next_obs = self._normalize(obs)
        return next_obs, rewards.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of this adapter, once per requested row."""
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute on the adapter (shared by all rows)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        """Call a method of the adapter once per requested row."""
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No gymnasium wrappers here."""
        return [False] * len(self._get_indices(indices))

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Set the base seed used by the following resets."""
        self.base_seed = None if seed is None else int(seed)
        self.n_resets = 0
        return [self.base_seed] * self.num_envs
