"""Small shared builders for the tests: tiny policies and toy demonstrations."""

from __future__ import annotations

import numpy as np

from dtpolicy import DTConfig, DTPolicy, Trajectory
from dtpolicy.envs import ScalarLinearEnv, linear_feedback_gain
from dtpolicy.rollout import FunctionController, rollout

TINY = dict(n_layer=1, n_head=2, n_embd=32, context_length=8, max_timestep=64)


def tiny_policy(obs_dim: int = 3, act_dim: int = 2, seed: int = 0, **overrides) -> DTPolicy:
    import torch

    torch.manual_seed(seed)
    return DTPolicy(DTConfig(obs_dim=obs_dim, act_dim=act_dim, **{**TINY, **overrides}))


def random_trajectories(n: int, length: int, obs_dim: int = 3, act_dim: int = 2, seed: int = 0) -> list[Trajectory]:
    rng = np.random.default_rng(seed)
    return [
        Trajectory(rng.normal(size=(length, obs_dim)), rng.normal(size=(length, act_dim)), -rng.random(length))
        for _ in range(n)
    ]


def demonstrations(b: float, n: int, seed: int, noise: float = 0.3) -> list[Trajectory]:
    """Noisy LQR demonstrations on the scalar linear task with input gain ``b``."""
    env = ScalarLinearEnv(b=b)
    gain = linear_feedback_gain(env.a, env.b, env.control_cost)
    rng = np.random.default_rng(seed)
    return rollout(env, FunctionController(lambda o: -gain * o + noise * rng.standard_normal(1)), n, seed=seed)
