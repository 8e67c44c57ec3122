"""Evaluate any controller (a DTPolicy, a reference controller, a behaviour policy) on a task split.

A controller is anything with ``reset()`` and ``act(obs, reward)``. Controllers
that also accept a batch of observations (``supports_batch = True``, as
:class:`~dtpolicy.DTPolicy` does) run all episodes of a task at once on the
batched simulator, which reproduces controlgym's episodes for the same seeds;
the others run episode by episode on :class:`~dtpolicy.envs.ControlGymEnv`.

A diverged episode (the simulation blew up) ends early and keeps the rewards it
earned until then; it is counted in ``diverged`` so it is never mistaken for a
good one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from .envs.tasks import TaskSpec, task_family
from .rollout import run_episode
from .trajectory import Trajectory

_SPLIT_IDS = {"train": 0, "test_in": 1, "test_out": 2, "nominal": 3, "custom": 4}


def episode_seeds(spec: TaskSpec, n_episodes: int, seed: int) -> list[int]:
    """Deterministic, task-specific episode seeds (distinct across splits, tasks and base seeds)."""
    sequence = np.random.SeedSequence([seed, _SPLIT_IDS.get(spec.split, 9), spec.index, 0xE7A1])
    return [int(s) for s in sequence.generate_state(n_episodes, dtype=np.uint32)]


@dataclass
class TaskResult:
    """Episode returns of one controller on one task."""

    spec: dict[str, Any]
    returns: list[float]
    diverged: int = 0

    @property
    def mean(self) -> float:
        """Mean episode return."""
        return float(np.mean(self.returns))


@dataclass
class EvaluationResult:
    """Returns on every task of a split, with optional normalisation against reference returns."""

    task: str
    split: str
    controller: str
    n_episodes: int
    tasks: list[TaskResult] = field(default_factory=list)

    def mean_returns(self) -> np.ndarray:
        """Mean return per task."""
        return np.array([t.mean for t in self.tasks])

    def normalized_scores(self, expert: Sequence[float], medium: Sequence[float]) -> np.ndarray:
        """Per-task ``(R - R_medium) / (R_expert - R_medium)``: expert = 1, medium = 0 (the paper's score)."""
        expert, medium = np.asarray(expert, float), np.asarray(medium, float)
        if expert.shape != (len(self.tasks),) or medium.shape != expert.shape:
            raise ValueError(f"need one expert and one medium return per task ({len(self.tasks)})")
        return (self.mean_returns() - medium) / (expert - medium)

    def ceiling_fraction(self, zero: Sequence[float], ceiling: Sequence[float]) -> np.ndarray:
        """Per-task fraction of the way from zero control to the optimal (LQG) return."""
        zero, ceiling = np.asarray(zero, float), np.asarray(ceiling, float)
        return (self.mean_returns() - zero) / (ceiling - zero)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {**asdict(self), "mean_returns": self.mean_returns().tolist()}

    def save(self, path: str | Path) -> Path:
        """Write as JSON."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=2))
        return path


ControllerFactory = Callable[[TaskSpec, Any], Any]


def run_episodes(controller: Any, spec: TaskSpec, seeds: Sequence[int], batched: bool | None = None,
                 record: bool = False) -> tuple[np.ndarray, np.ndarray, list[Trajectory]]:
    """Run one episode per seed of task ``spec``; returns (returns, diverged flags, trajectories if ``record``)."""
    from .envs import make

    if batched is None:
        batched = bool(getattr(controller, "supports_batch", False))
    if batched:
        envs = [make(spec.task, params=spec) for _ in seeds]
        first = [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds, strict=True)]
        return _run_batched(controller, envs, np.stack(first), record)
    env = make(spec.task, params=spec)
    trajectories = [run_episode(env, controller, int(s)) for s in seeds]
    for traj in trajectories:
        traj.metadata["task"] = spec.to_dict()
    returns = np.array([t.episode_return for t in trajectories])
    diverged = np.array([t.metadata["diverged"] for t in trajectories])
    return returns, diverged, trajectories if record else []


def _run_batched(controller: Any, envs: list, first_obs: np.ndarray, record: bool):
    from .envs.batched import from_envs

    sim = from_envs([env.inner for env in envs], divergence_threshold=envs[0].max_abs_state or math.inf)
    n = len(envs)
    obs, reward = first_obs, None
    totals, alive = np.zeros(n), np.ones(n, dtype=bool)
    steps: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    controller.reset()
    while alive.any():
        action = np.asarray(controller.act(obs, reward), dtype=np.float64)
        next_obs, reward, terminated, truncated, info = sim.step(action)
        reward = np.where(alive, reward, 0.0)
        totals += reward
        steps.append((obs, action, reward))
        alive &= ~(np.asarray(terminated) | np.asarray(truncated))
        obs = next_obs
    diverged = np.asarray(sim.diverged, dtype=bool)
    trajectories = []
    if record:
        for i in range(n):  # a diverged row ends with the step that diverged, as on ControlGymEnv
            length = int(sim.diverged_at[i]) + 1 if diverged[i] else len(steps)
            trajectories.append(_trajectory([(o[i], a[i], r[i]) for o, a, r in steps[:length]], envs[i].task_spec))
    return totals, diverged, trajectories


def _trajectory(rows: list[tuple], spec: TaskSpec) -> Trajectory:
    obs, act, rew = (np.array([r[k] for r in rows]) for k in range(3))
    return Trajectory(obs, act, rew, metadata={"task": spec.to_dict()})


def run_seeded_episodes(controller: Any, spec: TaskSpec, env_seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Episodes on the batched simulator with controlgym's own per-episode seeds (``env_seed`` in a dataset):
    the very episodes a dataset's reference returns were measured on. Returns (returns, diverged flags)."""
    from .behaviour.rollout import run_batch
    from .behaviour.vec_env import batched_env

    rollout = run_batch(batched_env(spec.task, [spec] * len(env_seeds), divergence_threshold=1e10), controller,
                        seed=[int(s) for s in env_seeds], record=False)
    return rollout.returns, rollout.diverged


def reference_seeds(dataset: Any, split: str, n_episodes: int | None = None) -> Callable[[TaskSpec], list[int]]:
    """Per task, the simulator seeds of the dataset's first ``n_episodes`` (default: all) reference episodes."""

    def seeds(spec: TaskSpec) -> list[int]:
        episodes = [t for t in dataset.trajectories(split, "zero", spec.index) if t.metadata.get("role") == "reference"]
        if n_episodes is None:
            return [int(t.metadata["env_seed"]) for t in episodes]
        if len(episodes) < n_episodes:
            raise ValueError(f"{split} task {spec.index} has {len(episodes)} reference episodes; "
                             f"asked for {n_episodes}")
        return [int(t.metadata["env_seed"]) for t in episodes[:n_episodes]]

    return seeds


def controller_for(make_controller: ControllerFactory | Any, spec: TaskSpec) -> Any:
    """The controller for one task: ``make_controller`` itself, or what the factory builds for ``spec``."""
    if hasattr(make_controller, "act"):
        return make_controller
    from .envs import make

    return make_controller(spec, make(spec.task, params=spec))


def evaluate(make_controller: ControllerFactory | Any, task: str, split: str = "test_in", n_episodes: int = 10,
             seed: int = 0, specs: Sequence[TaskSpec] | None = None, name: str | None = None,
             progress: bool = True, batched: bool | None = None,
             env_seeds: Callable[[TaskSpec], Sequence[int]] | None = None) -> EvaluationResult:
    """Run ``n_episodes`` per task of ``split`` and collect the returns.

    Args:
        make_controller: a controller used for every task, or ``f(spec, env) -> controller``
            building one per task (e.g. an LQG on that task's true model, or a policy
            fine-tuned on that task's demonstrations).
        task: task family name (``he1``, ``ac4``, ``cm3``, ``cdr``, ``burgers``).
        split: ``train``, ``test_in``, ``test_out`` or ``nominal``.
        n_episodes: episodes per task.
        seed: base of the episode seeds (:func:`episode_seeds`).
        specs: evaluate these tasks instead of the split's.
        name: label stored in the result.
        progress: tqdm bar over tasks.
        batched: force or forbid the batched path (default: the controller's ``supports_batch``).
        env_seeds: per task, controlgym simulator seeds to run instead (e.g. :func:`reference_seeds`, so
            that a policy is scored on the same episodes as the dataset's reference returns); needs a
            controller that acts on batches.
    """

    specs = list(specs) if specs is not None else task_family(task, split)
    result = EvaluationResult(task, split, name or type(make_controller).__name__, n_episodes)
    for spec in tqdm(specs, desc=f"{task}/{split}", disable=not progress, unit="task"):
        controller = controller_for(make_controller, spec)
        if env_seeds is not None:
            returns, diverged = run_seeded_episodes(controller, spec, env_seeds(spec))
        else:
            returns, diverged, _ = run_episodes(controller, spec, episode_seeds(spec, n_episodes, seed), batched)
        result.tasks.append(TaskResult(spec.to_dict(), returns.tolist(), int(diverged.sum())))
    return result


# ---------------------------------------------------------------------- k-shot and named controllers
def kshot_factory(policy: Any, dataset: Any, split: str, k: int = 10, steps: int = 200, seed: int = 0,
                  **finetune_kwargs: Any) -> ControllerFactory:
    """A factory that fine-tunes a copy of ``policy`` on each task's first ``k`` demonstrations.

    ``dataset`` is an :class:`~dtpolicy.data.offline.OfflineDataset`; the original policy is untouched.
    """

    def make(spec: TaskSpec, env: Any) -> Any:
        adapted = policy.copy()
        adapted.finetune(dataset.demonstrations(split, spec.index, k), steps=steps, seed=seed, progress=False,
                         **finetune_kwargs)
        return adapted

    return make


REFERENCE_NAMES = ("zero", "ceiling", "expert", "medium")


def named_controller(name: str, dataset: Any = None, split: str = "test_in") -> ControllerFactory | Any:
    """``zero``, ``ceiling`` (LQG on the true model / LQ tracking for CDR), ``expert``/``medium`` (the
    dataset's behaviour policies), or anything ``DTPolicy.from_pretrained`` accepts."""
    if name == "zero":
        from .references import ZeroController

        return lambda spec, env: ZeroController(env.n_action)
    if name == "ceiling":
        from .references import FiniteHorizonLQG, LQTrackingController

        def ceiling(spec: TaskSpec, env: Any) -> Any:
            if spec.task == "burgers":
                raise ValueError("Burgers has no model-based ceiling")
            return LQTrackingController(env) if spec.task == "cdr" else FiniteHorizonLQG(env)

        return ceiling
    if name in ("expert", "medium"):
        if dataset is None:
            raise ValueError(f"{name!r} needs the dataset that holds the behaviour policies")
        return lambda spec, env: dataset.policy(dataset.policy_name(split, spec.index, name))
    from .policy import DTPolicy

    return DTPolicy.from_pretrained(name)


def summarize(result: EvaluationResult, references: list[dict[str, Any]]) -> dict[str, Any]:
    """Normalised scores (expert = 1, medium = 0) and ceiling fractions, per task and mean +- std."""
    expert = [r["expert"] for r in references]
    medium = [r["medium"] for r in references]
    scores = result.normalized_scores(expert, medium)
    out: dict[str, Any] = {
        "controller": result.controller, "task": result.task, "split": result.split,
        "n_episodes": result.n_episodes, "mean_returns": result.mean_returns().tolist(),
        "normalized": scores.tolist(), "normalized_mean": float(scores.mean()), "normalized_std": float(scores.std()),
        "diverged": [t.diverged for t in result.tasks],
    }
    if all(r.get("ceiling") is not None for r in references):
        fraction = result.ceiling_fraction([r["zero"] for r in references], [r["ceiling"] for r in references])
        out.update(ceiling_fraction=fraction.tolist(), ceiling_fraction_mean=float(fraction.mean()))
    return out


def _command(args: Any) -> int:
    from .data.offline import OfflineDataset

    dataset = OfflineDataset(args.dataset, args.task)
    controller = named_controller(args.policy, dataset, args.split)
    if args.kshot:
        if not hasattr(controller, "finetune"):
            raise ValueError("--kshot needs a DT policy")
        controller = kshot_factory(controller, dataset, args.split, args.kshot, args.kshot_steps)
    result = evaluate(controller, args.task, args.split, args.episodes or 0, args.seed, specs=dataset.specs(args.split),
                      name=args.policy + (f" ({args.kshot}-shot)" if args.kshot else " (0-shot)"),
                      env_seeds=reference_seeds(dataset, args.split, args.episodes))
    summary = summarize(result, dataset.reference_returns(args.split))
    for i, (ret, score) in enumerate(zip(summary["mean_returns"], summary["normalized"], strict=True)):
        print(f"{args.task} {args.split} task {i}: return {ret:.4g}  normalised {score:.3f}")
    line = f"{summary['controller']}: normalised {summary['normalized_mean']:.3f} +- {summary['normalized_std']:.3f}"
    if "ceiling_fraction_mean" in summary:
        line += f", {summary['ceiling_fraction_mean']:.1%} of the way from zero control to the ceiling"
    print(line)
    if args.plot:
        from .plots import plot_trajectories

        spec = dataset.specs(args.split)[args.plot_task]
        seeds = episode_seeds(spec, 8, args.seed)
        runs = {}
        for label, ctrl in ((summary["controller"], controller), ("expert", named_controller("expert", dataset,
                                                                                              args.split)),
                            ("zero", named_controller("zero"))):
            runs[label] = run_episodes(controller_for(ctrl, spec), spec, seeds, record=True)[2]
        print(f"wrote {plot_trajectories(runs, args.plot, title=f'{args.task} {spec.name}')}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"summary": summary, "result": result.to_dict()}, indent=2))
    return 0


def register(subparsers: Any) -> None:
    """Add ``dtpolicy evaluate``."""
    p = subparsers.add_parser("evaluate", help="evaluate a policy or reference controller on a task split")
    p.add_argument("policy", help=f"zoo name, folder, Hub id, or one of {', '.join(REFERENCE_NAMES)}")
    p.add_argument("--task", required=True)
    p.add_argument("--split", default="test_in", choices=["train", "test_in", "test_out"])
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per task (default: all of the dataset's reference episodes, on their seeds)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dataset", default="datasets", help="dataset root (reference returns, demonstrations)")
    p.add_argument("--kshot", type=int, default=0, help="fine-tune on this many demonstrations per task first")
    p.add_argument("--kshot-steps", type=int, default=200)
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--plot", default=None, help="save trajectory plots (policy vs expert vs zero) to this image")
    p.add_argument("--plot-task", type=int, default=0, help="which task of the split to plot")
    p.set_defaults(func=_command)
