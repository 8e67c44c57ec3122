"""Fixed-size rolling context for inference, one row per environment.

Each of the K-step buffers is stored twice back to back (length 2K): writing a
step into slot ``p`` and ``p + K`` keeps the last K steps contiguous at
``[p + 1, p + K]``, so every step costs a few in-place writes and the model
reads a view, never a rebuilt history. Rows reset independently by clearing
their mask.
"""

from __future__ import annotations

import torch


class RollingContext:
    """Ring buffers of normalised (return-to-go, observation, action, timestep) per env."""

    def __init__(self, n_envs: int, context_length: int, obs_dim: int, act_dim: int, device: torch.device) -> None:
        size = 2 * context_length
        self.n_envs = n_envs
        self.context_length = context_length
        self.returns = torch.zeros(n_envs, size, 1, device=device)
        self.observations = torch.zeros(n_envs, size, obs_dim, device=device)
        self.actions = torch.zeros(n_envs, size, act_dim, device=device)
        self.timesteps = torch.zeros(n_envs, size, dtype=torch.long, device=device)
        self.mask = torch.zeros(n_envs, size, dtype=torch.bool, device=device)
        self._slot = -1

    def clear(self, rows: torch.Tensor | slice = slice(None)) -> None:
        """Forget the history of the given rows (episode start)."""
        self.mask[rows] = False

    def push(self, returns: torch.Tensor, observations: torch.Tensor, timesteps: torch.Tensor) -> None:
        """Append one step for every row; its action slot is zero until :meth:`set_last_action`."""
        self._slot = (self._slot + 1) % self.context_length
        for slot in (self._slot, self._slot + self.context_length):
            self.returns[:, slot, 0] = returns
            self.observations[:, slot] = observations
            self.actions[:, slot] = 0.0
            self.timesteps[:, slot] = timesteps
            self.mask[:, slot] = True

    def set_last_action(self, actions: torch.Tensor) -> None:
        """Record the (normalised) action taken at the newest step."""
        self.actions[:, self._slot] = actions
        self.actions[:, self._slot + self.context_length] = actions

    def window(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Views of the last K steps, oldest first: (returns, observations, actions, timesteps, mask)."""
        if self._slot < 0:
            raise RuntimeError("the context is empty")
        window = slice(self._slot + 1, self._slot + 1 + self.context_length)
        return (
            self.returns[:, window],
            self.observations[:, window],
            self.actions[:, window],
            self.timesteps[:, window],
            self.mask[:, window],
        )
