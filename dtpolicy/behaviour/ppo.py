"""Training the demonstrators with stable-baselines3 PPO on the batched simulators.

* :func:`observation_stats` fixes the observation normalisation of a task (exported with every actor).
* :func:`train_base` trains one PPO on a list of task specs (rows cycle through them), snapshotting the actor
  every few rollouts; the snapshots are the candidates for the "medium" policy, the last one is the "expert".
* :func:`finetune` continues a trained PPO (actor, critic and reward-normalisation statistics) on one task.
* :func:`evaluate` scores a :class:`~dtpolicy.behaviour.policy.BehaviourPolicy` with seeded batched episodes.

Nothing here pickles: a trained agent is kept as :class:`PPOState` (the SB3 policy's ``state_dict`` and the reward
statistics), written with safetensors + JSON by :meth:`PPOState.save`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..envs import TaskSpec
from .policy import BehaviourPolicy, write_folder_atomically
from .rollout import run_batch
from .vec_env import BatchedVecEnv, batched_env

__all__ = ["PPOConfig", "PPOState", "Snapshot", "TrainResult", "evaluate", "finetune", "observation_stats",
           "seed_for", "train_base"]


def seed_for(*parts: Any) -> int:
    """A 63-bit seed derived from ``parts`` (ints, strings) with ``numpy.random.SeedSequence``."""
    key = tuple(int(p) if isinstance(p, (int, np.integer)) else zlib.crc32(str(p).encode()) for p in parts)
    return int(np.random.SeedSequence(0, spawn_key=key).generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


@dataclass
class PPOConfig:
    """PPO and training-loop settings (SB3 names where they exist).

    Attributes:
        n_envs: rows of the batched simulator (all reset together; rows cycle through the training specs).
        n_steps: rollout length per row; ``None``: the task's horizon (a rollout is then exactly one episode per
            row).
        lr_schedule: ``"constant"`` or ``"linear"`` (decays to 0 at the end of training, SB3's
            ``progress_remaining``).
        batch_size, n_epochs, learning_rate, gamma, gae_lambda, clip_range, ent_coef, vf_coef, max_grad_norm:
            as in ``stable_baselines3.PPO``.
        log_std_init: initial log-std of the Gaussian in normalised action units (actions are clipped to [-1, 1]).
        net_arch: hidden sizes of the separate actor and critic MLPs.
        activation: ``"tanh"`` or ``"relu"``.
        norm_reward: wrap the env in ``VecNormalize(norm_obs=False, norm_reward=True)`` (reward scales differ by
            five orders of magnitude between tasks).
        clip_obs: clip of the normalised observations.
        total_steps: environment steps of the base training.
        snapshot_every: snapshot the actor every this many rollouts (medium candidates).
        finetune_steps: environment steps of each per-task fine-tuning.
        finetune_learning_rate: learning rate of the fine-tuning.
        finetune_n_envs: rows while fine-tuning (all on the one task).
    """

    n_envs: int = 64
    n_steps: int | None = None
    batch_size: int = 512
    n_epochs: int = 10
    learning_rate: float = 3e-4
    lr_schedule: str = "constant"
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -0.5
    net_arch: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    norm_reward: bool = True
    clip_obs: float = 10.0
    total_steps: int = 200_000
    snapshot_every: int = 1
    finetune_steps: int = 20_000
    finetune_learning_rate: float = 1e-4
    finetune_n_envs: int = 32

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOConfig:
        """Inverse of :meth:`to_dict` (unknown keys raise ``TypeError``)."""
        d = dict(data)
        if "net_arch" in d:
            d["net_arch"] = tuple(d["net_arch"])
        return cls(**d)

    def replace(self, **changes: Any) -> PPOConfig:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


@dataclass
class PPOState:
    """A trained PPO agent without pickle: policy ``state_dict`` (numpy) + reward statistics + config.

    Attributes:
        tensors: the SB3 policy's ``state_dict`` as float32 numpy arrays.
        ret_rms: ``{"mean", "var", "count"}`` of ``VecNormalize``'s return statistics (``None`` without it).
        config: the :class:`PPOConfig` it was trained with.
        obs_mean, obs_std, action_scale: the env normalisation it was trained with.
        steps: environment steps it was trained for.
    """

    tensors: dict[str, np.ndarray]
    ret_rms: dict[str, Any] | None
    config: PPOConfig
    obs_mean: np.ndarray
    obs_std: np.ndarray
    action_scale: np.ndarray
    steps: int

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``ppo_state.safetensors`` + ``ppo_state.json`` into ``folder`` atomically."""
        from safetensors.numpy import save

        meta = {"format": "dtpolicy-ppo-state-v1", "ret_rms": self.ret_rms, "config": self.config.to_dict(),
                "obs_mean": self.obs_mean.tolist(), "obs_std": self.obs_std.tolist(),
                "action_scale": self.action_scale.tolist(), "steps": int(self.steps)}
        tensors = {k: np.ascontiguousarray(v) for k, v in self.tensors.items()}
        return write_folder_atomically(folder, {"ppo_state.json": json.dumps(meta, indent=2).encode(),
                                                "ppo_state.safetensors": save(tensors)})

    @classmethod
    def load(cls, folder: str | os.PathLike) -> PPOState:
        """Read what :meth:`save` wrote."""
        from safetensors.numpy import load_file

        folder = Path(folder)
        meta = json.loads((folder / "ppo_state.json").read_text())
        tensors = load_file(str(folder / "ppo_state.safetensors"))
        return cls(tensors=dict(tensors), ret_rms=meta["ret_rms"], config=PPOConfig.from_dict(meta["config"]),
                   obs_mean=np.asarray(meta["obs_mean"]), obs_std=np.asarray(meta["obs_std"]),
                   action_scale=np.asarray(meta["action_scale"]), steps=int(meta["steps"]))


@dataclass
class Snapshot:
    """The agent at one point of training: its actor and its full state (to continue from it)."""

    steps: int
    policy: BehaviourPolicy
    state: PPOState


@dataclass
class TrainResult:
    """Output of :func:`train_base` / :func:`finetune`.

    Attributes:
        state: the final agent.
        policy: its actor (stochastic, unseeded).
        snapshots: :class:`Snapshot` taken during training (base training only), the last one is the final agent.
        wall_time: seconds spent.
        train_returns: mean raw return of each finished batch of training episodes, with its step count.
    """

    state: PPOState
    policy: BehaviourPolicy
    snapshots: list[Snapshot] = field(default_factory=list)
    wall_time: float = 0.0
    train_returns: list[tuple[int, float]] = field(default_factory=list)


def observation_stats(task: str, specs: Sequence[TaskSpec], action_scale: np.ndarray, seed: int,
                      n_rows: int = 128, action_noise: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Fixed observation normalisation: mean and std of observations under zero and random actions.

    Half the rows use zero control, half Gaussian actions with std ``action_noise * action_scale`` (clipped to
    the bound), over the given specs (cycled). Stds below 1e-8 are raised to 1e-8 (ac4's outputs are ~1e-3).
    """
    rows = [specs[i % len(specs)] for i in range(n_rows)]
    env = batched_env(task, rows, seed=None, rng="shared")
    scale = np.asarray(action_scale, dtype=float)

    class _Noise:
        def __init__(self) -> None:
            self.rng = np.random.default_rng(seed)

        def reset(self) -> None:
            pass

        def act(self, obs: np.ndarray, reward: Any = None) -> np.ndarray:
            u = self.rng.standard_normal((len(obs), len(scale))) * action_noise * scale
            u[: len(obs) // 2] = 0.0
            return np.clip(u, -scale, scale)

    batch = run_batch(env, _Noise(), seed=seed)
    obs = batch.observations[~batch.diverged].reshape(-1, env.n_observation)
    mean = obs.mean(axis=0)
    std = np.maximum(obs.std(axis=0), 1e-8)
    return mean, std


def _make_vec(task: str, specs: Sequence[TaskSpec], n_envs: int, cfg: PPOConfig, action_scale: np.ndarray,
              obs_mean: np.ndarray, obs_std: np.ndarray, seed: int) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    rows = [specs[i % len(specs)] for i in range(n_envs)]
    vec = BatchedVecEnv(batched_env(task, rows, rng="shared"), action_scale, obs_mean, obs_std,
                        clip_obs=cfg.clip_obs, seed=seed)
    if cfg.norm_reward:
        return VecNormalize(vec, training=True, norm_obs=False, norm_reward=True, gamma=cfg.gamma)
    return vec


def _new_ppo(vec: Any, cfg: PPOConfig, n_steps: int, n_envs: int, learning_rate: float, seed: int) -> Any:
    import torch
    from stable_baselines3 import PPO

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[cfg.activation]
    batch = min(cfg.batch_size, n_steps * n_envs)
    lr: Any = learning_rate
    if cfg.lr_schedule == "linear":
        def lr(progress_remaining: float) -> float:
            return learning_rate * progress_remaining
    elif cfg.lr_schedule != "constant":
        raise ValueError(f"lr_schedule must be 'constant' or 'linear', got {cfg.lr_schedule!r}")
    return PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=batch, n_epochs=cfg.n_epochs, learning_rate=lr,
               gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
               vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, seed=seed, device="cpu", verbose=0,
               policy_kwargs={"net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)},
                              "activation_fn": act, "log_std_init": cfg.log_std_init})


def _ret_rms(vec: Any) -> dict[str, Any] | None:
    if not hasattr(vec, "ret_rms"):
        return None
    r = vec.ret_rms
    return {"mean": float(np.asarray(r.mean)), "var": float(np.asarray(r.var)), "count": float(r.count)}


def _state_of(model: Any, vec: Any, cfg: PPOConfig, obs_mean: np.ndarray, obs_std: np.ndarray,
              action_scale: np.ndarray, steps: int) -> PPOState:
    tensors = {k: v.detach().cpu().numpy().astype(np.float32).copy() for k, v in model.policy.state_dict().items()}
    return PPOState(tensors, _ret_rms(vec), cfg, np.asarray(obs_mean, float), np.asarray(obs_std, float),
                    np.asarray(action_scale, float), int(steps))


def _actor(model: Any, cfg: PPOConfig, action_scale: np.ndarray, obs_mean: np.ndarray, obs_std: np.ndarray,
           info: dict[str, Any]) -> BehaviourPolicy:
    return BehaviourPolicy.from_sb3(model.policy, action_scale, obs_mean, obs_std, clip_obs=cfg.clip_obs,
                                    info=dict(info))


def _horizon(task: str, spec: TaskSpec) -> int:
    from ..envs.tasks import SETTINGS

    return int(SETTINGS[spec.task]["n_steps"])


def _learn(model: Any, vec: Any, total_steps: int, on_rollout: Callable[[int], None] | None) -> None:
    from stable_baselines3.common.callbacks import BaseCallback

    class _Snap(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rollouts = 0

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            if on_rollout is not None:
                on_rollout(self.rollouts)

    model.learn(total_timesteps=int(total_steps), callback=_Snap(), progress_bar=False)


def _inner_vec(vec: Any) -> BatchedVecEnv:
    return vec.venv if hasattr(vec, "venv") else vec


def train_base(task: str, specs: Sequence[TaskSpec], cfg: PPOConfig, action_scale: np.ndarray, seed: int,
               info: dict[str, Any] | None = None, progress: Callable[[int], None] | None = None) -> TrainResult:
    """Train one PPO on ``specs`` (rows cycle through them) for ``cfg.total_steps`` steps.

    Args:
        task: task name.
        specs: training specs (e.g. the 30 ``train`` members, or the nominal spec).
        cfg: settings.
        action_scale: the task's action bound per action dimension.
        seed: seeds SB3 (torch, sampling) and the simulator's episodes.
        info: metadata copied into every exported actor's ``info``.
        progress: called with the number of environment steps done after every rollout.

    Returns:
        the final state and actor, and the snapshots (every ``cfg.snapshot_every`` rollouts, plus the initial one
        at step 0 and the final one).
    """
    import torch

    t0 = time.perf_counter()
    torch.set_num_threads(1)
    scale = np.asarray(action_scale, dtype=float)
    obs_mean, obs_std = observation_stats(task, specs, scale, seed=seed_for(seed, "obs-stats"))
    n_steps = cfg.n_steps or _horizon(task, specs[0])
    vec = _make_vec(task, specs, cfg.n_envs, cfg, scale, obs_mean, obs_std, seed=seed_for(seed, "episodes"))
    model = _new_ppo(vec, cfg, n_steps, cfg.n_envs, cfg.learning_rate, seed=seed_for(seed, "ppo") % 2**31)
    per_rollout = n_steps * cfg.n_envs
    base_info = dict(info or {})
    def snap(steps: int) -> Snapshot:
        return Snapshot(steps, _actor(model, cfg, scale, obs_mean, obs_std, {**base_info, "steps": steps}),
                        _state_of(model, vec, cfg, obs_mean, obs_std, scale, steps))

    snapshots = [snap(0)]

    def on_rollout(k: int) -> None:
        steps = k * per_rollout
        if k % cfg.snapshot_every == 0:
            snapshots.append(snap(steps))
        if progress is not None:
            progress(steps)

    _learn(model, vec, cfg.total_steps, on_rollout)
    steps = int(model.num_timesteps)
    if snapshots[-1].steps != steps:
        snapshots.append(snap(steps))
    inner = _inner_vec(vec)
    train_returns = [((i + 1) * inner.num_envs * inner.env.n_steps, float(r.mean()))
                     for i, r in enumerate(inner.episode_returns)]
    final = snapshots[-1]
    return TrainResult(final.state, final.policy, snapshots, time.perf_counter() - t0, train_returns)


def finetune(base: PPOState, task: str, spec: TaskSpec, seed: int, steps: int | None = None,
             info: dict[str, Any] | None = None) -> TrainResult:
    """Continue ``base`` on one task for ``steps`` (default ``base.config.finetune_steps``) environment steps.

    The actor, critic, log-std and reward statistics start from ``base``; the optimiser starts afresh with
    ``finetune_learning_rate``; observation normalisation and action bounds stay those of ``base``.
    """
    import torch

    t0 = time.perf_counter()
    torch.set_num_threads(1)
    cfg = base.config
    n_envs = cfg.finetune_n_envs
    n_steps = cfg.n_steps or _horizon(task, spec)
    vec = _make_vec(task, [spec], n_envs, cfg, base.action_scale, base.obs_mean, base.obs_std,
                    seed=seed_for(seed, "episodes"))
    if base.ret_rms is not None and hasattr(vec, "ret_rms"):
        vec.ret_rms.mean = np.asarray(base.ret_rms["mean"], dtype=np.float64)
        vec.ret_rms.var = np.asarray(base.ret_rms["var"], dtype=np.float64)
        vec.ret_rms.count = float(base.ret_rms["count"])
    model = _new_ppo(vec, cfg, n_steps, n_envs, cfg.finetune_learning_rate, seed=seed_for(seed, "ppo") % 2**31)
    model.policy.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in base.tensors.items()})
    total = int(cfg.finetune_steps if steps is None else steps)
    if total > 0:
        _learn(model, vec, total, None)
    done = int(model.num_timesteps)
    policy = _actor(model, cfg, base.action_scale, base.obs_mean, base.obs_std,
                    {**(info or {}), "steps": base.steps + done, "finetune_steps": done})
    state = _state_of(model, vec, cfg, base.obs_mean, base.obs_std, base.action_scale, base.steps + done)
    inner = _inner_vec(vec)
    train_returns = [((i + 1) * inner.num_envs * inner.env.n_steps, float(r.mean()))
                     for i, r in enumerate(inner.episode_returns)]
    return TrainResult(state, policy, [], time.perf_counter() - t0, train_returns)


def evaluate(policy: Any, task: str, specs: Sequence[TaskSpec], episodes: int, seed: int,
             deterministic: bool | None = None) -> np.ndarray:
    """Returns of ``episodes`` seeded episodes on each spec, shape ``(len(specs), episodes)``.

    ``policy`` is any batched controller; a :class:`BehaviourPolicy` is copied (so its RNG is untouched), with
    ``deterministic`` overriding its mode and its sampling seeded from ``seed``. Diverged episodes are NaN.
    """
    rows = [s for s in specs for _ in range(episodes)]
    env = batched_env(task, rows)
    if isinstance(policy, BehaviourPolicy):
        policy = policy.copy(deterministic=deterministic, seed=seed_for(seed, "policy-noise"))
    batch = run_batch(env, policy, seed=seed_for(seed, "episodes"), record=False)
    returns = np.where(batch.diverged, np.nan, batch.returns)
    return returns.reshape(len(specs), episodes)
