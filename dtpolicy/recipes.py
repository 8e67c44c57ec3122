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

RECIPE_NAME = "recipe.json"


@dataclass
class Recipe:
    """How a policy is trained.

    Args:
        name: zoo name of the result.
        task: task family (``he1``, ``ac4``, ``cm3``, ``cdr``, ``burgers``).
        dataset: dataset root folder (holding ``<task>/``).
        split: which tasks' data to train on.
        behaviour: which behaviour policy's episodes (``expert`` or ``medium``).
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
        """Read a recipe file (or ``recipe.json`` inside a folder)."""
        path = Path(path)
        if path.is_dir():
            path = path / RECIPE_NAME
        if not path.is_file():
            raise FileNotFoundError(f"no recipe at {path}")
        data = json.loads(path.read_text())
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"{path}: unknown recipe keys {sorted(unknown)}")
        return cls(**data)

    def save(self, folder: str | Path) -> Path:
        """Write ``recipe.json`` into ``folder``."""
        path = Path(folder) / RECIPE_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path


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
    trajectories = data.trajectories(recipe.split, recipe.behaviour)
    config = DTConfig(obs_dim=trajectories[0].obs_dim, act_dim=trajectories[0].act_dim, task=recipe.task,
                      **recipe.model)
    policy = DTPolicy(config)
    train = dict(recipe.train)
    if steps is not None:
        train["steps"] = steps
    if checkpoint_dir is not None:
        train["checkpoint_dir"] = str(checkpoint_dir)
    bound = data.metadata["settings"].get("action_bound") if recipe.action_bounds else None
    bounds = (None, None) if bound is None else ([-b for b in bound], list(bound))
    start = time.perf_counter()
    Trainer(policy, trajectories, TrainConfig(progress=progress, **train), action_low=bounds[0],
            action_high=bounds[1]).train()
    seconds = time.perf_counter() - start
    if out is not None:
        policy.save_pretrained(out)
        recipe.save(out)
    return policy, seconds


def _command(args: Any) -> int:
    from .hub import zoo_entries

    source = Path(args.recipe)
    if not source.exists() and args.recipe in zoo_entries():
        source = zoo_entries()[args.recipe]
    recipe = Recipe.load(source)
    if args.dataset:
        recipe.dataset = args.dataset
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
