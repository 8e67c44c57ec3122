"""Single-task datasets (the paper's Table I): episodes of the base expert and medium PPO on the nominal system.

``python -m dtpolicy.data.single he1 ac4 cm3 cdr burgers`` writes, for each task, ``<root>/<task>/single/``::

    metadata.json            settings, the task spec, behaviours, reference returns, file index
    train-expert.npz         training episodes of the base expert   (role "train")
    train-medium.npz         training episodes of the base medium   (role "train", the same simulator seeds)
    reference-expert.npz     reference episodes (role "reference"): expert, medium and zero control all run on
    reference-medium.npz     the same simulator seeds, recorded per episode as ``env_seed``; a learned policy is
    reference-zero.npz       scored on those seeds (:func:`~dtpolicy.evaluation.run_seeded_episodes`)

The single task is :func:`~dtpolicy.envs.tasks.nominal_spec`: the unperturbed COMPleib system for he1 / ac4 / cm3,
and the paper's single-task PDE parameters for CDR (nu 1e-2, c 0.1, zeta 0, phi 0.1) and Burgers (nu 1e-2,
phi 0.125). The behaviours are the multi-task dataset's ``policies/base-expert`` and ``policies/base-medium``
(trained on the 30 training tasks around the nominal system), run deterministically like the existing data.
The files use :mod:`dtpolicy.data.storage` (npz + JSON, no pickle) and the episode metadata of
:mod:`dtpolicy.data.collect`. The sub-folder is invisible to :class:`~dtpolicy.data.offline.OfflineDataset`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.tasks import TaskSpec, canonical_task, nominal_spec
from ..trajectory import Trajectory
from .storage import load_trajectories, save_trajectories

__all__ = ["SINGLE_FORMAT", "SingleConfig", "SingleTaskDataset", "collect_single"]

SINGLE_FORMAT = "dtpolicy-single-task-dataset-v1"
SUBDIR = "single"
BEHAVIOURS = {"expert": "base-expert", "medium": "base-medium"}


@dataclass
class SingleConfig:
    """Settings of a single-task collection (recorded in ``metadata.json``; a mismatch refuses to overwrite).

    Attributes:
        seed: master seed of the simulator seeds (through :func:`dtpolicy.behaviour.ppo.seed_for`).
        train_episodes: training episodes per behaviour (expert, medium).
        reference_episodes: reference episodes per behaviour (expert, medium, zero), shared seeds.
        deterministic: act with the behaviour policies' mean actions (as the multi-task data).
        divergence_threshold: ``max|x|`` above which an episode counts as diverged (dropped and replaced).
        max_retries: rounds of replacing diverged episodes before failing.
    """

    seed: int = 0
    train_episodes: int = 50
    reference_episodes: int = 50
    deterministic: bool = True
    divergence_threshold: float = 1e10
    max_retries: int = 3


def _seed(cfg: SingleConfig, task: str, role: str) -> int:
    from ..behaviour.ppo import seed_for

    return seed_for(cfg.seed, task, "single", role)


def _episodes(task: str, spec: TaskSpec, controller: Any, n: int, seed: int, cfg: SingleConfig,
              meta: dict[str, Any]) -> tuple[list[Trajectory], int]:
    """``n`` non-diverged episodes (diverged ones are replaced with fresh seeds, at most ``max_retries`` times)."""
    from ..behaviour.rollout import run_batch
    from ..behaviour.vec_env import batched_env

    out: list[Trajectory] = []
    dropped = 0
    attempt = 0
    while len(out) < n:
        if attempt > cfg.max_retries:
            raise RuntimeError(f"{spec.name}: {dropped} episodes diverged; only {len(out)} of {n} usable")
        need = n - len(out)
        seeds: int | list[int] = seed if attempt == 0 else [
            int(s) for s in np.random.SeedSequence(seed, spawn_key=(attempt,)).generate_state(need, dtype=np.uint64)]
        batch = run_batch(batched_env(task, [spec] * need, divergence_threshold=cfg.divergence_threshold),
                          controller, seed=seeds)
        rows = [{**meta, "env_seed": batch.row_seeds[k] if batch.row_seeds else None} for k in range(need)]
        out.extend(batch.trajectories(rows, float32=True))
        dropped += batch.n_diverged
        attempt += 1
    for i, t in enumerate(out):
        t.metadata["episode"] = i
    return out, dropped


def _stats(returns: list[float]) -> dict[str, Any]:
    r = np.asarray(returns, dtype=float)
    return {"mean": float(r.mean()), "se": float(r.std(ddof=1) / math.sqrt(len(r))) if len(r) > 1 else None,
            "n": len(r)}


def collect_single(task: str, root: str | os.PathLike = "datasets", config: SingleConfig | None = None,
                   progress: bool = True) -> dict[str, Any]:
    """Write (or, when it is complete with the same settings, just read) ``root/task/single/``.

    Needs the multi-task dataset's ``policies/base-expert`` and ``policies/base-medium``. Returns the metadata.
    """
    import torch

    from ..behaviour.policy import BehaviourPolicy
    from ..behaviour.settings import action_bound
    from ..references import ZeroController

    task = canonical_task(task)
    cfg = config or SingleConfig()
    folder = Path(root) / task / SUBDIR
    meta_path = folder / "metadata.json"
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text())
        if meta.get("settings") != asdict(cfg):
            raise ValueError(f"{folder} was collected with {meta.get('settings')}, not {asdict(cfg)}; "
                             "remove it or use the same settings")
        return meta
    torch.set_num_threads(1)
    spec = nominal_spec(task)
    policies = Path(root) / task / "policies"
    t_all = time.perf_counter()
    files: dict[str, Any] = {}
    bound = action_bound(task)
    for role, n, behaviours in (("train", cfg.train_episodes, ("expert", "medium")),
                                ("reference", cfg.reference_episodes, ("expert", "medium", "zero"))):
        seed = _seed(cfg, task, role)  # shared by every behaviour of the role: paired episodes
        for behaviour in behaviours:
            t0 = time.perf_counter()
            if behaviour == "zero":
                controller, name = ZeroController(len(bound)), "zero"
            else:
                name = BEHAVIOURS[behaviour]
                controller = BehaviourPolicy.load(policies / name, deterministic=cfg.deterministic,
                                                  seed=_seed(cfg, task, f"noise-{role}-{behaviour}"))
            meta = {"task": task, "split": spec.split, "task_index": spec.index, "task_spec": spec.to_dict(),
                    "behaviour": behaviour, "policy": name, "deterministic": cfg.deterministic, "role": role}
            trajs, dropped = _episodes(task, spec, controller, n, seed, cfg, meta)
            returns = [t.episode_return for t in trajs]
            rel = f"{role}-{behaviour}.npz"
            file_meta = {**{k: meta[k] for k in ("task", "behaviour", "policy", "deterministic", "role")},
                         "task_spec": spec.to_dict(), "n_episodes": len(trajs), "n_diverged_dropped": dropped,
                         "mean_return": float(np.mean(returns)), "role_returns": {role: _stats(returns)},
                         "precision": "observations and actions rounded to float32",
                         "wall_time": time.perf_counter() - t0}
            save_trajectories(folder / rel, trajs, file_meta)
            files[f"{role}/{behaviour}"] = {"path": rel, "n_episodes": len(trajs), "n_diverged_dropped": dropped,
                                            "policy": name, **_stats(returns), "bytes": (folder / rel).stat().st_size,
                                            "wall_time": file_meta["wall_time"]}
            if progress:
                print(f"{task} single {role} {behaviour}: {len(trajs)} episodes, mean return "
                      f"{np.mean(returns):.4g} ({file_meta['wall_time']:.1f} s)", flush=True)
    refs = {b: files[f"reference/{b}"]["mean"] for b in ("expert", "medium", "zero")}
    refs.update({f"{b}_se": files[f"reference/{b}"]["se"] for b in ("expert", "medium", "zero")})
    meta = {"format": SINGLE_FORMAT, "task": task, "spec": spec.to_dict(), "settings": asdict(cfg),
            "action_bound": bound.tolist(), "behaviours": dict(BEHAVIOURS, zero="zero"), "files": files,
            "reference_returns": {**refs, "episodes": cfg.reference_episodes,
                                  "medium_below_expert": bool(refs["medium"] < refs["expert"])},
            "wall_time": time.perf_counter() - t_all,
            "bytes": int(sum(f["bytes"] for f in files.values()))}
    tmp = meta_path.with_name(".metadata.json.tmp")
    tmp.write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(tmp, meta_path)
    return meta


class SingleTaskDataset:
    """Reader of ``root/task/single/`` (written by :func:`collect_single`)."""

    def __init__(self, root: str | os.PathLike = "datasets", task: str = "he1") -> None:
        self.path = Path(root) / canonical_task(task) / SUBDIR
        meta_path = self.path / "metadata.json"
        if not meta_path.is_file():
            raise FileNotFoundError(f"no single-task dataset at {self.path}; run "
                                    f"`python -m dtpolicy.data.single {task}`")
        self.metadata: dict[str, Any] = json.loads(meta_path.read_text())
        if self.metadata.get("format") != SINGLE_FORMAT:
            raise ValueError(f"{meta_path} has format {self.metadata.get('format')!r}, expected {SINGLE_FORMAT!r}")
        self.task: str = self.metadata["task"]

    @property
    def spec(self) -> TaskSpec:
        """The single task."""
        return TaskSpec.from_dict(self.metadata["spec"])

    @property
    def action_bound(self) -> np.ndarray:
        """``(act_dim,)`` symmetric action bound of the task."""
        return np.asarray(self.metadata["action_bound"], dtype=float)

    def _load(self, role: str, behaviour: str) -> list[Trajectory]:
        entry = self.metadata["files"].get(f"{role}/{behaviour}")
        if entry is None:
            have = sorted(self.metadata["files"])
            raise LookupError(f"no {role} episodes of {behaviour!r} in {self.path}; available: {have}")
        return load_trajectories(self.path / entry["path"])

    def trajectories(self, behaviour: str) -> list[Trajectory]:
        """The training episodes of ``expert`` or ``medium``."""
        return self._load("train", behaviour)

    def reference(self, behaviour: str) -> list[Trajectory]:
        """The reference episodes of ``expert``, ``medium`` or ``zero`` (same simulator seeds for all three)."""
        return self._load("reference", behaviour)

    def reference_seeds(self, n_episodes: int | None = None) -> list[int]:
        """The simulator seeds of the (first ``n_episodes``) reference episodes."""
        seeds = [int(t.metadata["env_seed"]) for t in self.reference("zero")]
        if n_episodes is not None:
            if n_episodes > len(seeds):
                raise ValueError(f"asked for {n_episodes} reference episodes, the dataset has {len(seeds)}")
            seeds = seeds[:n_episodes]
        return seeds

    def reference_returns(self) -> dict[str, Any]:
        """Mean reference returns ``expert``, ``medium``, ``zero`` (and ``*_se``)."""
        return dict(self.metadata["reference_returns"])

    def normalized_score(self, episode_return: float | np.ndarray) -> float | np.ndarray:
        """``(R - medium) / (expert - medium)``: expert = 1, medium = 0."""
        ref = self.reference_returns()
        gap = ref["expert"] - ref["medium"]
        if not (math.isfinite(gap) and gap != 0):
            raise ValueError(f"expert ({ref['expert']}) and medium ({ref['medium']}) returns do not define a scale")
        return (np.asarray(episode_return, dtype=float) - ref["medium"]) / gap

    def __repr__(self) -> str:
        return f"SingleTaskDataset({str(self.path)!r}, task={self.task!r})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="collect the single-task (Table I) datasets")
    parser.add_argument("tasks", nargs="+", help="he1 ac4 cm3 cdr burgers")
    parser.add_argument("--root", default="datasets")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train-episodes", type=int, default=50)
    parser.add_argument("--reference-episodes", type=int, default=50)
    args = parser.parse_args(argv)
    for task in args.tasks:
        cfg = SingleConfig(seed=args.seed, train_episodes=args.train_episodes,
                           reference_episodes=args.reference_episodes)
        meta = collect_single(task, args.root, cfg)
        r = meta["reference_returns"]
        print(f"{task}: reference zero {r['zero']:.4g} medium {r['medium']:.4g} expert {r['expert']:.4g}; "
              f"{meta['bytes'] / 1e6:.2f} MB", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
