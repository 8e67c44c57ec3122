"""Running a policy in an environment and recording what happened."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from .trajectory import Trajectory


class Controller(Protocol):
    """Anything that acts like a DTPolicy: ``reset()`` then ``act(obs, reward)`` per step."""

    def reset(self) -> None: ...

    def act(self, obs: np.ndarray, reward: float | None = None) -> np.ndarray: ...


class FunctionController:
    """Wraps a memoryless ``obs -> action`` function as a :class:`Controller`."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def reset(self) -> None:
        """Nothing to forget."""

    def act(self, obs: np.ndarray, reward: float | None = None) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=np.float64)


def run_episode(env: gym.Env, controller: Controller, seed: int | None = None,
                reset_kwargs: dict[str, Any] | None = None) -> Trajectory:
    """One episode from ``env.reset(seed=seed)``; its metadata holds the seed and whether it diverged."""
    obs, _ = env.reset(seed=seed)
    controller.reset(**(reset_kwargs or {}))
    observations, actions, rewards = [], [], []
    reward, info = None, {}
    while True:
        action = controller.act(obs, reward)
        observations.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    return Trajectory(np.array(observations), np.array(actions), np.array(rewards),
                      metadata={"seed": seed, "diverged": bool(info.get("diverged", False))})


def rollout(env: gym.Env, controller: Controller, n_episodes: int, seed: int = 0,
            reset_kwargs: dict[str, Any] | None = None) -> list[Trajectory]:
    """Run ``n_episodes`` episodes (seeds ``seed, seed+1, ...``) and return them as trajectories."""
    return [run_episode(env, controller, seed + episode, reset_kwargs) for episode in range(n_episodes)]


def mean_return(trajectories: list[Trajectory]) -> float:
    """Average episode return."""
    return float(np.mean([t.episode_return for t in trajectories]))
