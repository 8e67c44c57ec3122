"""Normalisation statistics and default prompts fitted from demonstrations."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .config import Normalization
from .trajectory import Trajectory

MIN_STD = 1e-6


def fit_normalization(trajectories: Sequence[Trajectory], action_low: Sequence[float] | None = None,
                      action_high: Sequence[float] | None = None) -> Normalization:
    """Observation and action mean/std over all steps; return scale = mean |episode return|.

    Returns-to-go are divided by the scale so that an episode's initial
    return-to-go is of order one. ``action_low``/``action_high`` (e.g. the
    environment's action space bounds) clip the policy's actions.
    """
    obs = np.concatenate([t.observations for t in trajectories])
    act = np.concatenate([t.actions for t in trajectories])
    returns = np.array([t.episode_return for t in trajectories])
    scale = float(np.mean(np.abs(returns)))
    return Normalization(
        obs_mean=obs.mean(0).tolist(),
        obs_std=np.maximum(obs.std(0), MIN_STD).tolist(),
        action_mean=act.mean(0).tolist(),
        action_std=np.maximum(act.std(0), MIN_STD).tolist(),
        return_scale=scale if scale > MIN_STD else 1.0,
        action_low=None if action_low is None else [float(v) for v in np.broadcast_to(action_low, act.shape[1:])],
        action_high=None if action_high is None else [float(v) for v in np.broadcast_to(action_high, act.shape[1:])],
    )


def best_return(trajectories: Sequence[Trajectory]) -> float:
    """The highest episode return in the data."""
    return max(t.episode_return for t in trajectories)


def typical_return(trajectories: Sequence[Trajectory]) -> float:
    """The mean episode return of the data: the default target-return prompt.

    The best single episode is a poor prompt: its return mostly reflects a lucky
    initial state, not better actions (measured: on ac4 test_in the zoo model
    scores 0.795 prompted with the best training return and 0.878 with the mean).
    """
    return float(np.mean([t.episode_return for t in trajectories]))


def check_target_return(target_return: float | Sequence[float] | np.ndarray | None,
                        default: float) -> float | np.ndarray:
    """A ``reset(target_return=...)`` argument as a float or a 1-D array (``None``: ``default``)."""
    if target_return is None:
        return float(default)
    target = np.asarray(target_return, dtype=np.float64)
    if target.ndim > 1 or not np.all(np.isfinite(target)):
        raise ValueError(f"target_return must be a finite number or 1-D array, got {target_return!r}")
    return float(target) if target.ndim == 0 else target


def targets_for(target: float | np.ndarray, n_envs: int) -> np.ndarray:
    """One target return per environment: a float broadcast, or an array that must have ``n_envs`` entries."""
    target = np.asarray(target, dtype=np.float64)
    if target.ndim == 1 and target.shape != (n_envs,):
        raise ValueError(f"reset() got {target.size} target returns for {n_envs} environments")
    return np.broadcast_to(target, (n_envs,))
