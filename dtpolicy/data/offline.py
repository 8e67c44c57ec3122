"""Reading the offline datasets written by ``dtpolicy collect`` (:mod:`dtpolicy.data.collect`).

Layout of ``<root>/<task>/`` (a Hugging Face Hub dataset repository)::

    README.md                          dataset card (YAML front matter)
    metadata.json                      settings, task specs of every split, behaviour policies, reference returns
    references.json                    zero-control and LQG / LQ-tracking ceilings per task (intermediate)
    data/<split>/<NN>-<behaviour>.npz  episodes of task NN of the split (dtpolicy.data.storage format)
    policies/<name>/                   behaviour policies (config.json + model.safetensors)

Behaviours: ``expert`` (the per-task fine-tuned PPO), ``medium`` (the early-stopped base PPO) on every task;
``zero`` (zero control) on the test tasks. A test task's expert file starts with the k-shot demonstrations
(``metadata["role"] == "demo"``); the rest (``"reference"``) estimate the reference returns.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from ..envs import TaskSpec
from ..trajectory import Trajectory
from .storage import load_trajectories

__all__ = ["DATASET_FORMAT", "OfflineDataset", "episode_path"]

DATASET_FORMAT = "dtpolicy-offline-dataset-v1"
SPLITS = ("train", "test_in", "test_out")


def episode_path(split: str, task_index: int, behaviour: str) -> str:
    """Relative path of an episodes file: ``data/<split>/<NN>-<behaviour>.npz``."""
    return f"data/{split}/{int(task_index):02d}-{behaviour}.npz"


class OfflineDataset:
    """One task's offline dataset.

    Args:
        root: the folder holding one sub-folder per task (default layout: ``datasets/``).
        task: the task name (``he1``, ``ac4``, ``cm3``, ``cdr``, ``burgers``).

    Attributes:
        path: ``root / task``.
        metadata: the parsed ``metadata.json``.
    """

    def __init__(self, root: str | os.PathLike = "datasets", task: str = "he1") -> None:
        self.path = Path(root) / task
        meta_path = self.path / "metadata.json"
        if not meta_path.is_file():
            raise FileNotFoundError(f"no dataset at {self.path} (missing metadata.json); run `dtpolicy collect {task}`")
        self.metadata: dict[str, Any] = json.loads(meta_path.read_text())
        if self.metadata.get("format") != DATASET_FORMAT:
            raise ValueError(f"{meta_path} has format {self.metadata.get('format')!r}, expected {DATASET_FORMAT!r}")
        self.task = self.metadata["task"]

    # ------------------------------------------------------------------ specs and policies
    def specs(self, split: str) -> list[TaskSpec]:
        """The task specs of ``split`` (``train``, ``test_in``, ``test_out`` or ``nominal``)."""
        splits = self.metadata["splits"]
        if split not in splits:
            raise ValueError(f"unknown split {split!r}; the dataset has {sorted(splits)}")
        return [TaskSpec.from_dict(d) for d in splits[split]]

    @property
    def behaviours(self) -> dict[str, dict[str, Any]]:
        """Every behaviour policy's info (name -> returns, training steps, ...)."""
        return self.metadata["behaviours"]

    def policy_name(self, split: str, task_index: int, behaviour: str) -> str | None:
        """Name of the policy that generated ``behaviour`` on a task (``None`` for zero control)."""
        if behaviour == "expert":
            return f"{split}-{int(task_index):02d}-expert"
        if behaviour == "medium":
            return "base-medium"
        return None

    def policy(self, name: str, deterministic: bool | None = None, seed: int | None = None) -> Any:
        """Load a behaviour policy (e.g. ``"base-expert"``, ``"test_in-03-expert"``).

        ``deterministic`` defaults to the mode the data was collected with.
        """
        from ..behaviour.policy import BehaviourPolicy

        if deterministic is None:
            deterministic = bool(self.metadata["settings"]["deterministic"])
        return BehaviourPolicy.load(self.path / "policies" / name, deterministic=deterministic, seed=seed)

    # ------------------------------------------------------------------ episodes
    def files(self, split: str, behaviour: str | None = None, task_index: int | None = None) -> list[Path]:
        """Episode files of a split, optionally restricted to one behaviour and/or task."""
        entries = self.metadata["files"].get(split)
        if entries is None:
            raise ValueError(f"unknown split {split!r}; the dataset has {sorted(self.metadata['files'])}")
        out = []
        for e in entries:
            if behaviour is not None and e["behaviour"] != behaviour:
                continue
            if task_index is not None and e["task_index"] != int(task_index):
                continue
            out.append(self.path / e["path"])
        return out

    def trajectories(self, split: str, behaviour: str, task_index: int | None = None) -> list[Trajectory]:
        """The episodes of ``behaviour`` on one task of ``split`` (all tasks when ``task_index`` is None).

        Each trajectory's metadata names its task spec (``task_spec``), behaviour and policy.
        """
        files = self.files(split, behaviour, task_index)
        if not files:
            raise LookupError(f"no {behaviour!r} episodes for split {split!r}"
                              + ("" if task_index is None else f", task {task_index}"))
        out: list[Trajectory] = []
        for f in files:
            out.extend(load_trajectories(f))
        return out

    def demonstrations(self, split: str, task_index: int, k: int | None = None) -> list[Trajectory]:
        """The k-shot expert demonstrations of a test task (all of them when ``k`` is None)."""
        demos = [t for t in self.trajectories(split, "expert", task_index) if t.metadata.get("role") == "demo"]
        if k is not None:
            if k > len(demos):
                raise ValueError(f"asked for {k} demonstrations, the dataset has {len(demos)}")
            demos = demos[:k]
        return demos

    # ------------------------------------------------------------------ reference returns
    def reference_returns(self, split: str) -> list[dict[str, Any]]:
        """Per task of ``split``: mean returns ``expert``, ``medium``, ``zero``, ``ceiling`` (None where absent).

        ``ceiling`` is the LQG expected return (linear tasks), LQ tracking's measured mean (CDR) or None
        (Burgers); ``ceiling_kind`` says which. Test splits: expert/medium/zero are means over the reference
        episodes (same simulator seeds for every behaviour); train: over the stored episodes (expert, medium) and
        over unstored zero-control episodes.
        """
        refs = self.metadata["reference_returns"]
        if split not in refs:
            raise ValueError(f"no reference returns for split {split!r}; available: {sorted(refs)}")
        return [dict(r) for r in refs[split]]

    def normalized_score(self, split: str, task_index: int, episode_return: float) -> float:
        """``(R - medium) / (expert - medium)`` for the task: the expert scores 1, the medium policy 0."""
        ref = self.reference_returns(split)[int(task_index)]
        expert, medium = ref["expert"], ref["medium"]
        gap = expert - medium
        if not (math.isfinite(gap) and gap != 0):
            raise ValueError(f"{split} task {task_index}: expert ({expert}) and medium ({medium}) returns do not "
                             "define a scale")
        return float((episode_return - medium) / gap)

    def __repr__(self) -> str:
        return f"OfflineDataset({str(self.path)!r}, task={self.task!r})"
