"""Assemble zoo entries: a trained policy + its recipe + a model card with the measured scores.

    python examples/publish_zoo.py he1 ac4 --runs runs/zoo --results results --out zoo
    python examples/publish_zoo.py he1-shared ac4-shared --results results/shared   # adapters over `backbone`
    python examples/publish_zoo.py backbone                                          # the shared backbone

Reads the policy trained by ``dtpolicy train <recipe> --out runs/zoo/<entry>`` (or the shared recipe's
``runs/zoo/`` outputs), the Table II results written by ``examples/paper_table2.py`` and the training log,
and writes ``zoo/<entry>/`` (the policy files, the recipe and a README.md whose ``model-index`` holds the
scores).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

from huggingface_hub import EvalResult

from dtpolicy import DTPolicy
from dtpolicy.multitask import is_backbone_folder
from dtpolicy.recipes import Recipe, SharedRecipe, load_recipe

DATA = {"expert": "the expert (PPO) episodes", "lqg": "the model-based demonstrations (finite-horizon LQG on each "
        "task's own model, `datasets/{task}/lqg`, see `dtpolicy.data.model_based`)",
        "expert+lqg": "the expert (PPO) episodes and the model-based (LQG) demonstrations"}


def describe(entry: str, task: str, recipe: Recipe | SharedRecipe) -> tuple[str, str, str]:
    """(what the model is, its recipe line, how to reproduce it)."""
    if isinstance(recipe, SharedRecipe):
        what = (f"It is a LoRA adapter (r = {recipe.adapter.get('lora', {}).get('r', 32)}) with its own embeddings "
                f"and action head over the shared backbone `{recipe.name}` (a compact GPT-2 trained jointly on "
                f"{', '.join(recipe.tasks)}, on {DATA[recipe.behaviour].format(task='<task>')} of each family's "
                f"30 training tasks); the adapter was then trained on `datasets/{task}` alone. Loading it resolves "
                f"`{recipe.name}` from the zoo. The training time below is the adapter's; the joint stage of the "
                f"backbone took about 72 min of wall clock, shared with other jobs on 2 CPU cores.")
        line = (f"`recipe.json` of `{recipe.name}`: backbone {json.dumps(recipe.backbone)}, per-task "
                f"{json.dumps(recipe.model)}, joint training {json.dumps(recipe.train)}, adapter "
                f"{json.dumps(recipe.adapter)}.")
        cmd = f"dtpolicy train {recipe.name} --out runs/zoo                # the backbone and every adapter"
        return what, line, cmd
    what = f"It was trained from scratch on {DATA[recipe.behaviour].format(task=task)} of the 30 training tasks."
    if "lqg" in recipe.behaviour.split("+"):
        what += (" Its demonstrators are better than the expert that defines score 1, so it scores above 1 "
                 "zero-shot; k-shot fine-tuning on the (PPO) expert's demonstrations pulls it back towards that "
                 "expert, so use it zero-shot.")
    if recipe.model.get("action_inputs") is False:
        what += (" Its past actions are not fed back to it (`action_inputs: false`): conditioned on returns and "
                 "observations only, it cannot copy its own previous action (copycat imitation), which on ac4 "
                 "raised the 0-shot score from 0.88 to 0.97.")
    line = f"`recipe.json` in this folder: model {json.dumps(recipe.model)}, training {json.dumps(recipe.train)}."
    return what, line, f"dtpolicy train {entry} --out runs/zoo/{entry}               # this model"


def card(entry: str, task: str, recipe: Recipe | SharedRecipe, results: dict,
         train_seconds: float | None) -> tuple[dict, str]:
    evals, rows = [], []
    for split, label in (("test_in", "in-distribution"), ("test_out", "out-of-distribution")):
        r = results[split]
        protocols = (("zero_shot", "0-shot"), ("k_shot", f"{results['k']}-shot")) if results["k"] else (
            ("zero_shot", "0-shot"),)
        for key, shot in protocols:
            s = r[key]
            evals.append(EvalResult(task_type="reinforcement-learning", dataset_type=f"dtpolicy/{task}",
                                    dataset_name=f"{task} {label} test tasks", dataset_split=split,
                                    metric_type="normalized_score", metric_value=round(s["normalized_mean"], 4),
                                    metric_name=f"normalized score, {shot} (expert = 1, medium = 0)"))
            ceiling = f"{s['ceiling_fraction_mean']:.1%}" if "ceiling_fraction_mean" in s else "-"
            rows.append(f"| {label} | {shot} | {s['normalized_mean']:.3f} ± {s['normalized_std']:.3f} | {ceiling} |")
    refs = "\n".join(
        f"| {split} | " + " | ".join(f"{results[split]['references'].get(k, float('nan')):.4g}"
                                     for k in ("zero", "medium", "expert")) + " |"
        for split in ("test_in", "test_out"))
    what, recipe_line, train_cmd = describe(entry, task, recipe)
    kshot_line = (f"{results['k']}-shot: LoRA fine-tuning on the task's first {results['k']} expert demonstrations "
                  f"for {results['kshot_steps']} steps." if results["k"] else "k-shot adaptation was not measured.")
    body = f"""A Decision Transformer controller for the controlgym task family `{task}` (the paper's multi-task
setting), evaluated on 9 in-distribution and 9 out-of-distribution unseen tasks of `datasets/{task}`.
{what}

## Scores

Normalised return (expert PPO = 1, early-stopped PPO = 0), mean ± std over the 9 tasks of each split, on
the dataset's reference episodes (same simulator seeds as the reference returns). "Ceiling" is the share of
the way from zero control to the optimal model-based controller (LQG / LQ tracking) where one exists.
{kshot_line}

| split | protocol | normalised score | ceiling |
|---|---|---|---|
{chr(10).join(rows)}

Reference mean returns (zero / medium / expert):

| split | zero | medium | expert |
|---|---|---|---|
{refs}

## Recipe

{recipe_line}
Training time: {f'{train_seconds:.0f} s' if train_seconds else 'not recorded'} on 2 CPU cores (one thread).

## Reproduce

```bash
dtpolicy collect {task}                                   # the dataset (already in datasets/{task})
{train_cmd}
python examples/paper_table2.py {task} --policy {entry} --kshot {results['k']} --kshot-steps {results['kshot_steps']}
```
"""
    return {"model_name": f"dtpolicy-{entry}", "eval_results": evals, "datasets": [f"dtpolicy/{task}"]}, body


def recipe_of(entry: str, runs: Path, zoo: Path) -> Recipe | SharedRecipe:
    """The recipe that trained ``entry``: beside it, or (an adapter) beside its shared backbone."""
    for folder in (runs / entry, zoo / entry):
        if (folder / "recipe.json").is_file():
            return load_recipe(folder)
    base = DTPolicy.from_pretrained(runs / entry).config.base_policy
    if base and (runs / base / "recipe.json").is_file():
        return load_recipe(runs / base)
    raise FileNotFoundError(f"no recipe for {entry} in {runs} or {zoo}")


def publish_backbone(name: str, runs: Path, out: Path) -> Path:
    """Copy a shared backbone folder (config, weights, card, recipe) into the zoo."""
    source = runs / name
    if not is_backbone_folder(source):
        raise ValueError(f"{source} is not a shared backbone folder")
    target = out / name
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("entries", nargs="+", help="zoo entry names (folders under --runs)")
    parser.add_argument("--runs", default="runs/zoo")
    parser.add_argument("--results", default="results", help="folder holding table2-<task>.json")
    parser.add_argument("--logs", default="runs/logs")
    parser.add_argument("--out", default="zoo")
    args = parser.parse_args()
    runs, out = Path(args.runs), Path(args.out)
    for entry in args.entries:
        if is_backbone_folder(runs / entry):
            print(f"wrote {publish_backbone(entry, runs, out)}")
            continue
        recipe = recipe_of(entry, runs, out)
        policy = DTPolicy.from_pretrained(runs / entry)
        task = policy.config.task
        results = json.loads((Path(args.results) / f"table2-{task}.json").read_text())
        log = Path(args.logs) / f"train-{entry}.log"
        match = re.search(r"trained \S+ in (\d+) s", log.read_text()) if log.is_file() else None
        metadata, body = card(entry, task, recipe, results, float(match.group(1)) if match else None)
        folder = policy.save_pretrained(out / entry, model_card_metadata=metadata, model_card_body=body)
        if isinstance(recipe, Recipe):
            recipe.save(folder)
        print(f"wrote {folder}")


if __name__ == "__main__":
    main()
