"""Load a pretrained controller from the bundled zoo and run it in a plain Gymnasium loop.

    python examples/zoo_quickstart.py              # he1, one unseen out-of-distribution task
    python examples/zoo_quickstart.py cm3 --split test_in --episodes 5

Prints the DT's mean return beside zero control on the same episodes.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import dtpolicy.envs  # noqa: F401  (registers the dtpolicy/<task>-v0 ids)
from dtpolicy import DTPolicy
from dtpolicy.envs import task_family
from dtpolicy.references import ZeroController


def run(env: gym.Env, controller, seeds: list[int]) -> float:
    """Mean return of ``controller`` (``reset()`` + ``act(obs, reward)``) over the seeded episodes."""
    returns = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        controller.reset()
        reward, total = None, 0.0
        while True:
            action = controller.act(obs, reward)  # reward: what the previous action earned
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            if terminated or truncated:
                break
        returns.append(total)
    return float(np.mean(returns))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("task", nargs="?", default="he1", choices=["he1", "ac4", "cm3", "cdr", "burgers"])
    parser.add_argument("--split", default="test_out", choices=["test_in", "test_out"])
    parser.add_argument("--index", type=int, default=0, help="which test task of the split")
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()

    policy = DTPolicy.from_pretrained(args.task)
    print(policy)
    spec = task_family(args.task, args.split)[args.index]
    env = gym.make(f"dtpolicy/{args.task}-v0", params=spec)
    seeds = list(range(1000, 1000 + args.episodes))
    dt, zero = run(env, policy, seeds), run(env, ZeroController(env.action_space.shape[0]), seeds)
    print(f"{spec.name}: mean return over {args.episodes} episodes: DT {dt:.4g} | zero control {zero:.4g}")


if __name__ == "__main__":
    main()
