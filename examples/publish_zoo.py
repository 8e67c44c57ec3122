"""Assemble zoo entries: a trained policy + its recipe + a model card with the measured scores.

    python examples/publish_zoo.py he1 ac4 --runs runs/zoo --results results --out zoo

Reads the policy trained by ``dtpolicy train <task> --out runs/zoo/<task>``, the Table II results written
by ``examples/paper_table2.py`` and the training log, and writes ``zoo/<task>/`` (the policy files, the
recipe and a README.md whose ``model-index`` holds the scores).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

from huggingface_hub import EvalResult

from dtpolicy import DTPolicy
from dtpolicy.recipes import Recipe


def card(task: str, recipe: Recipe, results: dict, train_seconds: float | None) -> tuple[dict, str]:
    evals, rows = [], []
    for split, label in (("test_in", "in-distribution"), ("test_out", "out-of-distribution")):
        r = results[split]
        for key, shot in (("zero_shot", "0-shot"), ("k_shot", f"{results['k']}-shot")):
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
    body = f"""A Decision Transformer controller for the controlgym task family `{task}` (the paper's multi-task
setting): trained on the expert episodes of the 30 training tasks of `datasets/{task}`, evaluated on 9
in-distribution and 9 out-of-distribution unseen tasks.

## Scores

Normalised return (expert PPO = 1, early-stopped PPO = 0), mean ± std over the 9 tasks of each split, on
the dataset's reference episodes (same simulator seeds as the reference returns). "Ceiling" is the share of
the way from zero control to the optimal model-based controller (LQG / LQ tracking) where one exists.
{results['k']}-shot: LoRA fine-tuning on the task's first {results['k']} expert demonstrations for
{results['kshot_steps']} steps.

| split | protocol | normalised score | ceiling |
|---|---|---|---|
{chr(10).join(rows)}

Reference mean returns (zero / medium / expert):

| split | zero | medium | expert |
|---|---|---|---|
{refs}

## Recipe

`recipe.json` in this folder: model {json.dumps(recipe.model)}, training {json.dumps(recipe.train)}.
Training time: {f'{train_seconds:.0f} s' if train_seconds else 'not recorded'} on 2 CPU cores (one thread).

## Reproduce

```bash
dtpolicy collect {task}                                   # the dataset (already in datasets/{task})
dtpolicy train {task} --out runs/zoo/{task}               # this model
python examples/paper_table2.py {task} --kshot {results['k']} --kshot-steps {results['kshot_steps']}
```
"""
    return {"model_name": f"dtpolicy-{task}", "eval_results": evals, "datasets": [f"dtpolicy/{task}"]}, body


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+")
    parser.add_argument("--runs", default="runs/zoo")
    parser.add_argument("--results", default="results")
    parser.add_argument("--logs", default="runs/logs")
    parser.add_argument("--out", default="zoo")
    args = parser.parse_args()
    for task in args.tasks:
        recipe = Recipe.load(Path(args.out) / task)
        policy = DTPolicy.from_pretrained(Path(args.runs) / task)
        results = json.loads((Path(args.results) / f"table2-{task}.json").read_text())
        log = Path(args.logs) / f"train-{task}.log"
        match = re.search(r"trained \S+ in (\d+) s", log.read_text()) if log.is_file() else None
        metadata, body = card(task, recipe, results, float(match.group(1)) if match else None)
        folder = policy.save_pretrained(Path(args.out) / task, model_card_metadata=metadata, model_card_body=body)
        recipe.save(folder)
        print(f"wrote {folder}")


if __name__ == "__main__":
    main()
