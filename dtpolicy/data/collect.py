"""``dtpolicy collect``: train the PPO demonstrators of a task and write its offline dataset.

Pipeline for one task (every unit is written atomically and skipped when it already exists, so an interrupted run
continues where it stopped):

1. **base** -- one PPO on the 30 training tasks (rows of the batched simulator cycle through them). The actor is
   snapshotted every ``snapshot_every`` rollouts; every snapshot and zero control are scored on the same seeded
   episodes of the training tasks. *expert* = the best snapshot of the last quarter of training ("converged");
   *medium* = the snapshot before it whose return is closest to ``zero + medium_fraction * (expert - zero)``.
   Writes ``policies/base-expert``, ``policies/base-medium``, ``policies/base-ppo`` (actor + critic + reward
   statistics, safetensors) and ``policies/training.json`` (the snapshot curve and the selection).
2. **fine-tune** -- for each of the 48 tasks (30 train + 9 test_in + 9 test_out) PPO continues from the base
   agent on that task alone for ``finetune_steps``; the per-task expert is the fine-tuned actor unless the base
   expert scores higher on seeded selection episodes of that task (then the base weights are kept, recorded as
   ``selected: "base"``). Writes ``policies/<split>-<NN>-expert``.
3. **episodes** -- ``data/<split>/<NN>-<behaviour>.npz``: train tasks get ``train_episodes`` expert and medium
   episodes; test tasks ``test_demos + test_episodes`` expert episodes (the first ``test_demos`` are the k-shot
   demonstrations, role ``demo``), ``test_episodes`` medium and zero-control episodes (role ``reference``; the
   reference episodes of all behaviours share simulator seeds). Diverged episodes are dropped, counted and
   replaced by fresh ones (at most ``max_retries`` times, then the run fails).
4. **references** -- ``references.json``: LQG expected return (linear tasks, analytic), LQ tracking's measured
   mean (CDR), none (Burgers), and zero control on the training tasks.
5. ``metadata.json`` and ``README.md`` are rebuilt from the units.

Data are collected with the policies' *deterministic* (mean) actions by default: PPO's state-independent
exploration noise, still 5-13 % of the action bound after training, costs more than the whole gap between
medium and expert on ac4 (stochastic returns there are no better than zero control), and the reference returns
(expert = 1, medium = 0) are those of the same deterministic behaviour. ``--stochastic`` switches both.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..envs import TASKS, TaskSpec, task_family
from ..envs.tasks import LINEAR_TASKS, SETTINGS, canonical_task
from .offline import DATASET_FORMAT, episode_path
from .storage import read_metadata, save_trajectories

__all__ = ["CollectConfig", "DivergedEpisodesError", "collect", "default_config", "register"]

SPLITS = ("train", "test_in", "test_out")


class DivergedEpisodesError(RuntimeError):
    """Too many episodes of a unit diverged to fill it."""


def _ppo_defaults(task: str) -> dict[str, Any]:
    """Default PPO settings of a task (see docs/datasets.md for the evidence behind them)."""
    base: dict[str, Any] = {"n_envs": 64, "batch_size": 800, "n_epochs": 10, "learning_rate": 3e-4, "gamma": 0.95,
                            "gae_lambda": 0.95, "log_std_init": -2.0, "net_arch": (64, 64), "activation": "tanh",
                            "total_steps": 204_800, "snapshot_every": 1, "finetune_steps": 19_200,
                            "finetune_learning_rate": 3e-4, "finetune_n_envs": 32}
    if task == "cdr":
        base.update(total_steps=409_600, snapshot_every=2, finetune_steps=25_600)
    if task == "burgers":
        base.update(total_steps=512_000, snapshot_every=4, finetune_steps=25_600)
    return base


def _collect_defaults(task: str) -> dict[str, Any]:
    """Default episode counts of a task: PDE episodes are 4x larger (16 numbers x 100 steps), their returns
    less heavy-tailed (the linear tasks' Gaussian initial state dominates their spread), and Burgers is slow."""
    if task in LINEAR_TASKS:
        return {"train_episodes": 50, "test_demos": 10, "test_episodes": 50, "select_episodes": 4,
                "finetune_select_episodes": 32}
    return {"train_episodes": 40, "test_demos": 10, "test_episodes": 20, "select_episodes": 2,
            "finetune_select_episodes": 16}


@dataclass
class CollectConfig:
    """Settings of one task's collection (all recorded in ``metadata.json``).

    Attributes:
        task: task name.
        seed: master seed of PPO, selection and episode seeds.
        family_seed: seed of :func:`~dtpolicy.envs.task_family` (which tasks form the splits).
        mode: perturbation mode of the linear families.
        deterministic: collect (and score) with mean actions; False samples from the Gaussian.
        train_episodes: episodes per behaviour (expert, medium) per training task (defaults: linear tasks 50,
            PDEs 40; test_episodes 50 / 20; see ``_collect_defaults``).
        test_demos: k-shot expert demonstrations per test task.
        test_episodes: reference episodes per behaviour (expert, medium, zero) per test task.
        select_episodes: episodes per training task when scoring the base snapshots.
        finetune_select_episodes: episodes when choosing between the fine-tuned and the base expert.
        medium_fraction: the medium policy's target position between zero control (0) and the expert (1).
        medium_range: fractions accepted without a warning.
        divergence_threshold: ``max|x|`` above which an episode counts as diverged (the env adapter's 1e10).
        max_retries: how often a unit re-runs the episodes that diverged before failing.
        float32: round stored observations and actions to float32 precision (rewards stay float64).
        ppo: :class:`~dtpolicy.behaviour.ppo.PPOConfig` fields.
        quick: a tiny configuration for tests (recorded).
    """

    task: str
    seed: int = 0
    family_seed: int = 0
    mode: str = "continuous"
    deterministic: bool = True
    train_episodes: int = 50
    test_demos: int = 10
    test_episodes: int = 30
    select_episodes: int = 4
    finetune_select_episodes: int = 32
    medium_fraction: float = 0.5
    medium_range: tuple[float, float] = (0.25, 0.75)
    divergence_threshold: float = 1e10
    max_retries: int = 3
    float32: bool = True
    ppo: dict[str, Any] = field(default_factory=dict)
    quick: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = dataclasses.asdict(self)
        d["medium_range"] = list(self.medium_range)
        d["ppo"] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.ppo.items()}
        return d


def default_config(task: str, quick: bool = False, **changes: Any) -> CollectConfig:
    """The default (or ``quick``) configuration of ``task``, with ``changes`` applied."""
    task = canonical_task(task)
    ppo = _ppo_defaults(task)
    cfg = CollectConfig(task=task, ppo=ppo, **_collect_defaults(task))
    if quick:
        ppo.update(n_envs=8, batch_size=200, n_epochs=2, total_steps=8 * 50 * 3, snapshot_every=1,
                   finetune_steps=4 * 50, finetune_n_envs=4)
        cfg = dataclasses.replace(cfg, train_episodes=3, test_demos=2, test_episodes=3, select_episodes=1,
                                  finetune_select_episodes=4, quick=True, ppo=ppo)
    ppo_changes = changes.pop("ppo", None)
    cfg = dataclasses.replace(cfg, **changes)
    if ppo_changes:
        cfg.ppo = {**cfg.ppo, **ppo_changes}
    return cfg


# ====================================================================================================== helpers
def _write_json(path: Path, data: Any) -> None:
    """Atomic JSON write."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)


def _mean(values: Any) -> float | None:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else None


def _seed(cfg: CollectConfig, *parts: Any) -> int:
    from ..behaviour.ppo import seed_for

    return seed_for(cfg.seed, cfg.task, *parts)


class _Log:
    """Progress lines through tqdm (so they do not break the bars), also flushed for ``nohup`` logs."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled

    def __call__(self, msg: str) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        tqdm.write(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr)
        sys.stderr.flush()


def _bar(total: int, desc: str, enabled: bool, unit: str = "it") -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr, dynamic_ncols=True,
                mininterval=1.0)


# ====================================================================================================== units
class _Collector:
    """One task's pipeline; see the module docstring."""

    def __init__(self, root: Path, cfg: CollectConfig, progress: bool = True) -> None:
        self.cfg = cfg
        self.task = cfg.task
        self.dir = root / cfg.task
        self.progress = progress
        self.log = _Log(progress)
        self.specs = {s: task_family(cfg.task, s, seed=cfg.family_seed, mode=cfg.mode) for s in
                      (*SPLITS, "nominal")}
        self.work_done = 0  # units computed in this run

    # ------------------------------------------------------------------ paths
    def policy_dir(self, name: str) -> Path:
        return self.dir / "policies" / name

    def ppo_config(self) -> Any:
        from ..behaviour.ppo import PPOConfig

        return PPOConfig.from_dict(self.cfg.ppo)

    def bound(self) -> np.ndarray:
        from ..behaviour.settings import action_bound

        return action_bound(self.task)

    def _check_config(self) -> None:
        """Refuse to continue a dataset made with other settings (resuming would mix them)."""
        path = self.dir / "collect_config.json"
        mine = self.cfg.to_dict()
        if path.is_file():
            theirs = json.loads(path.read_text())
            if theirs != mine:
                diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
                raise ValueError(f"{self.dir} was collected with other settings ({', '.join(diff)} differ); "
                                 "use another --root or delete it")
        else:
            _write_json(path, mine)

    # ------------------------------------------------------------------ 1. base
    def base(self) -> dict[str, Any]:
        from ..behaviour.policy import BehaviourPolicy
        from ..behaviour.ppo import evaluate, train_base
        from ..references import ZeroController

        done = self.dir / "policies" / "training.json"
        if done.is_file() and all(self.policy_dir(n).is_dir() for n in ("base-expert", "base-medium", "base-ppo")):
            return json.loads(done.read_text())
        cfg, ppo = self.cfg, self.ppo_config()
        t0 = time.perf_counter()
        specs = self.specs["train"]
        info = {"task": self.task, "trained_on": "train", "n_train_tasks": len(specs)}
        self.log(f"{self.task}: base PPO on {len(specs)} training tasks, {ppo.total_steps} steps")
        with _bar(ppo.total_steps, f"{self.task} base PPO", self.progress, "step") as bar:
            def progress(steps: int) -> None:
                bar.update(min(steps, ppo.total_steps) - bar.n)

            result = train_base(self.task, specs, ppo, self.bound(), seed=_seed(cfg, "base"), info=info,
                                progress=progress)
        t_train = time.perf_counter() - t0
        # score every snapshot and zero control on the same seeded episodes of the training tasks
        sel_seed = _seed(cfg, "select-base")
        zero = evaluate(ZeroController(len(self.bound())), self.task, specs, cfg.select_episodes, sel_seed)
        z = float(np.nanmean(zero))
        curve = []
        with _bar(len(result.snapshots), f"{self.task} score snapshots", self.progress) as bar:
            for snap in result.snapshots:
                r = evaluate(snap.policy, self.task, specs, cfg.select_episodes, sel_seed,
                             deterministic=cfg.deterministic)
                curve.append({"steps": int(snap.steps), "return": float(np.nanmean(r)),
                              "n_diverged": int(np.isnan(r).sum())})
                bar.update()
        total = result.state.steps
        late = [i for i, c in enumerate(curve) if c["steps"] >= 0.75 * total]
        i_exp = max(late, key=lambda i: curve[i]["return"])
        e = curve[i_exp]["return"]
        if not e > z:
            msg = f"{self.task}: PPO did not beat zero control (expert {e:.4g} vs zero {z:.4g})"
            if not cfg.quick:
                raise RuntimeError(msg)
            self.log(f"WARNING {msg} (quick mode: continuing)")
        target = z + cfg.medium_fraction * (e - z)
        before = [i for i in range(i_exp) if curve[i]["steps"] > 0] or list(range(i_exp))
        i_med = min(before, key=lambda i: abs(curve[i]["return"] - target))
        frac = (curve[i_med]["return"] - z) / (e - z)
        lo, hi = cfg.medium_range
        warning = None if lo <= frac <= hi else (f"medium fraction {frac:.2f} outside [{lo}, {hi}]: no snapshot "
                                                 "lands there; use a finer snapshot_every")
        if warning:
            self.log(f"{self.task}: WARNING {warning}")
        selection = {
            "rule": (f"snapshots every {ppo.snapshot_every} rollout(s) scored with "
                     f"{'deterministic' if cfg.deterministic else 'stochastic'} actions on "
                     f"{cfg.select_episodes} seeded episodes of each training task; expert = best snapshot with "
                     f"steps >= 0.75 * total; medium = the earlier snapshot closest to zero + "
                     f"{cfg.medium_fraction} * (expert - zero)"),
            "zero_return": z, "expert_steps": curve[i_exp]["steps"], "expert_return": e,
            "medium_steps": curve[i_med]["steps"], "medium_return": curve[i_med]["return"],
            "medium_fraction": frac, "warning": warning,
        }
        t_all = time.perf_counter() - t0
        for kind, i in (("expert", i_exp), ("medium", i_med)):
            pol: BehaviourPolicy = result.snapshots[i].policy.copy()
            pol.info.update({"name": f"base-{kind}", "kind": kind, "steps": curve[i]["steps"],
                             "select_return": curve[i]["return"], "select_zero_return": z,
                             "wall_time": t_all if kind == "expert" else 0.0})
            pol.save(self.policy_dir(f"base-{kind}"))
        # fine-tuning continues from the expert snapshot's agent (actor, critic, reward statistics)
        state = result.snapshots[i_exp].state
        state.save(self.policy_dir("base-ppo"))
        record = {"task": self.task, "total_steps": int(total), "train_wall_time": t_train,
                  "wall_time": time.perf_counter() - t0, "curve": curve, "selection": selection,
                  "train_returns": [{"steps": s, "return": r} for s, r in result.train_returns],
                  "ppo": ppo.to_dict(), "obs_mean": state.obs_mean.tolist(), "obs_std": state.obs_std.tolist(),
                  "action_bound": self.bound().tolist()}
        _write_json(done, record)
        self.work_done += 1
        self.log(f"{self.task}: base done in {record['wall_time']:.0f} s: zero {z:.4g}, medium "
                 f"{curve[i_med]['return']:.4g} @ {curve[i_med]['steps']}, expert {e:.4g} @ {curve[i_exp]['steps']}")
        return record

    # ------------------------------------------------------------------ 2. fine-tune
    def finetune_all(self) -> None:
        from ..behaviour.policy import BehaviourPolicy
        from ..behaviour.ppo import PPOState, evaluate, finetune

        todo = [(s, spec) for s in SPLITS for spec in self.specs[s]
                if not (self.policy_dir(f"{s}-{spec.index:02d}-expert") / "config.json").is_file()]
        if not todo:
            return
        base_state = PPOState.load(self.policy_dir("base-ppo"))
        base_expert = BehaviourPolicy.load(self.policy_dir("base-expert"))
        cfg = self.cfg
        with _bar(len(todo), f"{self.task} fine-tune", self.progress, "task") as bar:
            for split, spec in todo:
                t0 = time.perf_counter()
                name = f"{split}-{spec.index:02d}-expert"
                info = {"task": self.task, "name": name, "kind": "expert", "split": split, "task_index": spec.index,
                        "task_spec": spec.to_dict(), "base": "base-expert"}
                res = finetune(base_state, self.task, spec, seed=_seed(cfg, "finetune", split, spec.index),
                               info=info)
                sel_seed = _seed(cfg, "select", split, spec.index)
                r_ft = float(np.nanmean(evaluate(res.policy, self.task, [spec], cfg.finetune_select_episodes,
                                                 sel_seed, deterministic=cfg.deterministic)))
                r_base = float(np.nanmean(evaluate(base_expert, self.task, [spec], cfg.finetune_select_episodes,
                                                   sel_seed, deterministic=cfg.deterministic)))
                if r_ft >= r_base or not math.isfinite(r_base):
                    pol, selected = res.policy, "finetuned"
                else:
                    pol, selected = base_expert.copy(), "base"
                pol.info = {**info, "steps": int(res.state.steps) if selected == "finetuned" else base_expert.info[
                    "steps"], "finetune_steps": int(res.state.steps - base_state.steps), "selected": selected,
                    "select_return_finetuned": r_ft, "select_return_base": r_base,
                    "select_episodes": cfg.finetune_select_episodes, "wall_time": time.perf_counter() - t0}
                pol.save(self.policy_dir(name))
                self.work_done += 1
                bar.update()
                bar.set_postfix_str(f"{name} {selected} {max(r_ft, r_base):.4g}")

    # ------------------------------------------------------------------ 3. episodes
    def units(self) -> list[tuple[str, TaskSpec, str]]:
        out = []
        for split in SPLITS:
            for spec in self.specs[split]:
                behaviours = ("expert", "medium") if split == "train" else ("expert", "medium", "zero")
                out.extend((split, spec, b) for b in behaviours)
        return out

    def controller(self, split: str, spec: TaskSpec, behaviour: str) -> tuple[Any, str]:
        from ..behaviour.policy import BehaviourPolicy
        from ..references import ZeroController

        if behaviour == "zero":
            return ZeroController(len(self.bound())), "zero"
        name = f"{split}-{spec.index:02d}-expert" if behaviour == "expert" else "base-medium"
        pol = BehaviourPolicy.load(self.policy_dir(name), deterministic=self.cfg.deterministic,
                                   seed=_seed(self.cfg, "policy-noise", split, spec.index, behaviour))
        return pol, name

    def episode_plan(self, split: str, behaviour: str) -> list[tuple[str, int]]:
        """(role, count) blocks of a unit; each block has its own simulator seed stream."""
        cfg = self.cfg
        if split == "train":
            return [("train", cfg.train_episodes)]
        if behaviour == "expert":
            return [("demo", cfg.test_demos), ("reference", cfg.test_episodes)]
        return [("reference", cfg.test_episodes)]

    def run_episodes(self, spec: TaskSpec, controller: Any, n: int, seed: int,
                     meta: Callable[[int, int | None], dict[str, Any]]) -> tuple[list[Any], int, list[float]]:
        """``n`` non-diverged episodes of ``controller`` on ``spec`` (replacing diverged ones, then failing)."""
        from ..behaviour.rollout import run_batch
        from ..behaviour.vec_env import batched_env

        out: list[Any] = []
        dropped = 0
        dropped_returns: list[float] = []
        attempt = 0
        while len(out) < n:
            if attempt > self.cfg.max_retries:
                raise DivergedEpisodesError(
                    f"{spec.name}: {dropped} episodes diverged (threshold {self.cfg.divergence_threshold:g}); "
                    f"only {len(out)} of {n} are usable after {self.cfg.max_retries} retries")
            need = n - len(out)
            env = batched_env(self.task, [spec] * need, divergence_threshold=self.cfg.divergence_threshold)
            batch = run_batch(env, controller, seed=seed if attempt == 0 else [int(s) for s in np.random.SeedSequence(
                seed, spawn_key=(attempt,)).generate_state(need, dtype=np.uint64)])
            rows_meta = [meta(len(out) + k, batch.row_seeds[k] if batch.row_seeds else None) for k in range(need)]
            out.extend(batch.trajectories(rows_meta, float32=self.cfg.float32))
            dropped += batch.n_diverged
            dropped_returns += [float(r) for r in batch.returns[batch.diverged]]
            attempt += 1
        return out, dropped, dropped_returns

    def episodes_all(self) -> None:
        todo = [u for u in self.units() if not (self.dir / episode_path(u[0], u[1].index, u[2])).is_file()]
        if not todo:
            return
        with _bar(len(todo), f"{self.task} episodes", self.progress, "file") as bar:
            for split, spec, behaviour in todo:
                self.episode_unit(split, spec, behaviour)
                bar.update()

    def episode_unit(self, split: str, spec: TaskSpec, behaviour: str) -> None:
        cfg = self.cfg
        t0 = time.perf_counter()
        controller, policy_name = self.controller(split, spec, behaviour)
        trajs: list[Any] = []
        n_dropped = 0
        for role, count in self.episode_plan(split, behaviour):
            if count <= 0:
                continue
            # same simulator seeds for every behaviour of a (task, role): paired comparisons
            seed = _seed(cfg, "episodes", split, spec.index, role)

            def meta(i: int, row_seed: int | None, role: str = role) -> dict[str, Any]:
                return {"task": self.task, "split": split, "task_index": spec.index, "task_spec": spec.to_dict(),
                        "behaviour": behaviour, "policy": policy_name, "deterministic": cfg.deterministic,
                        "role": role, "env_seed": row_seed}

            block, dropped, _ = self.run_episodes(spec, controller, count, seed, meta)
            for traj in block:
                traj.metadata["episode"] = len(trajs)
                trajs.append(traj)
            n_dropped += dropped
        returns = [t.episode_return for t in trajs]
        roles: dict[str, list[float]] = {}
        for t in trajs:
            roles.setdefault(t.metadata["role"], []).append(t.episode_return)
        file_meta = {"task": self.task, "split": split, "task_index": spec.index, "behaviour": behaviour,
                     "policy": policy_name, "n_episodes": len(trajs), "n_diverged_dropped": n_dropped,
                     "mean_return": float(np.mean(returns)), "deterministic": cfg.deterministic,
                     "role_returns": {r: {"mean": float(np.mean(v)), "n": len(v),
                                          "se": float(np.std(v, ddof=1) / np.sqrt(len(v))) if len(v) > 1 else None}
                                      for r, v in roles.items()},
                     "precision": "observations and actions rounded to float32" if cfg.float32 else "float64",
                     "wall_time": time.perf_counter() - t0}
        save_trajectories(self.dir / episode_path(split, spec.index, behaviour), trajs, file_meta)
        self.work_done += 1
        if n_dropped:
            self.log(f"{self.task}: {spec.name} {behaviour}: dropped {n_dropped} diverged episodes")

    # ------------------------------------------------------------------ 4. references
    def references(self) -> dict[str, Any]:
        path = self.dir / "references.json"
        if path.is_file():
            return json.loads(path.read_text())
        from ..behaviour.ppo import evaluate
        from ..references import ZeroController

        t0 = time.perf_counter()
        cfg = self.cfg
        out: dict[str, Any] = {"ceiling_kind": None, "splits": {}}
        items = [(s, spec) for s in SPLITS for spec in self.specs[s]]
        with _bar(len(items), f"{self.task} references", self.progress, "task") as bar:
            for split, spec in items:
                entry: dict[str, Any] = {"task_index": spec.index, "ceiling": None}
                kind, value, n = self.ceiling(split, spec)
                out["ceiling_kind"] = kind
                entry["ceiling"], entry["ceiling_episodes"] = value, n
                if split == "train":
                    z = evaluate(ZeroController(len(self.bound())), self.task, [spec], cfg.test_episodes,
                                 _seed(cfg, "episodes", split, spec.index, "train"))
                    entry["zero"], entry["zero_episodes"] = _mean(z), int(np.isfinite(z).sum())
                out["splits"].setdefault(split, []).append(entry)
                bar.update()
        out["wall_time"] = time.perf_counter() - t0
        _write_json(path, out)
        self.work_done += 1
        return out

    def ceiling(self, split: str, spec: TaskSpec) -> tuple[str | None, float | None, int | None]:
        """The model-based ceiling of one task: (kind, value, episodes it was measured on)."""
        from ..envs import make

        if self.task in LINEAR_TASKS:
            from ..references import LinearModel, expected_return

            model = LinearModel.from_controlgym(make(self.task, spec).inner)
            return "lqg_expected_return", float(expected_return(model)), None
        if self.task == "cdr":
            from ..behaviour.rollout import run_batch
            from ..behaviour.vec_env import batched_env
            from ..references import LinearModel, LQTrackingController

            env = make(self.task, spec)
            ctrl = LQTrackingController(LinearModel.from_controlgym(env.inner))
            role = "train" if split == "train" else "reference"
            n = self.cfg.test_episodes
            batch = run_batch(batched_env(self.task, [spec] * n, divergence_threshold=self.cfg.divergence_threshold),
                              ctrl, seed=_seed(self.cfg, "episodes", split, spec.index, role), record=False)
            return "lq_tracking_measured", _mean(np.where(batch.diverged, np.nan, batch.returns)), n
        return None, None, None

    # ------------------------------------------------------------------ 5. metadata + card
    def metadata(self, base: dict[str, Any], refs: dict[str, Any]) -> dict[str, Any]:
        from ..behaviour.policy import CONFIG_NAME

        behaviours: dict[str, Any] = {}
        for folder in sorted((self.dir / "policies").iterdir()):
            if (folder / CONFIG_NAME).is_file():
                conf = json.loads((folder / CONFIG_NAME).read_text())
                behaviours[folder.name] = {**conf["info"], "path": f"policies/{folder.name}",
                                           "log_std": conf["log_std"], "action_scale": conf["action_scale"]}
        files: dict[str, list[dict[str, Any]]] = {s: [] for s in SPLITS}
        per_task: dict[tuple[str, int, str], dict[str, Any]] = {}
        diverged_total = 0
        for split, spec, behaviour in self.units():
            rel = episode_path(split, spec.index, behaviour)
            fmeta = read_metadata(self.dir / rel)
            size = (self.dir / rel).stat().st_size
            entry = {"task_index": spec.index, "behaviour": behaviour, "policy": fmeta["policy"], "path": rel,
                     "n_episodes": fmeta["n_episodes"], "n_diverged_dropped": fmeta["n_diverged_dropped"],
                     "mean_return": fmeta["mean_return"], "role_returns": fmeta["role_returns"], "bytes": size,
                     "wall_time": fmeta["wall_time"]}
            files[split].append(entry)
            per_task[(split, spec.index, behaviour)] = entry
            diverged_total += fmeta["n_diverged_dropped"]
        reference_returns: dict[str, list[dict[str, Any]]] = {}
        for split in SPLITS:
            rows = []
            for spec, ref in zip(self.specs[split], refs["splits"][split], strict=True):
                row: dict[str, Any] = {"task_index": spec.index}
                for behaviour in ("expert", "medium", "zero"):
                    key = (split, spec.index, behaviour)
                    if split == "train":
                        row[behaviour] = per_task[key]["mean_return"] if key in per_task else ref.get(behaviour)
                        row[f"{behaviour}_episodes"] = (per_task[key]["n_episodes"] if key in per_task
                                                        else ref.get(f"{behaviour}_episodes"))
                    else:
                        roles = per_task[key]["role_returns"]
                        row[behaviour] = roles["reference"]["mean"]
                        row[f"{behaviour}_se"] = roles["reference"]["se"]
                        row[f"{behaviour}_episodes"] = roles["reference"]["n"]
                        if behaviour == "expert":
                            row["expert_demo_mean"] = roles["demo"]["mean"] if "demo" in roles else None
                row["ceiling"], row["ceiling_kind"] = ref["ceiling"], refs["ceiling_kind"]
                row["ceiling_episodes"] = ref.get("ceiling_episodes")
                row["medium_below_expert"] = bool(row["medium"] < row["expert"])
                rows.append(row)
            reference_returns[split] = rows
        summary = {split: {k: _mean([r[k] for r in rows if r[k] is not None]) if any(r[k] is not None for r in rows)
                           else None for k in ("zero", "medium", "expert", "ceiling")}
                   for split, rows in reference_returns.items()}
        ft = [b for n, b in behaviours.items() if n not in ("base-expert", "base-medium")]
        wall = {"base": base["wall_time"], "finetune": float(sum(b.get("wall_time", 0.0) for b in ft)),
                "episodes": float(sum(e["wall_time"] for es in files.values() for e in es)),
                "references": refs["wall_time"]}
        wall["total"] = float(sum(wall.values()))
        data_bytes = int(sum(e["bytes"] for es in files.values() for e in es))
        policy_bytes = int(sum(f.stat().st_size for f in (self.dir / "policies").rglob("*") if f.is_file()))
        return {
            "format": DATASET_FORMAT,
            "task": self.task,
            "settings": {**self.cfg.to_dict(), "env": {k: v for k, v in SETTINGS[self.task].items()},
                         "action_bound": self.bound().tolist(), "obs_mean": base["obs_mean"],
                         "obs_std": base["obs_std"]},
            "splits": {s: [spec.to_dict() for spec in self.specs[s]] for s in (*SPLITS, "nominal")},
            "base_training": {k: base[k] for k in ("total_steps", "selection", "curve", "train_wall_time")},
            "behaviours": behaviours,
            "files": files,
            "reference_returns": reference_returns,
            "summary": summary,
            "diverged": {"dropped_episodes": diverged_total,
                         "note": "diverged episodes are never stored: they are dropped, counted per file and "
                                 "replaced by fresh episodes"},
            "finetune_selected": {k: sum(1 for b in ft if b.get("selected") == k) for k in ("finetuned", "base")},
            "ppo_steps": {"base": base["total_steps"],
                          "finetune_per_task": int(self.cfg.ppo.get("finetune_steps", 0)),
                          "total": int(base["total_steps"] + sum(b.get("finetune_steps", 0) for b in ft))},
            "wall_time": wall,
            "bytes": {"data": data_bytes, "policies": policy_bytes},
        }

    def write_card(self, meta: dict[str, Any]) -> None:
        s = meta["summary"]

        def fmt(v: Any) -> str:
            return "-" if v is None else f"{v:.4g}"

        n_ep = sum(e["n_episodes"] for es in meta["files"].values() for e in es)
        size_cat = "n<1K" if n_ep < 1000 else ("1K<n<10K" if n_ep < 10_000 else "10K<n<100K")
        rows = "\n".join(f"| {split} | {fmt(s[split]['zero'])} | {fmt(s[split]['medium'])} | "
                         f"{fmt(s[split]['expert'])} | {fmt(s[split]['ceiling'])} |" for split in SPLITS)
        cfg = self.cfg
        card = f"""---
pretty_name: dtpolicy offline control dataset ({self.task})
license: mit
tags:
- control
- offline-reinforcement-learning
- decision-transformer
- controlgym
- partially-observable
task_categories:
- reinforcement-learning
size_categories:
- {size_cat}
---

# `{self.task}` offline control dataset

Episodes of the controlgym task `{self.task}` (settings of the paper's "Experiment Settings" appendix:
`{json.dumps(meta['settings']['env'])}`) generated by PPO demonstrators, written by `dtpolicy collect {self.task}`.

* **Tasks**: 30 training tasks, 9 in-distribution (`test_in`) and 9 out-of-distribution (`test_out`) test tasks
  (`dtpolicy.envs.task_family(task, split, seed={cfg.family_seed}, mode="{cfg.mode}")`); specs in `metadata.json`.
* **Behaviours**: `expert` = PPO trained on the training tasks ({meta['ppo_steps']['base']} steps), then fine-tuned
  on each task ({meta['ppo_steps']['finetune_per_task']} steps; kept only where it beats the base expert);
  `medium` = an early-stopped snapshot of the base PPO ({meta['base_training']['selection']['medium_steps']}
  steps); `zero` = zero control (test tasks only). Actions are the policies' {'deterministic (mean)'
  if cfg.deterministic else 'sampled'} actions, bounded by {meta['settings']['action_bound']}.
* **Episodes**: per training task {cfg.train_episodes} expert + {cfg.train_episodes} medium; per test task
  {cfg.test_demos} expert demonstrations (`role: demo`, for k-shot adaptation) + {cfg.test_episodes} reference
  episodes each of expert, medium and zero control (`role: reference`, same simulator seeds for all three).
  {n_ep} episodes in all; {meta['diverged']['dropped_episodes']} diverged episodes were dropped.
* **Precision**: observations and actions are rounded to float32 (relative error 6e-8), rewards are float64.

Mean returns (average over the tasks of each split; ceiling: {meta['reference_returns']['train'][0]['ceiling_kind']
or 'none (no model-based reference for this task)'}):

| split | zero | medium | expert | ceiling |
|---|---|---|---|---|
{rows}

Normalised score (the paper's): `(R - medium) / (expert - medium)` with the per-task reference returns of
`metadata.json` (`reference_returns`).

## Layout

```
metadata.json                      settings, specs, behaviour policies, reference returns, file index
data/<split>/<NN>-<behaviour>.npz  episodes (dtpolicy.data.storage format: npz + JSON, no pickle)
policies/<name>/                   behaviour actors: config.json + model.safetensors
policies/base-ppo/                 the base PPO agent (actor + critic, safetensors) fine-tuning starts from
```

## Loading

```python
from dtpolicy.data.offline import OfflineDataset

ds = OfflineDataset("datasets", "{self.task}")
train = ds.trajectories("train", "expert")            # list[Trajectory]
demos = ds.demonstrations("test_out", 0, k=10)
score = ds.normalized_score("test_in", 3, episode_return=-1.0)
expert = ds.policy("test_in-03-expert")               # BehaviourPolicy: reset() / act(obs)
```
"""
        (self.dir / "README.md").write_text(card)

    # ------------------------------------------------------------------ run
    def run(self) -> dict[str, Any]:
        self.dir.mkdir(parents=True, exist_ok=True)
        self._check_config()
        t0 = time.perf_counter()
        base = self.base()
        self.finetune_all()
        self.episodes_all()
        refs = self.references()
        meta = self.metadata(base, refs)
        meta_path = self.dir / "metadata.json"
        if not meta_path.is_file() or json.loads(meta_path.read_text()) != json.loads(json.dumps(meta)):
            _write_json(meta_path, meta)
            self.write_card(meta)
        self.log(f"{self.task}: {'nothing to do' if self.work_done == 0 else f'{self.work_done} units'} in "
                 f"{time.perf_counter() - t0:.1f} s; dataset {meta['bytes']['data'] / 1e6:.2f} MB, policies "
                 f"{meta['bytes']['policies'] / 1e6:.2f} MB")
        return meta


def collect(task: str, root: str | os.PathLike = "datasets", config: CollectConfig | None = None,
            progress: bool = True) -> dict[str, Any]:
    """Train the behaviour policies of ``task`` and write its dataset under ``root/task`` (resumable).

    Args:
        task: task name.
        root: dataset root folder.
        config: settings (default: :func:`default_config`).
        progress: tqdm bars and log lines on stderr.

    Returns:
        the dataset's metadata (also in ``root/task/metadata.json``), plus ``"work_done"``: the number of units
        computed in this call (0 when everything already existed).
    """
    import torch

    cfg = config or default_config(task)
    if canonical_task(task) != cfg.task:
        raise ValueError(f"config is for {cfg.task!r}, not {task!r}")
    torch.set_num_threads(1)
    collector = _Collector(Path(root), cfg, progress=progress)
    meta = collector.run()
    return {**meta, "work_done": collector.work_done}


# ====================================================================================================== CLI
def _cmd(args: argparse.Namespace) -> int:
    tasks = list(TASKS) if args.task == "all" else [canonical_task(args.task)]
    t0 = time.perf_counter()
    for task in tasks:
        changes: dict[str, Any] = {"seed": args.seed, "family_seed": args.family_seed,
                                   "deterministic": not args.stochastic}
        if args.episodes is not None:
            changes["train_episodes"] = args.episodes
        cfg = default_config(task, quick=args.quick, **changes)
        meta = collect(task, args.root, cfg, progress=not args.no_progress)
        s = meta["summary"]
        print(f"{task}: " + "; ".join(f"{split} zero {s[split]['zero']:.4g} medium {s[split]['medium']:.4g} "
                                      f"expert {s[split]['expert']:.4g}" for split in SPLITS), flush=True)
    print(f"collect: {len(tasks)} task(s) in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


def register(subparsers: Any) -> None:
    """Add the ``collect`` subcommand."""
    p = subparsers.add_parser("collect", help="train PPO demonstrators and write a task's offline dataset",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("task", choices=[*TASKS, "convection_diffusion_reaction", "all"], help="task (or 'all')")
    p.add_argument("--root", default="datasets", help="dataset root folder (default: datasets)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per behaviour per training task (default 50; quick 3)")
    p.add_argument("--seed", type=int, default=0, help="master seed of PPO and episodes (default 0)")
    p.add_argument("--family-seed", type=int, default=0, help="task_family seed (default 0)")
    p.add_argument("--stochastic", action="store_true", help="collect with sampled instead of mean actions")
    p.add_argument("--quick", action="store_true", help="tiny PPO budgets and episode counts (tests)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or log lines")
    p.set_defaults(func=_cmd)
