"""Offline-RL baselines of the paper's Table I: behaviour cloning (BC) and conservative Q-learning (CQL), from d3rlpy.

* :func:`to_mdp_dataset` converts our :class:`~dtpolicy.trajectory.Trajectory` lists to a d3rlpy ``MDPDataset``.
  Every stored episode ends at the time limit (diverged episodes are never stored), so the last step of each
  episode is a *timeout*, never a terminal: Q-learning bootstraps through it instead of treating the end of the
  horizon as an absorbing state. (d3rlpy samples ``T - 1`` transitions from a timed-out episode of ``T`` steps:
  the last one has no next observation.)
* :func:`train_baseline` trains ``"bc"`` or ``"cql"`` (continuous CQL with SAC's tanh-Gaussian actor) with
  observations standardised, actions scaled from the action bounds to [-1, 1] and rewards standardised, all with
  statistics of the training data (the reward scales of the five tasks differ by six orders of magnitude).
* :class:`BaselineController` wraps the trained algorithm with the controller interface of ``DTPolicy``:
  ``reset(target_return=None)``, batched ``act(obs, reward=None, episode_start=None)``, ``supports_batch``.
  It acts on the current observation only (memoryless, like the paper's baselines) and clips actions to the
  bounds.

Nothing is pickled: d3rlpy's ``save_model`` / ``.d3`` files are not used, and training logs nothing to disk
(``NoopAdapterFactory``). Needs the ``baselines`` extra (``pip install -e ".[baselines]"``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .trajectory import Trajectory

__all__ = ["ALGORITHMS", "BaselineConfig", "BaselineController", "to_mdp_dataset", "train_baseline"]

ALGORITHMS = ("bc", "cql")


def _check(trajectories: Sequence[Trajectory]) -> list[Trajectory]:
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("need at least one trajectory")
    if not all(isinstance(t, Trajectory) for t in trajectories):
        raise TypeError("trajectories must be dtpolicy.trajectory.Trajectory objects")
    o, a = trajectories[0].obs_dim, trajectories[0].act_dim
    bad = [i for i, t in enumerate(trajectories) if (t.obs_dim, t.act_dim) != (o, a)]
    if bad:
        raise ValueError(f"trajectories {bad[:5]} do not share obs_dim {o} / act_dim {a} of the first one")
    short = [i for i, t in enumerate(trajectories) if len(t) < 2]
    if short:
        raise ValueError(f"trajectories {short[:5]} have fewer than 2 steps (no transition to learn from)")
    return trajectories


def to_mdp_dataset(trajectories: Sequence[Trajectory]) -> Any:
    """A d3rlpy ``MDPDataset`` (continuous actions) of the episodes: float32 observations and actions, float32
    rewards, ``terminals`` all 0 and ``timeouts`` 1 at the last step of every episode."""
    import d3rlpy

    trajectories = _check(trajectories)
    obs = np.concatenate([t.observations for t in trajectories]).astype(np.float32)
    act = np.concatenate([t.actions for t in trajectories]).astype(np.float32)
    rew = np.concatenate([t.rewards for t in trajectories]).astype(np.float32).reshape(-1, 1)
    ends = np.cumsum([len(t) for t in trajectories]) - 1
    terminals = np.zeros(len(obs), dtype=np.float32)
    timeouts = np.zeros(len(obs), dtype=np.float32)
    timeouts[ends] = 1.0
    return d3rlpy.dataset.MDPDataset(obs, act, rew, terminals, timeouts=timeouts,
                                     action_space=d3rlpy.ActionSpace.CONTINUOUS)


@dataclass
class BaselineConfig:
    """Settings of a BC or CQL run (d3rlpy names; defaults as used for Table I).

    Attributes:
        algorithm: ``"bc"`` or ``"cql"``.
        steps: gradient steps.
        batch_size: transitions per step.
        hidden_units: hidden layers of every network (actor, critics, BC's policy); ReLU.
        learning_rate: BC's Adam learning rate.
        actor_learning_rate, critic_learning_rate, temp_learning_rate: CQL's (SAC part).
        alpha_learning_rate: CQL's Lagrangian alpha learning rate (0: alpha fixed at ``initial_alpha``).
        initial_alpha: CQL's alpha (multiplies ``conservative_weight``).
        conservative_weight: CQL's weight of the conservative (logsumexp - data Q) penalty.
        n_action_samples: actions sampled per state for CQL's logsumexp.
        gamma: discount factor.
        n_critics: CQL's Q ensemble size.
        seed: seeds d3rlpy (torch, numpy, random) for the run.
    """

    algorithm: str = "cql"
    steps: int = 1000
    batch_size: int = 256
    hidden_units: tuple[int, ...] = (256, 256)
    learning_rate: float = 1e-3
    actor_learning_rate: float = 1e-4
    critic_learning_rate: float = 3e-4
    temp_learning_rate: float = 1e-4
    alpha_learning_rate: float = 0.0
    initial_alpha: float = 1.0
    conservative_weight: float = 5.0
    n_action_samples: int = 10
    gamma: float = 0.99
    n_critics: int = 2
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if int(self.steps) < 1 or int(self.batch_size) < 1:
            raise ValueError(f"steps and batch_size must be >= 1, got {self.steps}, {self.batch_size}")
        self.hidden_units = tuple(int(h) for h in self.hidden_units)
        if not self.hidden_units or min(self.hidden_units) < 1:
            raise ValueError(f"hidden_units must be positive, got {self.hidden_units}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        d = asdict(self)
        d["hidden_units"] = list(self.hidden_units)
        return d


class BaselineController:
    """A trained d3rlpy algorithm as a memoryless controller: ``act`` maps the current observations to actions.

    Args:
        algo: a fitted d3rlpy algorithm (``predict`` returns actions in data units).
        action_low, action_high: ``(act_dim,)`` bounds the actions are clipped to.
        obs_dim: expected observation size.
        info: free-form metadata (algorithm, config, training time ...).
    """

    supports_batch = True

    def __init__(self, algo: Any, action_low: np.ndarray, action_high: np.ndarray, obs_dim: int,
                 info: dict[str, Any] | None = None) -> None:
        self.algo = algo
        self.action_low = np.asarray(action_low, dtype=np.float64).reshape(-1)
        self.action_high = np.asarray(action_high, dtype=np.float64).reshape(-1)
        if self.action_low.shape != self.action_high.shape or np.any(self.action_low > self.action_high):
            raise ValueError(f"invalid action bounds {self.action_low}, {self.action_high}")
        self.obs_dim = int(obs_dim)
        self.act_dim = len(self.action_low)
        self.info = dict(info or {})

    def reset(self, target_return: float | None = None) -> None:
        """Start new episodes (nothing to forget: the policy is memoryless; ``target_return`` is ignored)."""

    def act(self, obs: np.ndarray, reward: Any = None, episode_start: Any = None) -> np.ndarray:
        """Actions for ``obs`` of shape ``(n_envs, obs_dim)`` (or ``(obs_dim,)`` -> ``(act_dim,)``)."""
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        if single:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"obs must have shape (n_envs, {self.obs_dim}) or ({self.obs_dim},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("obs contains NaN or inf")
        u = np.asarray(self.algo.predict(x.astype(np.float32)), dtype=np.float64).reshape(len(x), self.act_dim)
        u = np.clip(u, self.action_low, self.action_high)
        return u[0] if single else u

    def __repr__(self) -> str:
        return f"BaselineController({self.info.get('algorithm', '?')}, obs_dim={self.obs_dim}, act_dim={self.act_dim})"


def _create(cfg: BaselineConfig, obs_mean: np.ndarray, obs_std: np.ndarray, low: np.ndarray, high: np.ndarray,
            rew_mean: float, rew_std: float) -> Any:
    import d3rlpy
    from d3rlpy.preprocessing import MinMaxActionScaler, StandardObservationScaler, StandardRewardScaler

    encoder = d3rlpy.models.VectorEncoderFactory(hidden_units=list(cfg.hidden_units))
    obs_scaler = StandardObservationScaler(mean=obs_mean, std=obs_std, eps=0.0)
    act_scaler = MinMaxActionScaler(minimum=low, maximum=high)
    if cfg.algorithm == "bc":
        return d3rlpy.algos.BCConfig(batch_size=cfg.batch_size, learning_rate=cfg.learning_rate,
                                     encoder_factory=encoder, observation_scaler=obs_scaler,
                                     action_scaler=act_scaler, **cfg.extra).create(device="cpu:0")
    return d3rlpy.algos.CQLConfig(
        batch_size=cfg.batch_size, gamma=cfg.gamma, actor_learning_rate=cfg.actor_learning_rate,
        critic_learning_rate=cfg.critic_learning_rate, temp_learning_rate=cfg.temp_learning_rate,
        alpha_learning_rate=cfg.alpha_learning_rate, initial_alpha=cfg.initial_alpha,
        conservative_weight=cfg.conservative_weight, n_action_samples=cfg.n_action_samples, n_critics=cfg.n_critics,
        actor_encoder_factory=encoder, critic_encoder_factory=encoder, observation_scaler=obs_scaler,
        action_scaler=act_scaler, reward_scaler=StandardRewardScaler(mean=rew_mean, std=rew_std, eps=0.0),
        **cfg.extra).create(device="cpu:0")


def train_baseline(trajectories: Sequence[Trajectory], config: BaselineConfig | None = None,
                   action_bound: Sequence[float] | np.ndarray | None = None) -> BaselineController:
    """Train BC or CQL on the episodes and return the controller (``info`` holds the config, the data statistics,
    the last logged losses and ``train_seconds``).

    Args:
        trajectories: the offline episodes (one task).
        config: :class:`BaselineConfig` (default: CQL, 1000 steps).
        action_bound: symmetric ``(act_dim,)`` bound (actions are scaled from [-bound, bound] to [-1, 1] and the
            controller clips to it); default: the largest ``|action|`` in the data per dimension.
    """
    import d3rlpy
    from d3rlpy.logging import NoopAdapterFactory

    cfg = config or BaselineConfig()
    trajectories = _check(trajectories)
    obs = np.concatenate([t.observations for t in trajectories])
    act = np.concatenate([t.actions for t in trajectories])
    rew = np.concatenate([t.rewards for t in trajectories])
    act_dim = act.shape[1]
    if action_bound is None:
        bound = np.abs(act).max(axis=0)
    else:
        bound = np.broadcast_to(np.asarray(action_bound, dtype=np.float64), (act_dim,)).copy()
    if not np.all(np.isfinite(bound)) or np.any(bound <= 0):
        raise ValueError(f"action bound must be positive and finite per dimension, got {bound}")
    obs_mean, obs_std = obs.mean(axis=0), obs.std(axis=0)
    obs_std = np.where(obs_std > 0, obs_std, 1.0)
    rew_mean, rew_std = float(rew.mean()), float(rew.std()) or 1.0
    d3rlpy.seed(int(cfg.seed))
    algo = _create(cfg, obs_mean.astype(np.float32), obs_std.astype(np.float32), (-bound).astype(np.float32),
                   bound.astype(np.float32), rew_mean, rew_std)
    dataset = to_mdp_dataset(trajectories)
    start = time.perf_counter()
    history = list(algo.fitter(dataset, n_steps=int(cfg.steps), n_steps_per_epoch=int(cfg.steps),
                               experiment_name=f"dtpolicy-{cfg.algorithm}", with_timestamp=False,
                               logger_adapter=NoopAdapterFactory(), show_progress=False,
                               save_interval=10**9))
    seconds = time.perf_counter() - start
    losses = {k: float(v) for k, v in history[-1][1].items() if not k.startswith("time_")} if history else {}
    info = {"algorithm": cfg.algorithm, "config": cfg.to_dict(), "train_seconds": seconds,
            "d3rlpy_version": d3rlpy.__version__, "final_metrics": losses, "n_episodes": len(trajectories),
            "n_steps_data": int(len(obs)), "obs_mean": obs_mean.tolist(), "obs_std": obs_std.tolist(),
            "reward_mean": rew_mean, "reward_std": rew_std, "action_bound": bound.tolist()}
    return BaselineController(algo, -bound, bound, obs.shape[1], info)
