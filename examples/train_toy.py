"""Train a small Decision Transformer on demonstrations of a toy control task and run it in a gym loop.

The task is ``dtpolicy/toy-linear-v0``: a scalar unstable linear system with a
noisy sensor. Demonstrations come from an LQR controller with exploration
noise; the DT is trained on them, saved, loaded back and run in an ordinary
Gymnasium loop, then compared with zero control and the demonstrator.

    python examples/train_toy.py                 # ~1 minute on 2 CPU cores
    python examples/train_toy.py --steps 100     # quicker smoke run
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import dtpolicy.envs  # noqa: F401  (registers dtpolicy/toy-linear-v0)
from dtpolicy import DTConfig, DTPolicy, TrainConfig, Trainer
from dtpolicy.envs import linear_feedback_gain
from dtpolicy.rollout import FunctionController, mean_return, rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100, help="demonstration episodes")
    parser.add_argument("--steps", type=int, default=600, help="training steps")
    parser.add_argument("--out", default="runs/toy-dt", help="where to save the trained policy")
    args = parser.parse_args()

    env = gym.make("dtpolicy/toy-linear-v0")
    inner = env.unwrapped
    gain = linear_feedback_gain(inner.a, inner.b, inner.control_cost)
    rng = np.random.default_rng(0)
    demonstrator = FunctionController(lambda obs: -gain * obs + 0.3 * rng.standard_normal(1))
    demos = rollout(env, demonstrator, args.episodes, seed=0)
    print(f"collected {len(demos)} demonstrations, mean return {mean_return(demos):.3f}")

    policy = DTPolicy(DTConfig(obs_dim=1, act_dim=1, n_layer=2, n_embd=64, context_length=10, task="toy-linear"))
    Trainer(policy, demos, TrainConfig(steps=args.steps, warmup_steps=50, learning_rate=1e-3)).train()
    policy.save_pretrained(args.out)
    policy = DTPolicy.from_pretrained(args.out)
    print(f"saved and reloaded {policy}")

    # the product loop: reset once per episode, act on every observation with the last reward
    returns = []
    for seed in range(1000, 1020):
        obs, info = env.reset(seed=seed)
        policy.reset()
        reward, total = None, 0.0
        while True:
            action = policy.act(obs, reward)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            if terminated or truncated:
                break
        returns.append(total)

    zero = rollout(env, FunctionController(lambda obs: np.zeros(1)), 20, seed=1000)
    expert = rollout(env, FunctionController(lambda obs: -gain * obs), 20, seed=1000)
    print(f"mean return over 20 episodes: DT {np.mean(returns):.3f} | noisy demonstrator {mean_return(demos):.3f} "
          f"| noise-free LQR {mean_return(expert):.3f} | zero control {mean_return(zero):.3f}")


if __name__ == "__main__":
    main()
