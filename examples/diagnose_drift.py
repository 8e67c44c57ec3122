"""Where in an episode a policy loses to the expert: cost and action error per fifth of the episode.

    python examples/diagnose_drift.py ac4 --policy runs/zoo/ac4-actions     # the ac4 DT with action inputs
    python examples/diagnose_drift.py ac4                                   # the shipped ac4 (no action inputs)

Runs the policy and the task's expert on one test task's reference episodes (paired seeds), then prints
the mean reward per fifth of the episode for both, and how far the policy's actions are from the actions
the expert would take on the *policy's* observations.
"""

from __future__ import annotations

import argparse

import numpy as np

from dtpolicy import DTPolicy
from dtpolicy.behaviour.rollout import run_batch
from dtpolicy.behaviour.vec_env import batched_env
from dtpolicy.data.offline import OfflineDataset
from dtpolicy.evaluation import reference_seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("task")
    parser.add_argument("--policy", default=None, help="policy (default: the task's zoo entry)")
    parser.add_argument("--split", default="test_in")
    parser.add_argument("--index", type=int, default=0, help="test task index")
    parser.add_argument("--dataset", default="datasets")
    args = parser.parse_args()
    data = OfflineDataset(args.dataset, args.task)
    spec = data.specs(args.split)[args.index]
    seeds = reference_seeds(data, args.split)(spec)
    policy = DTPolicy.from_pretrained(args.policy or args.task)
    expert = data.policy(data.policy_name(args.split, spec.index, "expert"))
    runs = {}
    for name, controller in (("policy", policy), ("expert", expert)):
        env = batched_env(args.task, [spec] * len(seeds), divergence_threshold=1e10)
        runs[name] = run_batch(env, controller, seed=seeds)
    fifths = lambda x: np.array_split(x, 5, axis=1)  # noqa: E731
    for name, run in runs.items():
        per_fifth = [r.sum(axis=1).mean() for r in fifths(run.rewards)]
        print(f"{name:7s} return {run.returns.mean():.5g}; reward per fifth: "
              + " ".join(f"{v:.3g}" for v in per_fifth))
    expert.reset()
    obs, act = runs["policy"].observations, runs["policy"].actions
    expert_act = np.stack([expert.act(obs[:, t]) for t in range(obs.shape[1])], axis=1)
    error = np.abs(expert_act - act).mean(axis=-1)
    print("mean |a_policy - a_expert(o_policy)| per fifth: " + " ".join(f"{e.mean():.3g}" for e in fifths(error)))


if __name__ == "__main__":
    main()
