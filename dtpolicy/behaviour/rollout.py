"""Running controllers on a batched simulator: episodes as :class:`~dtpolicy.trajectory.Trajectory` or returns.

A controller is anything with ``reset()`` and a batched ``act(obs (N, o), reward (N,) | None) -> (N, a)``:
:class:`~dtpolicy.behaviour.policy.BehaviourPolicy`, the reference controllers of :mod:`dtpolicy.references`,
``DTPolicy``. Episodes whose row diverged are reported separately, never mixed into the good ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..envs.batched import BatchedControlEnv
from ..trajectory import Trajectory

__all__ = ["BatchRollout", "run_batch"]


@dataclass
class BatchRollout:
    """What one batch of episodes produced.

    Attributes:
        observations: ``(N, T, o)``; ``observations[:, t]`` is what the controller saw before ``actions[:, t]``.
        actions: ``(N, T, a)`` the actions sent to the simulator.
        rewards: ``(N, T)``.
        returns: ``(N,)`` episode returns.
        diverged: ``(N,)`` rows that diverged (their arrays are not meaningful past the divergence).
        row_seeds: per-row simulator seeds of the batch's reset (``None`` entries for ``rng="shared"``).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    returns: np.ndarray
    diverged: np.ndarray
    row_seeds: list[int | None] = field(default_factory=list)

    @property
    def n_diverged(self) -> int:
        """How many rows diverged."""
        return int(self.diverged.sum())

    def trajectories(self, metadata: list[dict[str, Any]] | None = None, float32: bool = False,
                     include_diverged: bool = False) -> list[Trajectory]:
        """The episodes as trajectories (diverged rows left out unless ``include_diverged``).

        Args:
            metadata: per-row metadata dicts (length ``N``); each trajectory gets a copy plus ``"return"``.
            float32: round observations and actions to float32 precision (rewards stay float64).
            include_diverged: keep diverged rows (then they carry ``"diverged": True``).
        """
        out = []
        for i in range(len(self.returns)):
            if self.diverged[i] and not include_diverged:
                continue
            obs, act = self.observations[i], self.actions[i]
            if float32:
                obs, act = obs.astype(np.float32).astype(np.float64), act.astype(np.float32).astype(np.float64)
            meta = dict(metadata[i]) if metadata is not None else {}
            meta["return"] = float(self.returns[i])
            if self.diverged[i]:
                meta["diverged"] = True
            out.append(Trajectory(obs, act, self.rewards[i].copy(), metadata=meta))
        return out


def run_batch(env: BatchedControlEnv, controller: Any, seed: int | list[int] | None = None,
              record: bool = True) -> BatchRollout:
    """One episode in every row of ``env``: ``reset(seed)``, then ``n_steps`` of ``controller.act``.

    The controller gets the previous step's rewards (``None`` at the first step). Non-finite actions raise
    ``ValueError``. With ``record=False`` only returns and divergence flags are kept (the arrays are empty).
    """
    obs, info = env.reset(seed=seed)
    controller.reset()
    n, t_max = env.n_envs, env.n_steps
    observations = np.zeros((n, t_max if record else 0, env.n_observation))
    actions = np.zeros((n, t_max if record else 0, env.n_action))
    rewards = np.zeros((n, t_max if record else 0))
    returns = np.zeros(n)
    reward: np.ndarray | None = None
    diverged = np.zeros(n, dtype=bool)
    for t in range(t_max):
        u = np.asarray(controller.act(obs, reward), dtype=np.float64).reshape(n, env.n_action)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"controller returned non-finite actions at step {t}")
        if record:
            observations[:, t], actions[:, t] = obs, u
        obs, reward, terminated, truncated, step_info = env.step(u)
        diverged |= step_info["diverged"]
        reward = np.where(diverged, 0.0, reward)
        if record:
            rewards[:, t] = reward
        returns += reward
        if terminated.all():
            break
    return BatchRollout(observations, actions, rewards, returns, diverged, list(info.get("row_seeds", [])))
