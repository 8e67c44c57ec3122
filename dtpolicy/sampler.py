"""Random K-step training windows, laid out exactly like the inference context."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .trajectory import Trajectory


class SegmentSampler:
    """Samples windows that end at a uniformly chosen step of the data.

    A window ending at step ``e`` of a trajectory holds steps
    ``max(0, e-K+1) .. e``, left-padded to K, with returns-to-go
    ``R_t = sum_{tau >= t} r_tau``: the same window the policy builds at step
    ``e`` of an episode prompted with that trajectory's return. Arrays are
    padded once up front, so a batch is a single fancy-indexing gather.
    """

    def __init__(self, trajectories: Sequence[Trajectory], context_length: int) -> None:
        k = context_length
        lengths = np.array([len(t) for t in trajectories])
        width = k - 1 + lengths.max()
        n, obs_dim, act_dim = len(trajectories), trajectories[0].obs_dim, trajectories[0].act_dim
        self.context_length = k
        self.lengths = lengths
        self.observations = np.zeros((n, width, obs_dim), dtype=np.float32)
        self.actions = np.zeros((n, width, act_dim), dtype=np.float32)
        self.returns = np.zeros((n, width, 1), dtype=np.float32)
        self.timesteps = np.zeros((n, width), dtype=np.int64)
        self.mask = np.zeros((n, width), dtype=bool)
        for i, traj in enumerate(trajectories):
            steps = slice(k - 1, k - 1 + len(traj))
            self.observations[i, steps] = traj.observations
            self.actions[i, steps] = traj.actions
            self.returns[i, steps, 0] = traj.returns_to_go()
            self.timesteps[i, steps] = np.arange(len(traj))
            self.mask[i, steps] = True
        # every (trajectory, end step) pair is equally likely
        self._traj_of = np.repeat(np.arange(n), lengths)
        self._end_of = np.concatenate([np.arange(length) for length in lengths])

    def __len__(self) -> int:
        return len(self._traj_of)

    def window(self, traj: np.ndarray, end: np.ndarray) -> dict[str, torch.Tensor]:
        """Raw (unnormalised) windows ending at steps ``end`` of trajectories ``traj``."""
        cols = end[:, None] + np.arange(self.context_length)[None]  # padded index of step e-K+1+j
        rows = traj[:, None]
        return {
            "returns_to_go": torch.from_numpy(self.returns[rows, cols]),
            "observations": torch.from_numpy(self.observations[rows, cols]),
            "actions": torch.from_numpy(self.actions[rows, cols]),
            "timesteps": torch.from_numpy(self.timesteps[rows, cols]),
            "mask": torch.from_numpy(self.mask[rows, cols]),
        }

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """A batch of random windows."""
        pick = rng.integers(0, len(self), size=batch_size)
        return self.window(self._traj_of[pick], self._end_of[pick])
