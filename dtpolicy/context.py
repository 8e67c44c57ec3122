"""Fixed-size rolling context for inference, one row per environment.

Each K-step buffer is stored twice back to back (length 2K): writing a step
into slot ``p`` and ``p + K`` keeps the last K steps contiguous at
``[p + 1, p + K]``, so a step costs a few in-place writes and the model reads
a view, never a rebuilt history. Besides the normalised inputs, the buffers
hold each step's finished tokens: a token depends only on its own step, so
only the newest step is embedded, and the backbone is the only per-step cost
that grows with K. Rows reset independently by clearing their mask.
"""

from __future__ import annotations

import torch


class RollingContext:
    """Ring buffers of normalised inputs and their tokens, per environment."""

    def __init__(self, n_envs: int, context_length: int, obs_dim: int, act_dim: int, n_embd: int,
                 device: torch.device) -> None:
        size = 2 * context_length
        self.n_envs = n_envs
        self.context_length = context_length
        self.returns = torch.zeros(n_envs, size, 1, device=device)
        self.observations = torch.zeros(n_envs, size, obs_dim, device=device)
        self.actions = torch.zeros(n_envs, size, act_dim, device=device)
        self.timesteps = torch.zeros(n_envs, size, dtype=torch.long, device=device)
        self.mask = torch.zeros(n_envs, size, dtype=torch.bool, device=device)
        self.tokens = torch.zeros(n_envs, size, 3, n_embd, device=device)
        self._slot = -1

    def clear(self, rows: torch.Tensor | slice = slice(None)) -> None:
        """Forget the history of the given rows (episode start)."""
        self.mask[rows] = False

    def _slots(self) -> tuple[int, int]:
        return self._slot, self._slot + self.context_length

    def push(self, returns: torch.Tensor, observations: torch.Tensor, timesteps: torch.Tensor,
             step_tokens: torch.Tensor) -> None:
        """Append one step per row: (B,) returns, (B, obs_dim) observations, (B,) timesteps and their
        (B, 2, H) return/observation tokens. The action slot stays zero until :meth:`set_last_action`."""
        self._slot = (self._slot + 1) % self.context_length
        for slot in self._slots():
            self.returns[:, slot, 0] = returns
            self.observations[:, slot] = observations
            self.actions[:, slot] = 0.0
            self.timesteps[:, slot] = timesteps
            self.mask[:, slot] = True
            self.tokens[:, slot, :2] = step_tokens
            self.tokens[:, slot, 2] = 0.0

    def set_last_action(self, actions: torch.Tensor, action_tokens: torch.Tensor) -> None:
        """Record the (normalised) action taken at the newest step and its (B, H) token."""
        for slot in self._slots():
            self.actions[:, slot] = actions
            self.tokens[:, slot, 2] = action_tokens

    def _window(self) -> slice:
        if self._slot < 0:
            raise RuntimeError("the context is empty")
        return slice(self._slot + 1, self._slot + 1 + self.context_length)

    def window(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Views of the last K steps, oldest first: (returns, observations, actions, timesteps, mask)."""
        w = self._window()
        return self.returns[:, w], self.observations[:, w], self.actions[:, w], self.timesteps[:, w], self.mask[:, w]

    def token_window(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Views of the last K steps' (B, K, 3, H) tokens and (B, K) mask."""
        w = self._window()
        return self.tokens[:, w], self.mask[:, w]
