"""Table II's Prompt-DT column on our data: a trajectory-prompted DT (Xu et al. 2022) on the test tasks.

For each task family a Prompt-DT (``dtpolicy.prompt_dt``; the zoo's architecture and optimiser, window
K = 20 plus a prompt of 2 segments x 5 steps) is trained on the expert episodes of the 30 training tasks
and saved to ``runs/prompt-dt/<task>`` (an existing model there is reused; an interrupted training resumes
from ``runs/prompt-dt/<task>-checkpoint``). It is then evaluated on the 9 in-distribution and 9
out-of-distribution test tasks with the protocol of ``examples/paper_table2.py`` (the dataset's reference
episodes and simulator seeds; normalised expert = 1, medium = 0; mean ± std over the 9 tasks). Each
episode's prompt is drawn from the task's first k = 10 expert demonstrations; no gradient step at test
time. Results go to ``results/table2-prompt-dt-<task>.json``; markdown rows are printed.

    OMP_NUM_THREADS=1 python examples/paper_table2_prompt_dt.py he1 ac4 cm3 cdr burgers --steps 1500
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from dtpolicy.data.offline import OfflineDataset
from dtpolicy.evaluation import evaluate, reference_seeds, summarize
from dtpolicy.prompt_dt import (
    PROMPT_CONFIG_NAME,
    PromptSettings,
    load_prompt_dt,
    prompt_dt_factory,
    save_prompt_dt,
    train_prompt_dt,
)
from dtpolicy.recipes import Recipe
from dtpolicy.training import TrainConfig

PAPER = {  # Table II: Prompt DT
    ("he1", "test_in"): "-0.384 ± 0.077", ("he1", "test_out"): "-0.010 ± 0.013",
    ("ac4", "test_in"): "1.012 ± 0.063", ("ac4", "test_out"): "-0.585 ± 0.028",
    ("cm3", "test_in"): "1.151 ± 0.176", ("cm3", "test_out"): "-1.000 ± 0.000",
    ("cdr", "test_in"): "1.144 ± 0.058", ("cdr", "test_out"): "-0.466 ± 0.050",
    ("burgers", "test_in"): "1.154 ± 0.071", ("burgers", "test_out"): "0.168 ± 0.129",
}


def train_or_load(task: str, dataset: OfflineDataset, settings: PromptSettings, steps: int, runs: Path,
                  seed: int) -> tuple:
    folder = runs / task
    if (folder / PROMPT_CONFIG_NAME).is_file():
        model, saved, info = load_prompt_dt(folder)
        if saved != settings:
            raise ValueError(f"{folder} holds a Prompt-DT with {saved}, not {settings}; remove it or change "
                             "--runs")
        print(f"{task}: loaded {folder} ({info.get('steps')} steps)", flush=True)
        return model, info
    recipe = Recipe.load(Path("zoo") / task)  # the zoo's architecture and optimiser
    model_cfg = dict(recipe.model)
    settings_k = model_cfg.get("context_length", settings.context_length)
    if settings_k != settings.context_length:
        raise ValueError(f"zoo recipe window {settings_k} != --window {settings.context_length}")
    train = {**recipe.train, "steps": steps, "seed": seed}
    bound = dataset.metadata["settings"].get("action_bound") if recipe.action_bounds else None
    low, high = (None, None) if bound is None else ([-b for b in bound], list(bound))
    tasks = [dataset.trajectories("train", "expert", i) for i in range(len(dataset.specs("train")))]
    model, result, seconds = train_prompt_dt(
        tasks, settings, model_cfg,
        TrainConfig(checkpoint_dir=str(runs / f"{task}-checkpoint"), progress=False, **train),
        action_low=low, action_high=high, task=task)
    info = {"task": task, "steps": steps, "train": train, "train_seconds": seconds,
            "resumed_from": result.resumed_from, "final_loss": result.losses[-1] if result.losses else None,
            "mean_loss_last_100": float(np.mean(result.losses[-100:])) if result.losses else None,
            "training_data": f"{recipe.dataset}/{task} train expert, {len(tasks)} tasks"}
    save_prompt_dt(model, settings, folder, info)
    print(f"{task}: trained {steps} steps in {seconds:.0f} s"
          + (f" (resumed from step {result.resumed_from})" if result.resumed_from else "")
          + f" -> {folder}", flush=True)
    return model, info


def run(task: str, args: argparse.Namespace, settings: PromptSettings) -> dict:
    dataset = OfflineDataset(args.dataset, task)
    model, info = train_or_load(task, dataset, settings, args.steps, Path(args.runs), args.seed)
    out: dict = {"task": task, "method": "Prompt-DT", "model": str(Path(args.runs) / task),
                 "prompt_task_shift": args.wrong_prompt,
                 "settings": asdict(settings), "prompt_length": settings.prompt_length, "k": args.kshot,
                 "episodes": args.episodes, "training": info}
    for split in ("test_in", "test_out"):
        refs = dataset.reference_returns(split)
        start = time.perf_counter()
        factory = prompt_dt_factory(model, settings, dataset, split, args.kshot, args.seed,
                                    prompt_task_shift=args.wrong_prompt)
        name = f"Prompt-DT ({args.kshot} demos" + (f", prompts of task i+{args.wrong_prompt})" if args.wrong_prompt
                                                    else ")")
        result = evaluate(factory, task, split, 0, args.seed, specs=dataset.specs(split), name=name,
                          progress=False, env_seeds=reference_seeds(dataset, split, args.episodes))
        summary = summarize(result, refs)
        seconds = time.perf_counter() - start
        out[split] = {"prompt_dt": summary, "seconds": seconds,
                      "references": {key: float(np.mean([r[key] for r in refs])) for key in
                                     ("zero", "medium", "expert") if refs[0].get(key) is not None}}
        print(f"{task} {split}: Prompt-DT {summary['normalized_mean']:.3f} ± {summary['normalized_std']:.3f} "
              f"(worst task {min(summary['normalized']):.3f}, diverged {sum(summary['diverged'])}, "
              f"{seconds:.0f} s)", flush=True)
    return out


def dt_columns(results: Path, task: str, split: str) -> tuple[str, str]:
    path = results / f"table2-{task}.json"
    if not path.is_file():
        return "-", "-"
    data = json.loads(path.read_text())[split]
    return tuple(f"{data[key]['normalized_mean']:.3f} ± {data[key]['normalized_std']:.3f}"
                 for key in ("zero_shot", "k_shot"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+")
    parser.add_argument("--dataset", default="datasets")
    parser.add_argument("--runs", default="runs/prompt-dt", help="where the trained models go")
    parser.add_argument("--steps", type=int, default=1500, help="training steps (the zoo DT used 2500)")
    parser.add_argument("--segments", type=int, default=2, help="prompt segments J")
    parser.add_argument("--segment-length", type=int, default=5, help="steps per prompt segment")
    parser.add_argument("--window", type=int, default=20, help="the DT window K")
    parser.add_argument("--episodes", type=int, default=None,
                        help="reference episodes per task to run (default: all, on their simulator seeds)")
    parser.add_argument("--kshot", type=int, default=10, help="demonstrations the prompts are drawn from")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--wrong-prompt", type=int, default=0, metavar="SHIFT",
                        help="ablation: prompt test task i with the demonstrations of task i+SHIFT (mod 9); "
                             "writes table2-prompt-dt-<task>-shift<SHIFT>.json")
    parser.add_argument("--out", default="results")
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = PromptSettings(args.window, args.segments, args.segment_length)
    rows = []
    for task in args.tasks:
        result = run(task, args, settings)
        suffix = f"-shift{args.wrong_prompt}" if args.wrong_prompt else ""
        path = Path(args.out) / f"table2-prompt-dt-{task}{suffix}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2))
        for split in ("test_in", "test_out"):
            s = result[split]["prompt_dt"]
            zero, kshot = dt_columns(Path(args.out), task, split)
            rows.append(f"| {'In.' if split == 'test_in' else 'Out.'} | {task} | {s['normalized_mean']:.3f} ± "
                        f"{s['normalized_std']:.3f} | {PAPER.get((task, split), '-')} | {zero} | {kshot} |")
    print("| split | task | Prompt-DT (ours) | Prompt-DT (paper) | DT 0-shot (ours) | DT 10-shot (ours) |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
