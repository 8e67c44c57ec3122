"""Training recipes: one JSON file per zoo entry, so ``dtpolicy train`` reproduces it.

A recipe names the task family, the offline data (split and behaviour policy),
the model configuration and the optimisation settings. ``zoo/<name>/recipe.json``
holds the recipe of each shipped entry.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .config import LoraSettings

RECIPE_NAME = "recipe.json"


@dataclass
class Recipe:
    """How a policy is trained.

    Args:
        name: zoo name of the result.
        task: task family (``he1``, ``ac4``, ``cm3``, ``cdr``, ``burgers``).
        dataset: dataset root folder (holding ``<task>/``).
        split: which tasks' data to train on.
        behaviour: which behaviour's episodes (``expert``, ``medium``, ``lqg``, or several joined by ``+``).
        model: :class:`~dtpolicy.DTConfig` fields (``obs_dim``/``act_dim`` come from the data).
        train: :class:`~dtpolicy.TrainConfig` fields.
        action_bounds: clip actions to the behaviour policy's action bounds.
    """

    name: str
    task: str
    dataset: str = "datasets"
    split: str = "train"
    behaviour: str = "expert"
    model: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    action_bounds: bool = True

    @classmethod
    def load(cls, path: str | Path) -> Recipe:
        """Read a per-task recipe file (or ``recipe.json`` inside a folder)."""
        recipe = load_recipe(path)
        if not isinstance(recipe, cls):
            raise ValueError(f"{path} holds a {type(recipe).__name__}, not a {cls.__name__}")
        return recipe

    def save(self, folder: str | Path) -> Path:
        """Write ``recipe.json`` into ``folder``."""
        path = Path(folder) / RECIPE_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path


def recipe_trajectories(data: Any, root: str, task: str, split: str, behaviour: str) -> list:
    """The training episodes a recipe names: ``expert``, ``medium``, ``lqg`` (model-based demonstrations,
    :mod:`dtpolicy.data.model_based`) or several joined by ``+`` (e.g. ``expert+lqg``)."""
    from .data.model_based import BEHAVIOUR as MODEL_BASED
    from .data.model_based import model_based_trajectories

    out: list = []
    for name in behaviour.split("+"):
        if name == MODEL_BASED:
            if split != "train":
                raise ValueError(f"model-based demonstrations exist for the train split only, not {split!r}")
            out.extend(model_based_trajectories(root, task))
        else:
            out.extend(data.trajectories(split, name))
    return out


def train_recipe(recipe: Recipe, out: str | Path | None = None, checkpoint_dir: str | Path | None = None,
                 progress: bool = True, steps: int | None = None):
    """Train the policy a recipe describes; saves it to ``out`` (with the recipe) if given.

    Returns ``(policy, seconds)``.
    """
    from .config import DTConfig
    from .data.offline import OfflineDataset
    from .policy import DTPolicy
    from .training import TrainConfig, Trainer

    data = OfflineDataset(recipe.dataset, recipe.task)
    trajectories = recipe_trajectories(data, recipe.dataset, recipe.task, recipe.split, recipe.behaviour)
    config = DTConfig(obs_dim=trajectories[0].obs_dim, act_dim=trajectories[0].act_dim, task=recipe.task,
                      **recipe.model)
    policy = DTPolicy(config)
    train = dict(recipe.train)
    if steps is not None:
        train["steps"] = steps
    if checkpoint_dir is not None:
        train["checkpoint_dir"] = str(checkpoint_dir)
    bounds = _bounds(data, recipe.action_bounds)
    start = time.perf_counter()
    Trainer(policy, trajectories, TrainConfig(progress=progress, **train), action_low=bounds[0],
            action_high=bounds[1]).train()
    seconds = time.perf_counter() - start
    if out is not None:
        policy.save_pretrained(out)
        recipe.save(out)
    return policy, seconds


@dataclass
class SharedRecipe:
    """How a backbone shared by several task families, and one LoRA adapter per task, are trained.

    Stage 1 trains the backbone jointly with per-task embeddings and heads on
    every task's data; stage 2 freezes it and trains, per task, a LoRA adapter
    with that task's embeddings and head on the same data.

    Args:
        name: zoo name of the backbone; adapters name it as their ``base_policy``.
        tasks: the task families.
        dataset, split, behaviour, action_bounds: as in :class:`Recipe`.
        backbone: :class:`~dtpolicy.multitask.BackboneConfig` fields (``tasks`` is filled in).
        model: per-task :class:`~dtpolicy.DTConfig` fields (timestep embedding, MLP width).
        train: :class:`~dtpolicy.TrainConfig` fields of stage 1 (``batch_size`` is per task).
        adapter: stage 2 settings: :class:`~dtpolicy.TrainConfig` fields plus ``lora``
            (:class:`~dtpolicy.LoraSettings` fields).
        entry: zoo name pattern of the adapters, e.g. ``"{task}-shared"``.
    """

    name: str
    tasks: list[str]
    dataset: str = "datasets"
    split: str = "train"
    behaviour: str = "expert"
    backbone: dict[str, Any] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    adapter: dict[str, Any] = field(default_factory=dict)
    entry: str = "{task}"
    action_bounds: bool = True

    def save(self, folder: str | Path) -> Path:
        """Write ``recipe.json`` into ``folder``."""
        return Recipe.save(self, folder)  # type: ignore[arg-type]


def load_recipe(path: str | Path) -> Recipe | SharedRecipe:
    """Read a recipe file (or ``recipe.json`` in a folder); a ``tasks`` list makes it a :class:`SharedRecipe`."""
    path = Path(path)
    if path.is_dir():
        path = path / RECIPE_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no recipe at {path}")
    data = json.loads(path.read_text())
    cls = SharedRecipe if "tasks" in data else Recipe
    unknown = set(data) - set(cls.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{path}: unknown {cls.__name__} keys {sorted(unknown)}")
    return cls(**data)


def _bounds(data: Any, enabled: bool) -> tuple[list[float] | None, list[float] | None]:
    bound = data.metadata["settings"].get("action_bound") if enabled else None
    return (None, None) if bound is None else ([-b for b in bound], list(bound))


def train_shared_recipe(recipe: SharedRecipe, out: str | Path, progress: bool = True,
                        steps: int | None = None, adapter_steps: int | None = None) -> dict[str, float]:
    """Train a :class:`SharedRecipe` into ``out``; resumable (checkpoints and finished folders are reused).

    Writes ``out/<name>/`` (the backbone, with the recipe), ``out/<entry>/`` per
    task (adapters over ``<name>``), and ``out/<name>-joint/<task>/`` (each task's
    stage-1 policy before its adapter, a full policy, for comparison).
    Returns the wall-clock seconds of each stage that ran.
    """
    from .data.offline import OfflineDataset
    from .multitask import (
        BackboneConfig,
        MultiTaskTrainer,
        adapter_policy,
        save_backbone,
        shared_policies,
        train_adapter,
    )
    from .policy import DTPolicy
    from .training import TrainConfig

    out = Path(out)
    backbone_config = BackboneConfig(tasks=list(recipe.tasks), **recipe.backbone)
    data = {task: OfflineDataset(recipe.dataset, task) for task in recipe.tasks}
    trajectories = {task: recipe_trajectories(data[task], recipe.dataset, task, recipe.split, recipe.behaviour)
                    for task in recipe.tasks}
    seconds: dict[str, float] = {}
    joint = out / f"{recipe.name}-joint"
    if not all((joint / task).is_dir() for task in recipe.tasks) or not (out / recipe.name).is_dir():
        configs = {task: backbone_config.task_config(trajs[0].obs_dim, trajs[0].act_dim, task, **recipe.model)
                   for task, trajs in trajectories.items()}
        policies = shared_policies(backbone_config, configs)
        train = {**recipe.train, **({"steps": steps} if steps is not None else {})}
        train.setdefault("checkpoint_dir", str(out / f"{recipe.name}-checkpoint"))
        start = time.perf_counter()
        MultiTaskTrainer(policies, trajectories, TrainConfig(progress=progress, **train),
                         {task: _bounds(data[task], recipe.action_bounds) for task in recipe.tasks}).train()
        seconds["backbone"] = time.perf_counter() - start
        for task, policy in policies.items():
            policy.save_pretrained(joint / task)
        save_backbone(policies, backbone_config, out / recipe.name)
        recipe.save(out / recipe.name)
    adapter = dict(recipe.adapter)
    lora = LoraSettings(**adapter.pop("lora", {}))
    if adapter_steps is not None:
        adapter["steps"] = adapter_steps
    for task in recipe.tasks:
        target = out / recipe.entry.format(task=task)
        if target.is_dir():
            continue
        policy = adapter_policy(DTPolicy.from_pretrained(joint / task), recipe.name, lora)
        start = time.perf_counter()
        train_adapter(policy, trajectories[task],
                      TrainConfig(progress=progress, checkpoint_dir=str(out / f"{target.name}-checkpoint"),
                                  **adapter))
        seconds[task] = time.perf_counter() - start
        policy.save_pretrained(target)
    return seconds


def _command(args: Any) -> int:
    from .hub import zoo_entries

    source = Path(args.recipe)
    if not source.exists() and args.recipe in zoo_entries():
        source = zoo_entries()[args.recipe]
    config = source / "config.json"
    if source.is_dir() and not (source / RECIPE_NAME).is_file() and config.is_file():
        base = json.loads(config.read_text()).get("base_policy")  # an adapter: its backbone's recipe trains it
        if base in zoo_entries():
            source = zoo_entries()[base]
    recipe = load_recipe(source)
    if args.dataset:
        recipe.dataset = args.dataset
    if isinstance(recipe, SharedRecipe):
        out = args.out or "runs/zoo"
        seconds = train_shared_recipe(recipe, out, steps=args.steps)
        print(f"trained {recipe.name} ({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items()) or 'up to date'})"
              f" -> {out}")
        return 0
    out = args.out or f"runs/{recipe.name}"
    policy, seconds = train_recipe(recipe, out, args.checkpoint_dir or f"{out}-checkpoint", steps=args.steps)
    print(f"trained {recipe.name} in {seconds:.0f} s -> {out}")
    return 0


def register(subparsers: Any) -> None:
    """Add ``dtpolicy train``."""
    p = subparsers.add_parser("train", help="train a policy from a recipe (a zoo name or a recipe.json)")
    p.add_argument("recipe", help="zoo name, folder holding recipe.json, or a recipe file")
    p.add_argument("--out", default=None, help="where to save the policy (default runs/<name>)")
    p.add_argument("--dataset", default=None, help="override the recipe's dataset root")
    p.add_argument("--steps", type=int, default=None, help="override the number of training steps")
    p.add_argument("--checkpoint-dir", default=None, help="checkpoints (resumed if present)")
    p.set_defaults(func=_command)
