"""The do-nothing controller."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["ZeroController"]


class ZeroController:
    """Always returns zeros.

    Args:
        n_action: action dimension, or anything with an ``n_action`` attribute (a ``LinearModel``, a raw
            controlgym env) or an ``action_space`` (a gymnasium env).
    """

    supports_batch = True
    """``act`` takes ``(n_envs, p)`` batches."""

    def __init__(self, n_action: int | Any) -> None:
        if isinstance(n_action, (int, np.integer)):
            self.n_action = int(n_action)
        elif hasattr(n_action, "n_action"):
            self.n_action = int(n_action.n_action)
        else:
            self.n_action = int(n_action.action_space.shape[0])

    def reset(self, target_return: float | Sequence[float] | np.ndarray | None = None) -> None:
        """Start an episode (nothing to remember)."""

    def act(self, obs: np.ndarray, reward: float | np.ndarray | None = None) -> np.ndarray:
        """Zeros of shape ``(n_action,)``, or ``(n_envs, n_action)`` for a batch of observations."""
        obs = np.asarray(obs)
        shape = (obs.shape[0], self.n_action) if obs.ndim == 2 else (self.n_action,)
        return np.zeros(shape)
