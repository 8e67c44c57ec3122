"""Trajectory plots in the style of the paper's figures: observations and actions over time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .trajectory import Trajectory


def plot_trajectories(runs: Mapping[str, Sequence[Trajectory]], path: str | Path, title: str | None = None,
                      max_channels: int = 4) -> Path:
    """Save a figure comparing controllers: one column per controller, rows = observations, actions, reward.

    Args:
        runs: controller name -> its episodes on the same task (mean and 10-90% band are drawn).
        path: image file to write (any matplotlib format, e.g. ``.png``).
        title: figure title.
        max_channels: at most this many observation / action channels are drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("plot_trajectories needs at least one controller's episodes")
    names = list(runs)
    fig, axes = plt.subplots(3, len(names), figsize=(4.2 * len(names), 7.5), squeeze=False, sharex=True)
    for col, name in enumerate(names):
        trajs = list(runs[name])
        if not trajs:
            raise ValueError(f"no episodes for {name!r}")
        length = min(len(t) for t in trajs)
        steps = np.arange(length)
        for row, (label, get) in enumerate((("observation", lambda t: t.observations),
                                            ("action", lambda t: t.actions),
                                            ("reward", lambda t: t.rewards[:, None]))):
            data = np.stack([get(t)[:length] for t in trajs])  # (episodes, T, channels)
            ax = axes[row, col]
            for ch in range(min(data.shape[2], max_channels)):
                mean = data[:, :, ch].mean(0)
                lo, hi = np.percentile(data[:, :, ch], [10, 90], axis=0)
                ax.plot(steps, mean, lw=1.2, label=f"{label} {ch}" if data.shape[2] > 1 else label)
                ax.fill_between(steps, lo, hi, alpha=0.2)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(label)
            if row == 0:
                ret = np.mean([t.episode_return for t in trajs])
                ax.set_title(f"{name}\nmean return {ret:.4g}")
        axes[-1, col].set_xlabel("step")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
