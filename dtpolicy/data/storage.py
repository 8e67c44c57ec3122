"""One file of episodes: ``.npz`` arrays plus JSON metadata, loadable without pickle.

Layout of a file (all arrays, ``np.load(..., allow_pickle=False)`` reads it):

* ``observations`` (N, T_max, obs_dim) float64, zero-padded after each episode's end
* ``actions`` (N, T_max, act_dim) float64
* ``rewards`` (N, T_max) float64
* ``lengths`` (N,) int64
* ``metadata`` 0-d unicode string: JSON ``{"file": {...}, "episodes": [{...}, ...]}``
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..trajectory import Trajectory

FORMAT = "dtpolicy-episodes-v1"


class DatasetError(ValueError):
    """A dataset file is malformed."""


def save_trajectories(path: str | os.PathLike, trajectories: Sequence[Trajectory],
                      metadata: dict[str, Any] | None = None) -> Path:
    """Write episodes to ``path`` (``.npz``) atomically; metadata must be JSON-serialisable."""
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("save_trajectories needs at least one Trajectory")
    obs_dim, act_dim = trajectories[0].obs_dim, trajectories[0].act_dim
    if any(t.obs_dim != obs_dim or t.act_dim != act_dim for t in trajectories):
        raise ValueError("all trajectories in one file must share obs_dim and act_dim")
    n, t_max = len(trajectories), max(len(t) for t in trajectories)
    obs = np.zeros((n, t_max, obs_dim))
    act = np.zeros((n, t_max, act_dim))
    rew = np.zeros((n, t_max))
    for i, traj in enumerate(trajectories):
        obs[i, : len(traj)], act[i, : len(traj)], rew[i, : len(traj)] = traj.observations, traj.actions, traj.rewards
    meta = json.dumps({"format": FORMAT, "file": metadata or {}, "episodes": [t.metadata for t in trajectories]})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez_compressed(tmp, observations=obs, actions=act, rewards=rew,
                        lengths=np.array([len(t) for t in trajectories], dtype=np.int64), metadata=np.array(meta))
    os.replace(tmp, path)
    return path


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The file-level metadata of an episodes file."""
    with np.load(path, allow_pickle=False) as data:
        return _metadata(data, path)["file"]


def _metadata(data: Any, path: str | os.PathLike) -> dict[str, Any]:
    if "metadata" not in data.files:
        raise DatasetError(f"{path} has no metadata entry: not a dtpolicy episodes file")
    meta = json.loads(str(data["metadata"]))
    if meta.get("format") != FORMAT:
        raise DatasetError(f"{path} has format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def load_trajectories(path: str | os.PathLike) -> list[Trajectory]:
    """Read the episodes written by :func:`save_trajectories` (each carries its own metadata)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no episodes file {path}")
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise DatasetError(f"{path} is not a readable npz file: {exc}") from exc
    with data:
        missing = {"observations", "actions", "rewards", "lengths", "metadata"} - set(data.files)
        if missing:
            raise DatasetError(f"{path} lacks arrays {sorted(missing)}")
        meta = _metadata(data, path)
        lengths = data["lengths"]
        obs, act, rew = data["observations"], data["actions"], data["rewards"]
        if not (len(lengths) == len(obs) == len(act) == len(rew) == len(meta["episodes"])):
            raise DatasetError(f"{path}: arrays and metadata disagree on the number of episodes")
        file_meta = meta["file"]
        return [
            Trajectory(obs[i, :n], act[i, :n], rew[i, :n], metadata={**file_meta, **meta["episodes"][i]})
            for i, n in enumerate(lengths)
        ]
