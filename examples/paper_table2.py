"""Table II of the paper on our data: zero-shot and k-shot DT on the in-distribution and OOD test tasks.

For each task family, the policy (a zoo entry by default) is evaluated on the 9
in-distribution and 9 out-of-distribution test tasks, zero-shot and after
fine-tuning on each task's first k expert demonstrations, with the zero,
medium, expert and ceiling (LQG / LQ tracking) references beside it. Results go
to ``results/table2-<task>.json``; ``--markdown`` prints the table rows.

    python examples/paper_table2.py he1 ac4 cm3 cdr burgers --kshot 10 --kshot-steps 50
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dtpolicy import DTPolicy
from dtpolicy.data.offline import OfflineDataset
from dtpolicy.evaluation import evaluate, kshot_factory, reference_seeds, summarize

PAPER = {  # Table II: DT (0-shot), DT (10-shot)
    ("he1", "test_in"): ("0.860 ± 0.107", "0.979 ± 0.134"), ("he1", "test_out"): ("0.728 ± 0.137", "1.017 ± 0.159"),
    ("ac4", "test_in"): ("0.679 ± 0.228", "0.651 ± 0.140"), ("ac4", "test_out"): ("0.626 ± 0.146", "1.129 ± 0.162"),
    ("cm3", "test_in"): ("1.120 ± 0.067", "1.255 ± 0.082"), ("cm3", "test_out"): ("1.270 ± 0.338", "1.455 ± 0.347"),
    ("cdr", "test_in"): ("0.403 ± 0.161", "1.013 ± 0.004"), ("cdr", "test_out"): ("0.597 ± 0.239", "1.010 ± 0.006"),
    ("burgers", "test_in"): ("0.663 ± 0.106", "1.203 ± 0.049"),
    ("burgers", "test_out"): ("0.626 ± 0.298", "1.071 ± 0.209"),
}


def run(task: str, policy_name: str, dataset_root: str, episodes: int, k: int, steps: int, seed: int) -> dict:
    dataset = OfflineDataset(dataset_root, task)
    policy = DTPolicy.from_pretrained(policy_name)
    out: dict = {"task": task, "policy": policy_name, "episodes": episodes, "k": k, "kshot_steps": steps}
    for split in ("test_in", "test_out"):
        refs = dataset.reference_returns(split)
        specs = dataset.specs(split)
        start = time.perf_counter()
        seeds = reference_seeds(dataset, split, episodes)  # the reference returns' own episodes
        zero_shot = summarize(evaluate(policy, task, split, 0, seed, specs=specs, name="DT 0-shot",
                                       progress=False, env_seeds=seeds), refs)
        t0 = time.perf_counter() - start
        start = time.perf_counter()
        k_shot = summarize(evaluate(kshot_factory(policy, dataset, split, k, steps, seed), task, split, 0, seed,
                                    specs=specs, name=f"DT {k}-shot", progress=False, env_seeds=seeds),
                           refs) if k else zero_shot
        tk = time.perf_counter() - start
        out[split] = {"zero_shot": zero_shot, "k_shot": k_shot, "seconds": {"zero_shot": t0, "k_shot": tk},
                      "references": {key: float(np.mean([r[key] for r in refs])) for key in
                                     ("zero", "medium", "expert") if refs[0].get(key) is not None}}
        print(f"{task} {split}: 0-shot {zero_shot['normalized_mean']:.3f} ± {zero_shot['normalized_std']:.3f} "
              f"| {k}-shot {k_shot['normalized_mean']:.3f} ± {k_shot['normalized_std']:.3f} "
              f"({t0:.0f} s + {tk:.0f} s)", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+")
    parser.add_argument("--policy", default=None,
                        help="policy to evaluate, '{task}' is replaced by the task (default: the task's zoo entry)")
    parser.add_argument("--dataset", default="datasets")
    parser.add_argument("--episodes", type=int, default=None,
                        help="reference episodes per task to run (default: all, on their simulator seeds)")
    parser.add_argument("--kshot", type=int, default=10, help="demonstrations for k-shot (0: zero-shot only)")
    parser.add_argument("--kshot-steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results")
    args = parser.parse_args()
    for task in args.tasks:
        policy = (args.policy or "{task}").format(task=task)
        result = run(task, policy, args.dataset, args.episodes, args.kshot, args.kshot_steps, args.seed)
        path = Path(args.out) / f"table2-{task}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2))
        for split in ("test_in", "test_out"):
            z, k = result[split]["zero_shot"], result[split]["k_shot"]
            paper = PAPER.get((task, split), ("-", "-"))
            print(f"| {task} | {'In.' if split == 'test_in' else 'Out.'} | {z['normalized_mean']:.3f} ± "
                  f"{z['normalized_std']:.3f} | {k['normalized_mean']:.3f} ± {k['normalized_std']:.3f} | "
                  f"{paper[0]} | {paper[1]} |")


if __name__ == "__main__":
    main()
