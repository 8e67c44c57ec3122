"""Model-based demonstrations: the finite-horizon LQG controller on each training task of a linear family.

The PPO demonstrators of the main datasets are memoryless (static output
feedback), so a policy that imitates them stops where they stop. LQG knows
each training task's model and filters the whole history; its episodes show
what a history-aware controller does on the same tasks. A DT trained on them
never sees a test task's model, so scoring it on the test tasks is a fair
zero-shot evaluation.

``python -m dtpolicy.data.model_based ac4 cm3`` writes, per task::

    <root>/<task>/lqg/metadata.json           settings, per-task returns, file index
    <root>/<task>/lqg/train/NN-lqg.npz        one file per training task, role "train"

Every episode runs on the simulator seed of the matching episode of the PPO expert's
``data/train/NN-expert.npz`` (paired). The files use :mod:`dtpolicy.data.storage`
(npz + JSON, no pickle). Load them with :func:`model_based_trajectories`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.tasks import canonical_task
from ..trajectory import Trajectory
from .storage import load_trajectories, save_trajectories

FORMAT = "dtpolicy-model-based-demonstrations-v1"
SUBDIR = "lqg"
BEHAVIOUR = "lqg"
LINEAR_TASKS = ("he1", "ac4", "cm3")
#: design-model regularisation per task: he1's exact optimum drives |u| to ~1e6 (see
#: ``LinearModel.regularized``); with Q + 1e-3 I its actions stay inside the action bounds at a return of ~-2.9
STATE_PENALTY = {"he1": 1e-3}


def _paths(root: str | os.PathLike, task: str) -> tuple[Path, Path]:
    folder = Path(root) / canonical_task(task) / SUBDIR
    return folder, folder / "metadata.json"


def collect_model_based(task: str, root: str | os.PathLike = "datasets", split: str = "train",
                        progress: bool = True, out: str | os.PathLike | None = None,
                        task_indices: list[int] | None = None) -> dict[str, Any]:
    """Run finite-horizon LQG on every task of ``split`` with the PPO expert's simulator seeds (resumable).

    Args:
        task: a linear task family (he1, ac4, cm3).
        root: the dataset root holding ``<task>/`` (the PPO data whose seeds are reused).
        split: which tasks.
        progress: a tqdm bar.
        out: root to write ``<task>/lqg/`` under (default ``root``).
        task_indices: only these tasks of the split (default all).

    Returns the metadata written to ``<out>/<task>/lqg/metadata.json``.
    """
    from tqdm.auto import tqdm

    from ..behaviour.rollout import run_batch
    from ..behaviour.vec_env import batched_env
    from ..envs import make
    from ..references import FiniteHorizonLQG
    from ..references.linear_model import LinearModel
    from .offline import OfflineDataset

    task = canonical_task(task)
    if task not in LINEAR_TASKS:
        raise ValueError(f"model-based (LQG) demonstrations exist for the linear tasks {LINEAR_TASKS}, not {task!r}")
    data = OfflineDataset(root, task)
    folder, meta_path = _paths(out if out is not None else root, task)
    entries = []
    start = time.perf_counter()
    specs = [s for s in data.specs(split) if task_indices is None or s.index in task_indices]
    for spec in tqdm(specs, desc=f"{task} lqg", disable=not progress, unit="task"):
        rel = f"{split}/{spec.index:02d}-{BEHAVIOUR}.npz"
        path = folder / rel
        if not path.is_file():
            expert = data.trajectories(split, "expert", spec.index)
            seeds = [int(t.metadata["env_seed"]) for t in expert]
            model = LinearModel.from_controlgym(make(task, params=spec))
            controller = FiniteHorizonLQG(model.regularized(state_penalty=STATE_PENALTY.get(task, 0.0)))
            batch = run_batch(batched_env(task, [spec] * len(seeds), divergence_threshold=1e10), controller,
                              seed=seeds)
            if batch.n_diverged:
                raise RuntimeError(f"{spec.name}: {batch.n_diverged} LQG episodes diverged")
            metas = [{"task": task, "split": split, "task_index": spec.index, "task_spec": spec.to_dict(),
                      "behaviour": BEHAVIOUR, "policy": "finite-horizon LQG on the task's model",
                      "role": split, "env_seed": seed, "episode": i, "paired_with": f"data/{split}/"
                      f"{spec.index:02d}-expert.npz"} for i, seed in enumerate(seeds)]
            trajs = batch.trajectories(metas, float32=True)
            save_trajectories(path, trajs, {"task": task, "split": split, "task_index": spec.index,
                                            "behaviour": BEHAVIOUR, "mean_return":
                                                float(np.mean([t.episode_return for t in trajs]))})
        episodes = load_trajectories(path)
        expert_mean = float(np.mean([t.episode_return for t in data.trajectories(split, "expert", spec.index)]))
        entries.append({"task_index": spec.index, "path": rel, "n_episodes": len(episodes),
                        "mean_return": float(np.mean([t.episode_return for t in episodes])),
                        "expert_mean_return": expert_mean})
    meta = {"format": FORMAT, "task": task, "behaviour": BEHAVIOUR, "split": split,
            "controller": "dtpolicy.references.FiniteHorizonLQG (Kalman one-step predictor + finite-horizon "
                          "LQR on the task's true model, Q + state_penalty I in the design)",
            "design_state_penalty": STATE_PENALTY.get(task, 0.0),
            "seeds": "the simulator seeds of the PPO expert's episodes on the same task (paired)",
            "files": entries, "wall_time": time.perf_counter() - start}
    folder.mkdir(parents=True, exist_ok=True)
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def model_based_trajectories(root: str | os.PathLike, task: str, task_index: int | None = None) -> list[Trajectory]:
    """The LQG demonstrations of ``task`` (all training tasks, or one)."""
    folder, meta_path = _paths(root, task)
    if not meta_path.is_file():
        raise FileNotFoundError(f"no model-based demonstrations in {folder}; run "
                                f"`python -m dtpolicy.data.model_based {task}`")
    meta = json.loads(meta_path.read_text())
    out: list[Trajectory] = []
    for entry in meta["files"]:
        if task_index is None or entry["task_index"] == task_index:
            out.extend(load_trajectories(folder / entry["path"]))
    if not out:
        raise LookupError(f"no model-based demonstrations for {task} task {task_index}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+", choices=LINEAR_TASKS)
    parser.add_argument("--root", default="datasets")
    args = parser.parse_args(argv)
    for task in args.tasks:
        meta = collect_model_based(task, args.root)
        lqg = np.mean([e["mean_return"] for e in meta["files"]])
        expert = np.mean([e["expert_mean_return"] for e in meta["files"]])
        print(f"{task}: LQG mean return {lqg:.5g} vs PPO expert {expert:.5g} over {len(meta['files'])} tasks "
              f"({meta['wall_time']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
