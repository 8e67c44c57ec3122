"""Per-step action latency: DTPolicy.act vs the transformers DecisionTransformerModel loop.

The reference is the documented inference pattern of Hugging Face's
``DecisionTransformerModel`` (the "get_action" loop of its docs and blog):
keep the whole history as tensors, append zero placeholders each step with
``torch.cat``, cut the last K steps, left-pad with a zero attention mask and
run the model. Both sides have the same size (layers, width, heads, K) and see
the same observations; the environment is left out so only the policy is timed.

Usage::

    python benchmarks/act_latency.py            # compact (3x128) and GPT-2-117M sizes
    python benchmarks/act_latency.py --quick    # compact only, fewer steps
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from transformers import DecisionTransformerConfig, DecisionTransformerModel

from dtpolicy import DTConfig, DTPolicy

SIZES = {
    "compact 3x128": dict(n_layer=3, n_head=1, n_embd=128),
    "gpt2-117M 12x768": dict(n_layer=12, n_head=12, n_embd=768),
}
OBS_DIM, ACT_DIM, K = 10, 5, 20


class HFReferenceLoop:
    """The transformers DecisionTransformerModel inference loop, batched over envs."""

    def __init__(self, n_layer: int, n_head: int, n_embd: int, n_envs: int, activation: str = "relu") -> None:
        config = DecisionTransformerConfig(state_dim=OBS_DIM, act_dim=ACT_DIM, hidden_size=n_embd, n_layer=n_layer,
                                           n_head=n_head, n_inner=4 * n_embd, max_length=K, max_ep_len=4096,
                                           activation_function=activation)
        self.model = DecisionTransformerModel(config).eval()
        self.n_envs = n_envs

    def reset(self, target_return: float) -> None:
        self.states = torch.zeros(self.n_envs, 0, OBS_DIM)
        self.actions = torch.zeros(self.n_envs, 0, ACT_DIM)
        self.rewards = torch.zeros(self.n_envs, 0)
        self.returns = torch.full((self.n_envs, 1), target_return)
        self.timesteps = torch.zeros(self.n_envs, 1, dtype=torch.long)
        self.t = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray, reward: np.ndarray | None) -> np.ndarray:
        if reward is not None:  # close the previous step, as the documented loop does
            self.rewards[:, -1] = torch.as_tensor(reward, dtype=torch.float32)
            step_reward = torch.as_tensor(reward, dtype=torch.float32)[:, None]
            self.returns = torch.cat([self.returns, self.returns[:, -1:] - step_reward], dim=1)
            self.t += 1
            self.timesteps = torch.cat([self.timesteps, torch.full((self.n_envs, 1), self.t)], dim=1)
        self.states = torch.cat([self.states, torch.as_tensor(obs, dtype=torch.float32)[:, None]], dim=1)
        self.actions = torch.cat([self.actions, torch.zeros(self.n_envs, 1, ACT_DIM)], dim=1)
        self.rewards = torch.cat([self.rewards, torch.zeros(self.n_envs, 1)], dim=1)
        states, actions = self.states[:, -K:], self.actions[:, -K:]
        returns, timesteps = self.returns[:, -K:, None], self.timesteps[:, -K:]
        pad = K - states.shape[1]
        mask = torch.cat([torch.zeros(self.n_envs, pad), torch.ones(self.n_envs, states.shape[1])], dim=1).long()
        left = lambda x: torch.cat([torch.zeros(x.shape[0], pad, *x.shape[2:], dtype=x.dtype), x], dim=1)  # noqa: E731
        _, action_preds, _ = self.model(states=left(states), actions=left(actions), rewards=None,
                                        returns_to_go=left(returns), timesteps=left(timesteps),
                                        attention_mask=mask, return_dict=False)
        action = action_preds[:, -1]
        self.actions[:, -1] = action
        return action.numpy()


def time_loop(policy, n_envs: int, steps: int, warmup: int, batched: bool) -> np.ndarray:
    """Per-step wall times (s) of ``policy.act`` over one episode of ``warmup + steps`` steps."""
    rng = np.random.default_rng(0)
    policy.reset(-10.0) if isinstance(policy, HFReferenceLoop) else policy.reset(target_return=-10.0)
    times = []
    reward = None
    for step in range(warmup + steps):
        obs = rng.normal(size=(n_envs, OBS_DIM)) if batched else rng.normal(size=OBS_DIM)
        if isinstance(policy, HFReferenceLoop) and not batched:
            obs = obs[None]
        start = time.perf_counter()
        policy.act(obs, reward)
        elapsed = time.perf_counter() - start
        if step >= warmup:
            times.append(elapsed)
        reward = -rng.random(n_envs) if batched or isinstance(policy, HFReferenceLoop) else -float(rng.random())
    return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="compact size only, fewer steps")
    parser.add_argument("--steps", type=int, default=None, help="timed steps per case (default: by size)")
    args = parser.parse_args()
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; obs_dim={OBS_DIM} act_dim={ACT_DIM} K={K}")
    print("HF loop: DecisionTransformerModel with its default ReLU MLPs, and with GPT-2's gelu_new (as dtpolicy)")
    print(f"{'size':18} {'envs':>4} {'dtpolicy median/p90 ms':>24} {'HF relu median/p90':>20} {'speedup':>8} "
          f"{'HF gelu median/p90':>20} {'speedup':>8}")
    for name, size in SIZES.items():
        if args.quick and name != "compact 3x128":
            continue
        big = size["n_embd"] > 128
        for n_envs in (1, 64):
            steps = args.steps or ((6 if n_envs > 1 else 40) if big else (60 if args.quick else 300))
            warmup = 2 if big else 20
            ours = DTPolicy(DTConfig(obs_dim=OBS_DIM, act_dim=ACT_DIM, context_length=K, use_timestep=True,
                                     max_timestep=4096, dropout=0.1, **size))
            refs = [HFReferenceLoop(**size, n_envs=n_envs, activation=a) for a in ("relu", "gelu_new")]
            t_ours = time_loop(ours, n_envs, steps, warmup, batched=n_envs > 1)
            cells = []
            m_ours = np.median(t_ours) * 1e3
            for ref in refs:
                t_ref = time_loop(ref, n_envs, steps, warmup, batched=True)
                m_ref, p_ref = np.median(t_ref) * 1e3, np.percentile(t_ref, 90) * 1e3
                cells.append(f"{m_ref:>10.2f} / {p_ref:<8.2f} {m_ref / m_ours:>7.2f}x")
            print(f"{name:18} {n_envs:>4} {m_ours:>12.2f} / {np.percentile(t_ours, 90) * 1e3:<9.2f} " + " ".join(cells),
                  flush=True)

if __name__ == "__main__":
    main()
