"""A scalar linear-quadratic control task: small, fast, and with a task family.

``x' = a x + b u + w``, observed as ``y = x + v``; reward ``-(x^2 + r u^2)``.
Flipping the sign of ``b`` gives a task on which a controller trained for the
other sign pushes the wrong way: the smallest setting in which k-shot
adaptation visibly matters. Used by the example and the tests.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from scipy.linalg import solve_discrete_are


class ScalarLinearEnv(gym.Env):
    """Scalar linear system with noisy state observation and a fixed horizon (reported as truncation).

    Args:
        a, b: dynamics ``x' = a x + b u + w``.
        control_cost: ``r`` in the reward ``-(x^2 + r u^2)``.
        process_noise, observation_noise: standard deviations of ``w`` and ``v``.
        init_std: standard deviation of ``x_0``.
        horizon: steps per episode.
    """

    metadata = {"render_modes": []}

    def __init__(self, a: float = 1.05, b: float = 0.5, control_cost: float = 0.1, process_noise: float = 0.05,
                 observation_noise: float = 0.05, init_std: float = 1.0, horizon: int = 50) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if min(control_cost, process_noise, observation_noise, init_std) < 0:
            raise ValueError("control_cost and the noise levels must be >= 0")
        self.a, self.b, self.control_cost = float(a), float(b), float(control_cost)
        self.process_noise, self.observation_noise, self.init_std = process_noise, observation_noise, init_std
        self.horizon = horizon
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float64)
        self._x = 0.0
        self._t = 0

    def _observe(self) -> np.ndarray:
        return np.array([self._x + self.observation_noise * self.np_random.standard_normal()])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x = self.init_std * self.np_random.standard_normal()
        self._t = 0
        return self._observe(), {}

    def step(self, action):
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (1,):
            raise ValueError(f"expected an action of shape (1,), got {np.shape(action)}")
        u = float(np.clip(u[0], self.action_space.low[0], self.action_space.high[0]))
        reward = -(self._x**2 + self.control_cost * u**2)
        self._x = self.a * self._x + self.b * u + self.process_noise * self.np_random.standard_normal()
        self._t += 1
        return self._observe(), float(reward), False, self._t >= self.horizon, {}


def linear_feedback_gain(a: float, b: float, control_cost: float) -> float:
    """The infinite-horizon LQR gain ``k`` (``u = -k x``) of the scalar system."""
    p = solve_discrete_are(np.array([[a]]), np.array([[b]]), np.array([[1.0]]), np.array([[control_cost]]))[0, 0]
    return float(a * b * p / (control_cost + b * b * p))
