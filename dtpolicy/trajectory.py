"""Trajectories: the unit of demonstration data, and their returns-to-go."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """Undiscounted reward-to-go ``R_t = sum_{tau >= t} r_tau`` (the paper's R-hat).

    At inference the policy keeps ``R_t = R_{t-1} - r_{t-1}`` starting from the
    target return, which equals this sum when the target is the episode return.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    return np.cumsum(rewards[::-1])[::-1].copy()


@dataclass
class Trajectory:
    """One episode: ``observations[t]`` was seen, ``actions[t]`` taken, ``rewards[t]`` earned.

    Args:
        observations: array of shape (T, obs_dim).
        actions: array of shape (T, act_dim).
        rewards: array of shape (T,).
        metadata: free-form JSON-serialisable information (task, behaviour policy...).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.observations = _as_2d("observations", self.observations)
        self.actions = _as_2d("actions", self.actions)
        rewards = np.asarray(self.rewards, dtype=np.float64)
        if rewards.ndim == 2 and rewards.shape[1] == 1:
            rewards = rewards[:, 0]
        if rewards.ndim != 1:
            raise ValueError(f"Trajectory rewards must have shape (T,), got {rewards.shape}")
        self.rewards = rewards
        lengths = {len(self.observations), len(self.actions), len(self.rewards)}
        if len(lengths) != 1:
            raise ValueError(
                "Trajectory arrays must share their length T: got observations "
                f"{self.observations.shape}, actions {self.actions.shape}, rewards {self.rewards.shape}"
            )
        if len(self.rewards) == 0:
            raise ValueError("Trajectory must have at least one step")
        for name in ("observations", "actions", "rewards"):
            value = getattr(self, name)
            if not np.all(np.isfinite(value)):
                bad = int(np.argwhere(~np.isfinite(value.reshape(len(value), -1)))[0, 0])
                raise ValueError(f"Trajectory {name} contain NaN or inf (first at step {bad})")

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def obs_dim(self) -> int:
        """Observation size."""
        return self.observations.shape[1]

    @property
    def act_dim(self) -> int:
        """Action size."""
        return self.actions.shape[1]

    @property
    def episode_return(self) -> float:
        """Sum of rewards."""
        return float(self.rewards.sum())

    def returns_to_go(self) -> np.ndarray:
        """Reward-to-go at every step, shape (T,)."""
        return returns_to_go(self.rewards)


def _as_2d(name: str, value: Any) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2:
        raise ValueError(f"Trajectory {name} must have shape (T, dim), got {array.shape}")
    return array


def check_trajectories(trajectories: Sequence[Trajectory], obs_dim: int, act_dim: int) -> list[Trajectory]:
    """Validate a non-empty list of trajectories against a policy's dimensions."""
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("expected at least one Trajectory, got none")
    for i, traj in enumerate(trajectories):
        if not isinstance(traj, Trajectory):
            raise TypeError(f"trajectories[{i}] is {type(traj).__name__}, expected dtpolicy.Trajectory")
        if traj.obs_dim != obs_dim or traj.act_dim != act_dim:
            raise ValueError(
                f"trajectories[{i}] has obs_dim={traj.obs_dim}, act_dim={traj.act_dim}; "
                f"the policy expects obs_dim={obs_dim}, act_dim={act_dim}"
            )
    return trajectories
