"""Table I of the paper on our data: a single control task learned from offline demonstrations (DT vs BC vs CQL).

For each task, on the single-task dataset (``datasets/<task>/single``: the nominal system, written by
``python -m dtpolicy.data.single``; collected here first if missing), every method x dataset (expert, medium) is
trained with each seed and scored on the 50 recorded reference episodes (their simulator seeds, so every policy
meets the very episodes the expert and medium reference returns were measured on). Score = (R - R_medium) /
(R_expert - R_medium) of the mean return over the 50 episodes; the table reports mean +- std (ddof 0) over the
training seeds, beside the paper's Table I.

* DT: our DTPolicy / Trainer with the zoo architecture (3 layers x 64, 2 heads, K = 20, timestep embedding),
  prompted with the best return in its training data (the Trainer's default target return).
* BC, CQL: d3rlpy 2.6 (dtpolicy.baselines), memoryless, on standardised observations, actions scaled to [-1, 1]
  and (CQL) standardised rewards.

Every finished run is stored in ``results/table1-<task>.json`` at once and skipped when the script is run again
with the same settings, so an interrupted run continues where it stopped.

    python examples/paper_table1.py he1 ac4 cm3 cdr burgers
    python examples/paper_table1.py he1 ac4 cm3 cdr burgers --markdown     # rows from the stored results only
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

PAPER = {  # Table I: (CQL, BC, DT, DT w/ co-training)
    ("expert", "he1"): ("1.013 ± 0.074", "1.025 ± 0.060", "1.044 ± 0.040", "1.042 ± 0.036"),
    ("expert", "ac4"): ("1.209 ± 0.240", "0.692 ± 0.695", "1.410 ± 0.086", "1.275 ± 0.087"),
    ("expert", "cm3"): ("1.146 ± 0.148", "0.895 ± 0.290", "1.243 ± 0.235", "0.997 ± 0.224"),
    ("expert", "cdr"): ("1.017 ± 0.042", "-0.016 ± 0.571", "0.990 ± 0.018", "0.997 ± 0.017"),
    ("expert", "burgers"): ("1.171 ± 0.220", "1.070 ± 0.312", "1.210 ± 0.167", "1.319 ± 0.076"),
    ("medium", "he1"): ("0.339 ± 0.297", "-0.724 ± 0.348", "0.527 ± 0.143", "0.590 ± 0.124"),
    ("medium", "ac4"): ("0.127 ± 0.240", "-0.309 ± 0.677", "0.547 ± 0.210", "0.583 ± 0.224"),
    ("medium", "cm3"): ("0.050 ± 0.334", "0.376 ± 0.483", "0.499 ± 0.189", "0.609 ± 0.203"),
    ("medium", "cdr"): ("0.037 ± 0.078", "-0.440 ± 0.364", "-0.049 ± 0.097", "-0.026 ± 0.079"),
    ("medium", "burgers"): ("0.225 ± 0.178", "0.234 ± 0.171", "0.371 ± 0.086", "0.501 ± 0.151"),
}
PAPER_COLUMN = {"cql": 0, "bc": 1, "dt": 2}
METHODS = ("cql", "bc", "dt")
DATASETS = ("expert", "medium")
DT_MODEL = {"context_length": 20, "n_layer": 3, "n_head": 2, "n_embd": 64, "dropout": 0.1, "use_timestep": True,
            "max_timestep": 128}  # zoo/<task>/recipe.json
DT_TRAIN = {"batch_size": 64, "learning_rate": 1e-3, "weight_decay": 1e-4, "grad_clip": 0.25}


def settings(args: argparse.Namespace, method: str) -> dict[str, Any]:
    """The settings of one method's runs (a stored run with other settings is redone)."""
    if method == "dt":
        out = {"model": DT_MODEL, "train": {**DT_TRAIN, "steps": args.dt_steps}}
        if args.dt_target != "best":
            out["target"] = args.dt_target
        return out
    from dtpolicy.baselines import BaselineConfig

    if method == "bc":
        cfg = BaselineConfig(algorithm="bc", steps=args.bc_steps, batch_size=256, hidden_units=(256, 256))
    else:
        cfg = BaselineConfig(algorithm="cql", steps=args.cql_steps, batch_size=256,
                             hidden_units=tuple(args.cql_hidden), actor_learning_rate=args.cql_actor_lr,
                             extra={"initial_temperature": args.cql_temperature})
    out = cfg.to_dict()
    out.pop("seed")
    return out


def train(method: str, data: Any, trajectories: list, cfg: dict[str, Any], seed: int) -> tuple[Any, float, dict]:
    """(controller, training seconds, extra info)."""
    bound = data.action_bound
    if method == "dt":
        from dtpolicy import DTConfig, DTPolicy
        from dtpolicy.training import TrainConfig, Trainer

        policy = DTPolicy(DTConfig(obs_dim=trajectories[0].obs_dim, act_dim=trajectories[0].act_dim, task=data.task,
                                   **cfg["model"]))
        start = time.perf_counter()
        result = Trainer(policy, trajectories, TrainConfig(seed=seed, progress=False, **cfg["train"]),
                         action_low=list(-bound), action_high=list(bound)).train()
        seconds = time.perf_counter() - start
        returns = [t.episode_return for t in trajectories]  # the prompt: the best (default) or mean training return
        policy.config.target_return = float(np.mean(returns) if cfg.get("target", "best") == "mean" else max(returns))
        return policy, seconds, {"target_return": float(policy.config.target_return),
                                 "final_loss": float(np.mean(result.losses[-50:]))}
    from dtpolicy.baselines import BaselineConfig, train_baseline

    ctrl = train_baseline(trajectories, BaselineConfig(**{**cfg, "seed": seed}), bound)
    return ctrl, ctrl.info["train_seconds"], {"final_metrics": ctrl.info["final_metrics"]}


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def summarize(out: dict) -> None:
    out["summary"] = {}
    for method in METHODS:
        for dataset in DATASETS:
            runs = [r for r in out["runs"].values() if r["method"] == method and r["dataset"] == dataset]
            if not runs:
                continue
            scores = np.array([r["score"] for r in runs])
            out["summary"][f"{method}/{dataset}"] = {
                "mean": float(scores.mean()), "std": float(scores.std()), "scores": scores.tolist(),
                "seeds": [r["seed"] for r in runs], "train_seconds": [r["train_seconds"] for r in runs],
                "mean_return": float(np.mean([r["mean_return"] for r in runs])),
                "diverged": int(sum(r["diverged"] for r in runs))}


def run_task(task: str, args: argparse.Namespace) -> dict:
    import torch

    from dtpolicy.data.single import SingleTaskDataset, collect_single
    from dtpolicy.evaluation import run_seeded_episodes

    torch.set_num_threads(1)
    path = Path(args.dataset) / task / "single" / "metadata.json"
    if not path.is_file():
        collect_single(task, args.dataset)
    data = SingleTaskDataset(args.dataset, task)
    refs = data.reference_returns()
    seeds = data.reference_seeds()
    out_path = Path(args.out) / f"table1-{task}.json"
    out = json.loads(out_path.read_text()) if out_path.is_file() else {}
    out.update({"task": task, "spec": data.metadata["spec"], "references": refs, "n_reference_episodes": len(seeds),
                "score": "(R - medium) / (expert - medium), R = mean return over the reference episodes"})
    out.setdefault("runs", {})
    for dataset in args.datasets:
        trajectories = data.trajectories(dataset)
        for method in args.methods:
            cfg = settings(args, method)
            for seed in args.seeds:
                key = f"{method}/{dataset}/{seed}"
                if key in out["runs"] and out["runs"][key]["settings"] == json.loads(json.dumps(cfg)):
                    continue
                ctrl, seconds, extra = train(method, data, trajectories, cfg, seed)
                start = time.perf_counter()
                returns, diverged = run_seeded_episodes(ctrl, data.spec, seeds)
                eval_seconds = time.perf_counter() - start
                mean = float(np.mean(returns))
                out["runs"][key] = {"method": method, "dataset": dataset, "seed": seed, "settings": cfg,
                                    "score": float(data.normalized_score(mean)), "mean_return": mean,
                                    "returns": returns.tolist(), "diverged": int(diverged.sum()),
                                    "train_seconds": seconds, "eval_seconds": eval_seconds,
                                    "n_train_episodes": len(trajectories), **extra}
                summarize(out)
                _write(out_path, out)
                print(f"{task} {dataset} {method} seed {seed}: score {out['runs'][key]['score']:.3f} "
                      f"(return {mean:.4g}; train {seconds:.0f} s, eval {eval_seconds:.1f} s)", flush=True)
    summarize(out)
    _write(out_path, out)
    return out


def markdown(tasks: list[str], root: str) -> list[str]:
    rows = ["| Dataset | Task | CQL (ours) | CQL (paper) | BC (ours) | BC (paper) | DT (ours) | DT (paper) |",
            "|---|---|---|---|---|---|---|---|"]
    for dataset in DATASETS:
        for task in tasks:
            path = Path(root) / f"table1-{task}.json"
            summary = json.loads(path.read_text()).get("summary", {}) if path.is_file() else {}
            cells = []
            for method in METHODS:
                s = summary.get(f"{method}/{dataset}")
                ours = "-" if s is None else f"{s['mean']:.3f} ± {s['std']:.3f}" + (
                    f" ({len(s['scores'])} seeds)" if len(s["scores"]) != 3 else "")
                cells += [ours, PAPER[(dataset, task)][PAPER_COLUMN[method]]]
            rows.append(f"| {dataset.capitalize()} | {task} | " + " | ".join(cells) + " |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+")
    parser.add_argument("--dataset", default="datasets")
    parser.add_argument("--out", default="results")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=DATASETS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--dt-steps", type=int, default=300)
    parser.add_argument("--dt-target", default="best", choices=["best", "mean"],
                        help="DT's return prompt: the best (default) or the mean return of its training data")
    parser.add_argument("--bc-steps", type=int, default=1000)
    parser.add_argument("--cql-steps", type=int, default=2000)
    parser.add_argument("--cql-hidden", nargs="+", type=int, default=[64, 64])
    parser.add_argument("--cql-actor-lr", type=float, default=3e-4)
    parser.add_argument("--cql-temperature", type=float, default=0.1, help="CQL's initial SAC temperature")
    parser.add_argument("--markdown", action="store_true", help="only print the table rows of the stored results")
    args = parser.parse_args()
    tasks = [t.lower() for t in args.tasks]
    if not args.markdown:
        import structlog

        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))  # d3rlpy's logs
        for task in tasks:
            run_task(task, args)
    print("\n".join(markdown(tasks, args.out)))


if __name__ == "__main__":
    main()
