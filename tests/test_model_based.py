"""Model-based (LQG) demonstrations on the linear training tasks."""

from __future__ import annotations

import numpy as np
import pytest

from dtpolicy.data.model_based import collect_model_based, model_based_trajectories
from dtpolicy.data.offline import OfflineDataset
from dtpolicy.recipes import recipe_trajectories


def test_collection_is_paired_better_than_ppo_and_resumable(tmp_path):
    meta = collect_model_based("ac4", "datasets", out=tmp_path, task_indices=[0, 3], progress=False)
    assert [e["task_index"] for e in meta["files"]] == [0, 3]
    data = OfflineDataset("datasets", "ac4")
    for entry in meta["files"]:
        lqg = model_based_trajectories(tmp_path, "ac4", entry["task_index"])
        expert = data.trajectories("train", "expert", entry["task_index"])
        assert [t.metadata["env_seed"] for t in lqg] == [t.metadata["env_seed"] for t in expert]
        assert np.mean([t.episode_return for t in lqg]) > np.mean([t.episode_return for t in expert])
        assert lqg[0].metadata["behaviour"] == "lqg" and len(lqg[0]) == len(expert[0])
    path = tmp_path / "ac4" / "lqg" / "train" / "00-lqg.npz"
    stamp = path.stat().st_mtime_ns
    collect_model_based("ac4", "datasets", out=tmp_path, task_indices=[0], progress=False)
    assert path.stat().st_mtime_ns == stamp  # finished files are kept


def test_only_linear_tasks_and_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="linear tasks"):
        collect_model_based("burgers", "datasets", out=tmp_path)
    with pytest.raises(FileNotFoundError, match="python -m dtpolicy.data.model_based"):
        model_based_trajectories(tmp_path, "ac4")


def test_committed_demonstrations_stay_almost_always_inside_the_action_bounds():
    for task in ("he1", "ac4", "cm3"):
        data = OfflineDataset("datasets", task)
        bound = np.asarray(data.metadata["settings"]["action_bound"])
        episodes = model_based_trajectories("datasets", task)
        assert len(episodes) == 30 * 50
        outside = np.abs(np.concatenate([t.actions for t in episodes])) > bound
        assert outside.mean() < 1e-3, task  # cm3's LQG exceeds |u| = 1 on a handful of steps (max 1.04)
        mixed = recipe_trajectories(data, "datasets", task, "train", "expert+lqg")
        assert len(mixed) == 2 * len(episodes)
