"""Batched numpy simulators for controlgym's linear, convection-diffusion-reaction and Burgers tasks.

controlgym steps one environment at a time in Python (Burgers about 250 steps/s, CDR about 4,300, the linear
tasks 11-17k on one core). The classes here step ``N`` independent episodes at once, each row with its own
parameters, and reproduce controlgym's trajectories to floating-point round-off:

* :class:`BatchedLinearEnv` -- ``controlgym.envs.LinearControlEnv`` (he1, ac4, cm3, ...), per-row ``A``/``B2``
  (any of its matrices may differ per row).
* :class:`BatchedCDREnv` -- ``convection_diffusion_reaction``: the exact per-step linear map
  ``x' = A x + B2 u + w`` with ``A`` precomputed per (nu, c, zeta) exactly as controlgym does.
* :class:`BatchedBurgersEnv` -- ``burgers``: controlgym's ETDRK4 scheme (contour-integral coefficients
  precomputed per ``nu``), the FFTs vectorised over the batch.

Random numbers. With ``rng="per_row"`` (the default) every row owns a ``numpy.random.Generator`` and makes the
same draws in the same order as a controlgym env would, so row ``i`` after ``reset(seed=s)`` is the trajectory of
``controlgym_env.reset(seed=int(batched.row_seeds[i]))`` (an int ``s`` is expanded into per-row seeds with
``numpy.random.SeedSequence``; a sequence of ints is used as the row seeds directly). controlgym draws every noise
vector with ``rng.multivariate_normal(0, c*I)``, which consumes exactly ``dim`` standard normals and multiplies
them by ``sqrt(c)``; since a step always consumes the same number of normals, the draws of a whole episode are
taken in one call per row at reset (bit-identical to drawing them step by step). ``rng="shared"`` uses a single
generator for the whole batch (same distribution, not controlgym's stream; faster resets for the linear tasks).

Episode semantics mirror controlgym: ``step(u_t)`` returns the observation of the state *before* the transition
and the reward of ``(x_t, u_t)``; ``terminated`` is the time limit (``step_count >= n_steps``), ``truncated`` is the
reward leaving ``(-reward_limit, reward_limit)``. On top of that a row whose state becomes non-finite or exceeds
``divergence_threshold`` in absolute value is flagged in ``info["diverged"]`` (sticky until the next reset), reported
as ``truncated`` and frozen at its last good state, so no NaN/inf ever reaches the caller. All rows share one step
counter; call :meth:`reset` to start new episodes for the whole batch.

Build from controlgym-style parameter dicts (``make_batched("burgers", [{"diffusivity_constant": 0.01,
"control_sup_width": 0.1}, ...], n_state=64, ...)``) or from constructed controlgym envs (:func:`from_envs`, which
continues from their current states and RNG states). Construction mirrors controlgym's constructors: a PDE batch
resets once (so a per-row ``"seed"`` parameter means what controlgym's ``seed`` means), a linear batch samples a
first state without observation noise.

Measured against controlgym 1.0.0 (tests/test_batched.py, benchmarks/env_throughput.py): max abs differences
<= 3e-14 on states/observations for the linear tasks and CDR, ~5e-13 after 100 Burgers steps (the Burgers algebra
is regrouped, see :class:`BatchedBurgersEnv`); throughput at N = 256 about 100x controlgym for he1/ac4/CDR, 30x
for cm3 and 25x for Burgers on one core.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Mapping, Sequence
from types import ModuleType
from typing import Any, Literal

import gymnasium
import numpy as np

__all__ = [
    "BatchedControlEnv",
    "BatchedLinearEnv",
    "BatchedCDREnv",
    "BatchedBurgersEnv",
    "GroupedLinearMap",
    "make_batched",
    "from_envs",
    "LINEAR_IDS",
    "PDE_IDS",
    "BURGERS_DEFAULTS",
    "CDR_DEFAULTS",
    "control_support",
    "sensor_indices",
]

LINEAR_IDS: tuple[str, ...] = (
    "toy", "ac1", "ac2", "ac3", "ac4", "ac5", "ac6", "ac7", "ac8", "ac9", "ac10", "bdt1", "bdt2", "cbm", "cdp",
    "cm1", "cm2", "cm3", "cm4", "cm5", "dis1", "dis2", "dlr", "he1", "he2", "he3", "he4", "he5", "he6", "iss",
    "je1", "je2", "lah", "pas", "psm", "rea", "umv",
)  # fmt: skip
PDE_IDS: tuple[str, ...] = ("burgers", "convection_diffusion_reaction")

RngMode = Literal["per_row", "shared"]
SeedLike = int | Sequence[int] | None


def _import_controlgym() -> ModuleType:
    """Import controlgym without leaking its process-wide ``warnings.filterwarnings("error")``."""
    with warnings.catch_warnings():
        import controlgym  # noqa: F401  (the filter it installs is undone when the block exits)
        import controlgym.envs as cg_envs
    return cg_envs


def _mvn_factor_diag(cov_scale: float, dim: int) -> np.ndarray:
    """Diagonal of numpy's ``multivariate_normal`` factor for ``cov_scale * I`` (``sqrt(s)[:, None] * vh``).

    ``Generator.multivariate_normal(mean, cov)`` draws ``z = standard_normal(dim)`` and returns
    ``z @ (sqrt(s)[:, None] * vh) + mean`` with ``(u, s, vh) = svd(cov)``. For ``cov = c * I`` the factor is diagonal
    with exact zeros off the diagonal, so ``z * diag`` reproduces it bit for bit.
    """
    if dim == 0:
        return np.zeros(0)
    cov = float(cov_scale) * np.identity(dim)
    _, s, vh = np.linalg.svd(cov)
    factor = np.sqrt(s)[:, None] * vh
    diag = np.diag(factor).copy()
    if np.any(factor - np.diag(diag)):
        raise ValueError(f"unexpected non-diagonal multivariate_normal factor for cov {cov_scale} * I")
    return diag


def _copy_generator(gen: np.random.Generator) -> np.random.Generator:
    """An independent generator in the same state as ``gen`` (same bit generator type)."""
    copy = np.random.Generator(type(gen.bit_generator)())
    copy.bit_generator.state = gen.bit_generator.state
    return copy


class GroupedLinearMap:
    """Row-wise linear map ``y_i = M_i x_i`` for a batch whose rows share a few distinct matrices.

    Rows with bit-identical matrices are grouped; one group is a single GEMM, a few groups are a GEMM each, and
    many groups fall back to a stacked ``matmul``. All-zero matrices are skipped.
    """

    def __init__(self, matrices: np.ndarray | Sequence[np.ndarray], n_rows: int) -> None:
        """``matrices``: one ``(p, q)`` matrix shared by all rows, or ``n_rows`` of them (``(n_rows, p, q)``)."""
        arr = np.asarray(matrices)
        if arr.ndim == 2:
            unique = arr[None].copy()
            gid = np.zeros(n_rows, dtype=np.intp)
        elif arr.ndim == 3 and arr.shape[0] == n_rows:
            keys: dict[bytes, int] = {}
            gid = np.empty(n_rows, dtype=np.intp)
            first: list[int] = []
            for i in range(n_rows):
                key = np.ascontiguousarray(arr[i]).tobytes()
                if key not in keys:
                    keys[key] = len(first)
                    first.append(i)
                gid[i] = keys[key]
            unique = arr[first].copy()
        else:
            raise ValueError(f"expected a (p, q) matrix or {n_rows} of them, got shape {arr.shape}")
        self.n_rows = n_rows
        self.unique = unique
        self.group_of_row = gid
        self.n_groups = unique.shape[0]
        self.shape = unique.shape[1:]
        self.is_zero = not np.any(unique)
        self._rows = [np.flatnonzero(gid == g) for g in range(self.n_groups)]
        self._unique_t = np.ascontiguousarray(np.swapaxes(unique, 1, 2))
        # a few groups: one GEMM per group; many: stacked gemv
        self._stacked = unique[gid] if self.n_groups > 1 and self.n_groups * 4 > n_rows else None

    def matrix(self, row: int) -> np.ndarray:
        """The matrix of ``row``."""
        return self.unique[self.group_of_row[row]]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Apply to ``x`` of shape ``(n_rows, q)``; returns ``(n_rows, p)``."""
        p = self.shape[0]
        dtype = np.result_type(self.unique.dtype, x.dtype)
        if self.is_zero:
            return np.zeros((x.shape[0], p), dtype=dtype)
        if self.n_groups == 1:
            return x @ self._unique_t[0]
        if self._stacked is not None:
            return np.matmul(self._stacked, x[:, :, None])[:, :, 0]
        out = np.empty((x.shape[0], p), dtype=dtype)
        for g, rows in enumerate(self._rows):
            out[rows] = x[rows] @ self._unique_t[g]
        return out


def _row_quadratic(x: np.ndarray, mx: np.ndarray) -> np.ndarray:
    """``sum_j x_ij * mx_ij`` per row."""
    return np.einsum("ij,ij->i", x, mx)


class BatchedControlEnv:
    """Common machinery of the batched simulators: seeding, predrawn noise, divergence masks, episode bookkeeping.

    Subclasses define the dynamics. Public API::

        obs, info = env.reset(seed=None, state=None)      # obs (N, n_observation)
        obs, rewards, terminated, truncated, info = env.step(actions)   # actions (N, n_action)

    ``rewards`` is ``(N,)`` float64, ``terminated``/``truncated`` ``(N,)`` bool, ``info`` holds ``"state"``
    (``(N, n_state)``, the state after the step, as controlgym's ``info["state"]``), ``"diverged"`` (``(N,)`` bool)
    and ``"step"``.
    """

    family: str = ""

    def __init__(
        self,
        n_envs: int,
        n_state: int,
        n_action: int,
        n_observation: int,
        n_steps: int,
        step_noise_dim: int,
        reward_limit: np.ndarray,
        action_limit: float,
        observation_limit: float,
        seed: SeedLike = None,
        row_seeds: Sequence[int | None] | None = None,
        rng: RngMode = "per_row",
        divergence_threshold: float = 1e100,
    ) -> None:
        """Set up the shared bookkeeping; see subclasses for the parameters that matter."""
        if n_envs < 1:
            raise ValueError("need at least one row")
        if rng not in ("per_row", "shared"):
            raise ValueError(f"rng must be 'per_row' or 'shared', got {rng!r}")
        self.n_envs = int(n_envs)
        self.n_state = int(n_state)
        self.n_action = int(n_action)
        self.n_observation = int(n_observation)
        self.n_steps = int(n_steps)
        self.rng_mode = rng
        self.divergence_threshold = float(divergence_threshold)
        self.reward_limit = np.broadcast_to(np.asarray(reward_limit, dtype=float), (self.n_envs,)).copy()
        self._step_noise_dim = int(step_noise_dim)
        self.single_action_space = gymnasium.spaces.Box(-action_limit, action_limit, (self.n_action,), dtype=float)
        self.single_observation_space = gymnasium.spaces.Box(
            -observation_limit, observation_limit, (self.n_observation,), dtype=float
        )
        self.row_seeds: list[int | None] = [None] * self.n_envs
        self._gens: list[np.random.Generator] = []
        self._shared_gen: np.random.Generator | None = None
        self._seed_generators(seed, row_seeds)
        self.step_count = 0
        self._state: np.ndarray | None = None
        self._noise: np.ndarray = np.empty((self.n_envs, 0, self._step_noise_dim))
        self._noise_pos = 0
        self.diverged = np.zeros(self.n_envs, dtype=bool)
        self.diverged_at = np.full(self.n_envs, -1, dtype=np.int64)

    # ----------------------------------------------------------------------------------------------- seeding
    def _seed_generators(self, seed: SeedLike, row_seeds: Sequence[int | None] | None = None) -> None:
        """(Re)create the generators. ``seed`` int -> per-row seeds from ``SeedSequence(seed)``; list -> as given."""
        if self.rng_mode == "shared":
            self._shared_gen = np.random.default_rng(seed)
            self.row_seeds = [None] * self.n_envs
            return
        if seed is None:
            seeds: list[int | None] = list(row_seeds) if row_seeds is not None else [None] * self.n_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(s) for s in np.random.SeedSequence(int(seed)).generate_state(self.n_envs, dtype=np.uint64)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != self.n_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.n_envs} rows")
        self.row_seeds = seeds
        self._gens = [np.random.default_rng(s) for s in seeds]

    def adopt(self, envs: Sequence[Any]) -> None:
        """Continue from constructed controlgym envs: copy their states, step count and RNG states.

        After this, ``step`` (and ``reset(seed=None)``) makes exactly the draws ``env.step`` / ``env.reset`` would
        have made (``rng="per_row"``; with ``rng="shared"`` only the states are copied).
        """
        if len(envs) != self.n_envs:
            raise ValueError(f"got {len(envs)} envs for {self.n_envs} rows")
        counts = {int(e.step_count) for e in envs}
        if len(counts) != 1:
            raise ValueError(f"envs must be at the same step, got step counts {sorted(counts)}")
        if self.rng_mode == "per_row":
            self._gens = [_copy_generator(e.rng) for e in envs]
            self.row_seeds = [getattr(e, "seed", None) for e in envs]
        self._state = np.stack([np.asarray(e.state, dtype=float) for e in envs])
        self.step_count = counts.pop()
        self._noise = np.empty((self.n_envs, 0, self._step_noise_dim))
        self._noise_pos = 0
        self.diverged = np.zeros(self.n_envs, dtype=bool)
        self.diverged_at = np.full(self.n_envs, -1, dtype=np.int64)

    def _draw_uniform(self, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """One ``rng.uniform(low_i, high_i)`` per row."""
        if self._shared_gen is not None:
            return self._shared_gen.uniform(low, high)
        return np.array([g.uniform(lo, hi) for g, lo, hi in zip(self._gens, low, high, strict=True)])

    def _draw_normal(self, dim: int) -> np.ndarray:
        """``standard_normal(dim)`` per row -> ``(N, dim)``."""
        if self._shared_gen is not None:
            return self._shared_gen.standard_normal((self.n_envs, dim))
        out = np.empty((self.n_envs, dim))
        for i, g in enumerate(self._gens):
            g.standard_normal(out=out[i])
        return out

    def _refill_noise(self) -> None:
        """Predraw the standard normals of the next ``n_steps`` steps for every row (one call per row)."""
        k = max(self.n_steps, 1)
        if self._shared_gen is not None:
            self._noise = self._shared_gen.standard_normal((self.n_envs, k, self._step_noise_dim))
        else:
            self._noise = np.empty((self.n_envs, k, self._step_noise_dim))
            for i, g in enumerate(self._gens):
                g.standard_normal(out=self._noise[i])
        self._noise_pos = 0

    def _next_noise(self) -> np.ndarray:
        """The ``(N, step_noise_dim)`` standard normals of this step."""
        if self._noise_pos >= self._noise.shape[1]:
            self._refill_noise()
        z = self._noise[:, self._noise_pos]
        self._noise_pos += 1
        return z

    # ----------------------------------------------------------------------------------------------- episode API
    @property
    def state(self) -> np.ndarray:
        """Current states, ``(N, n_state)`` (a copy)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state.copy()

    def reset(self, seed: SeedLike = None, state: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes in every row.

        Args:
            seed: ``None`` keeps the generators running (like controlgym's ``reset(seed=None)``); an int seeds the
                batch (per-row seeds in ``self.row_seeds``); a sequence of ``N`` ints gives the row seeds.
            state: optional ``(N, n_state)`` (or ``(n_state,)``, broadcast) initial state, with controlgym's meaning
                (PDEs: the state itself; linear systems: the mean the initial state is sampled around).

        Returns:
            ``(obs (N, n_observation), info)`` with ``info["state"]`` and ``info["row_seeds"]``.
        """
        if seed is not None:
            self._seed_generators(seed)
        if state is not None:
            state = np.broadcast_to(np.asarray(state, dtype=float), (self.n_envs, self.n_state)).copy()
        x0, obs = self._reset_rows(state)
        self._refill_noise()
        self._state = x0
        self.step_count = 0
        self.diverged = np.zeros(self.n_envs, dtype=bool)
        self.diverged_at = np.full(self.n_envs, -1, dtype=np.int64)
        return obs, {"state": x0.copy(), "row_seeds": list(self.row_seeds)}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every row by one step.

        Args:
            actions: ``(N, n_action)`` (a ``(n_action,)`` vector is broadcast to all rows).

        Returns:
            ``obs (N, n_observation)`` (of the state before the step, as controlgym), ``rewards (N,)``,
            ``terminated (N,)`` (time limit), ``truncated (N,)`` (reward out of range or diverged), ``info``.
        """
        if self._state is None:
            raise RuntimeError("call reset() first")
        u = np.asarray(actions, dtype=float)
        if u.shape == (self.n_action,):
            u = np.broadcast_to(u, (self.n_envs, self.n_action))
        if u.shape != (self.n_envs, self.n_action):
            raise ValueError(f"actions must have shape {(self.n_envs, self.n_action)}, got {u.shape}")
        x = self._state
        with np.errstate(all="ignore"):
            obs, rewards, x_next, extra = self._advance(x, u, self._next_noise())
            bad = ~np.isfinite(x_next).all(axis=1) | ~np.isfinite(rewards) | ~np.isfinite(obs).all(axis=1)
            if math.isfinite(self.divergence_threshold):
                bad |= ~(np.abs(x_next) <= self.divergence_threshold).all(axis=1)
        if bad.any():
            new = bad & ~self.diverged
            self.diverged_at[new] = self.step_count
            self.diverged |= bad
            x_next[bad] = x[bad]
            # obs/reward are functions of the (good) current state; only a pathological reward can be non-finite
            rewards = np.where(np.isfinite(rewards), rewards, 0.0)
            obs = np.where(np.isfinite(obs), obs, 0.0)
        self._state = x_next
        self.step_count += 1
        terminated = np.full(self.n_envs, self.step_count >= self.n_steps)
        truncated = ~((-self.reward_limit <= rewards) & (rewards <= self.reward_limit)) | self.diverged
        info: dict[str, Any] = {"state": x_next.copy(), "diverged": self.diverged.copy(), "step": self.step_count}
        info.update(extra)
        return obs, rewards, terminated, truncated, info

    # ----------------------------------------------------------------------------------------------- subclass hooks
    def _reset_rows(self, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Sample initial states (consuming the same draws as controlgym) -> ``(x0, obs0)``."""
        raise NotImplementedError

    def _advance(
        self, x: np.ndarray, u: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step from ``x`` with actions ``u`` and this step's standard normals ``z`` -> obs, rewards, x', extra."""
        raise NotImplementedError


# ==================================================================================================== linear
_LINEAR_MATRIX_KEYS = ("A", "B1", "B2", "C", "D21", "C1", "D11", "D12", "Q", "R", "S")
_LINEAR_ROW_SCALARS = ("noise_cov", "random_init_state_cov", "reward_limit")


class BatchedLinearEnv(BatchedControlEnv):
    """Batched ``controlgym.envs.LinearControlEnv``: ``x' = A x + B1 w + B2 u``, ``y = C x + D21 w``.

    Any matrix may be shared (2-D) or given per row (``(N, p, q)`` or a list); rows with identical matrices are
    grouped into one GEMM. Reward ``-(x'Qx + u'Ru + 2 x'Su)`` on ``(x_t, u_t)``; ``info["output"]`` is
    ``C1 x + D11 w + D12 u`` as in controlgym.
    """

    family = "linear"

    def __init__(
        self,
        A: np.ndarray | Sequence[np.ndarray],
        B1: np.ndarray | Sequence[np.ndarray],
        B2: np.ndarray | Sequence[np.ndarray],
        C: np.ndarray | Sequence[np.ndarray],
        D21: np.ndarray | Sequence[np.ndarray],
        Q: np.ndarray | Sequence[np.ndarray],
        R: np.ndarray | Sequence[np.ndarray],
        S: np.ndarray | Sequence[np.ndarray],
        C1: np.ndarray | Sequence[np.ndarray] | None = None,
        D11: np.ndarray | Sequence[np.ndarray] | None = None,
        D12: np.ndarray | Sequence[np.ndarray] | None = None,
        *,
        n_envs: int | None = None,
        n_steps: int = 1000,
        noise_cov: float | Sequence[float] = 0.1,
        random_init_state_cov: float | Sequence[float] = 0.1,
        init_state: np.ndarray | None = None,
        reward_limit: float | Sequence[float] | None = None,
        action_limit: float | None = None,
        observation_limit: float | None = None,
        env_id: str = "linear",
        seed: SeedLike = None,
        row_seeds: Sequence[int | None] | None = None,
        rng: RngMode = "per_row",
        divergence_threshold: float = 1e100,
    ) -> None:
        """Matrices as controlgym's discrete-time ones; ``n_envs`` is inferred from per-row matrices if omitted.

        ``noise_cov`` / ``random_init_state_cov`` / ``reward_limit`` may be scalars or per-row sequences;
        ``init_state`` is ``(n_state,)`` or ``(N, n_state)`` (default zeros, as for he1/ac4/cm3).
        """
        mats = {"A": A, "B1": B1, "B2": B2, "C": C, "D21": D21, "Q": Q, "R": R, "S": S}
        if n_envs is None:
            sizes = {len(m) for m in mats.values() if not (isinstance(m, np.ndarray) and m.ndim == 2)}
            if len(sizes) > 1:
                raise ValueError(f"per-row matrices disagree on the number of rows: {sorted(sizes)}")
            n_envs = sizes.pop() if sizes else 1
        n = int(n_envs)
        self.A = GroupedLinearMap(A, n)
        self.B1 = GroupedLinearMap(B1, n)
        self.B2 = GroupedLinearMap(B2, n)
        self.C = GroupedLinearMap(C, n)
        self.D21 = GroupedLinearMap(D21, n)
        self.Q = GroupedLinearMap(Q, n)
        self.R = GroupedLinearMap(R, n)
        self.S = GroupedLinearMap(S, n)
        n_state = self.A.shape[0]
        n_dist = self.B1.shape[1]
        n_action = self.B2.shape[1]
        n_obs = self.C.shape[0]
        self.C1 = GroupedLinearMap(C1, n) if C1 is not None else None
        self.D11 = GroupedLinearMap(D11, n) if D11 is not None else None
        self.D12 = GroupedLinearMap(D12, n) if D12 is not None else None
        self.env_id = env_id
        self.n_disturbance = n_dist
        self.noise_cov = np.broadcast_to(np.asarray(noise_cov, dtype=float), (n,)).copy()
        self.random_init_state_cov = np.broadcast_to(np.asarray(random_init_state_cov, dtype=float), (n,)).copy()
        self.init_state = (
            np.zeros((n, n_state))
            if init_state is None
            else np.broadcast_to(np.asarray(init_state, dtype=float), (n, n_state)).copy()
        )
        self._w_scale = np.stack([_mvn_factor_diag(c, n_dist) for c in self.noise_cov])
        self._x0_scale = np.stack([_mvn_factor_diag(c, n_state) for c in self.random_init_state_cov])
        limits = np.broadcast_to(np.asarray(reward_limit, dtype=object), (n,))
        rl = np.array([np.inf if r is None else r for r in limits])
        super().__init__(
            n_envs=n,
            n_state=n_state,
            n_action=n_action,
            n_observation=n_obs,
            n_steps=n_steps,
            step_noise_dim=n_dist,
            reward_limit=rl.astype(float),
            action_limit=np.inf if action_limit is None else action_limit,
            observation_limit=np.inf if observation_limit is None else observation_limit,
            seed=seed,
            row_seeds=row_seeds,
            rng=rng,
            divergence_threshold=divergence_threshold,
        )
        # controlgym's constructor samples a first state (n_state normals) without drawing observation noise
        self._state = self._draw_normal(self.n_state) * self._x0_scale + self.init_state

    # ---------------------------------------------------------------------------------------------- builders
    @classmethod
    def from_envs(cls, envs: Sequence[Any], **kwargs: Any) -> BatchedLinearEnv:
        """Build from controlgym ``LinearControlEnv`` objects (their current, possibly reassigned, matrices).

        The batch continues from the envs (:meth:`adopt`): same states, step count and RNG states.
        """
        if not envs:
            raise ValueError("no envs")
        n_steps = {e.n_steps for e in envs}
        if len(n_steps) != 1:
            raise ValueError(f"rows must share n_steps, got {sorted(n_steps)}")
        mats = {k: np.stack([np.asarray(getattr(e, k), dtype=float) for e in envs]) for k in _LINEAR_MATRIX_KEYS}
        batched = cls(
            **mats,
            n_envs=len(envs),
            n_steps=envs[0].n_steps,
            noise_cov=[e.noise_cov for e in envs],
            random_init_state_cov=[e.random_init_state_cov for e in envs],
            init_state=np.stack([np.asarray(e.init_state, dtype=float) for e in envs]),
            reward_limit=[e.reward_limit for e in envs],
            action_limit=envs[0].action_limit,
            observation_limit=envs[0].observation_limit,
            env_id=envs[0].id,
            **kwargs,
        )
        batched.adopt(envs)
        return batched

    @classmethod
    def from_params(
        cls, env_id: str, params: Sequence[Mapping[str, Any]] | int, **kwargs: Any
    ) -> BatchedLinearEnv:
        """``N`` rows of controlgym's ``env_id`` (``"he1"``, ``"ac4"``, ``"cm3"``, ...).

        Args:
            env_id: a controlgym linear id; its ``.mat`` system is loaded once through controlgym.
            params: per-row dicts that may override any of ``A, B1, B2, C, D21, C1, D11, D12, Q, R, S`` (e.g. a
                perturbed ``{"A": A_i, "B2": B2_i}``) and ``noise_cov``, ``random_init_state_cov``,
                ``reward_limit``; or an int ``N`` for ``N`` nominal rows.
            **kwargs: controlgym constructor kwargs shared by all rows (``n_steps``, ``sample_time``,
                ``noise_cov``, ``random_init_state_cov``, ``init_state``, ``reward_limit``, ...) and this class's
                keywords (``seed``, ``rng``, ``divergence_threshold``).
        """
        rows: list[Mapping[str, Any]] = [{}] * params if isinstance(params, int) else list(params)
        own = {k: kwargs.pop(k) for k in ("seed", "rng", "divergence_threshold", "row_seeds") if k in kwargs}
        cg = _import_controlgym()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            nominal = cg.LinearControlEnv(id=env_id, **kwargs)
        n = len(rows)
        mats: dict[str, Any] = {}
        for k in _LINEAR_MATRIX_KEYS:
            base = np.asarray(getattr(nominal, k), dtype=float)
            if any(k in r for r in rows):
                mats[k] = np.stack([np.asarray(r.get(k, base), dtype=float) for r in rows])
            else:
                mats[k] = base
        scalars = {
            k: [r.get(k, getattr(nominal, k)) for r in rows] for k in _LINEAR_ROW_SCALARS
        }
        unknown = {k for r in rows for k in r} - set(_LINEAR_MATRIX_KEYS) - set(_LINEAR_ROW_SCALARS)
        if unknown:
            raise ValueError(f"unsupported per-row keys for linear tasks: {sorted(unknown)}")
        return cls(
            **mats,
            n_envs=n,
            n_steps=nominal.n_steps,
            init_state=nominal.init_state,
            action_limit=nominal.action_limit,
            observation_limit=nominal.observation_limit,
            env_id=env_id,
            **scalars,
            **own,
        )

    # ---------------------------------------------------------------------------------------------- dynamics
    def _reset_rows(self, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if state is not None:
            self.init_state = state
        z0 = self._draw_normal(self.n_state)
        x0 = z0 * self._x0_scale + self.init_state
        w = self._draw_normal(self.n_disturbance) * self._w_scale
        obs = self.C(x0) + self.D21(w)
        return x0, obs

    def _advance(
        self, x: np.ndarray, u: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        w = z * self._w_scale
        obs = self.C(x) + self.D21(w)
        x_next = self.A(x) + self.B1(w) + self.B2(u)
        rewards = -(_row_quadratic(x, self.Q(x)) + _row_quadratic(u, self.R(u)) + 2 * _row_quadratic(x, self.S(u)))
        extra: dict[str, Any] = {}
        if self.C1 is not None and self.D11 is not None and self.D12 is not None:
            extra["output"] = self.C1(x) + self.D11(w) + self.D12(u)
        return obs, rewards, x_next, extra


# ==================================================================================================== PDEs
_PDE_SHARED_KEYS = ("n_steps", "domain_length", "integration_time", "sample_time", "n_state", "n_observation",
                    "n_action", "action_limit", "observation_limit")  # fmt: skip
_PDE_COMMON_DEFAULTS: dict[str, Any] = {
    "n_steps": 100,
    "domain_length": 1.0,
    "process_noise_cov": 0.0,
    "sensor_noise_cov": 0.25,
    "target_state": None,
    "init_amplitude_mean": 1.0,
    "init_amplitude_width": 0.2,
    "init_spread_mean": 0.05,
    "init_spread_width": 0.02,
    "n_observation": 10,
    "n_action": 8,
    "control_sup_width": 0.1,
    "Q_weight": 1.0,
    "R_weight": 1.0,
    "action_limit": None,
    "observation_limit": None,
    "reward_limit": None,
    "seed": None,
}
BURGERS_DEFAULTS: dict[str, Any] = {
    **_PDE_COMMON_DEFAULTS,
    "integration_time": 0.001,
    "sample_time": 0.05,
    "diffusivity_constant": 0.001,
    "n_state": 256,
}
"""controlgym 1.0.0 ``BurgersEnv`` constructor defaults."""
CDR_DEFAULTS: dict[str, Any] = {
    **_PDE_COMMON_DEFAULTS,
    "integration_time": None,
    "sample_time": 0.1,
    "diffusivity_constant": 0.002,
    "convective_velocity": 0.1,
    "reaction_constant": 0.1,
    "n_state": 200,
}
"""controlgym 1.0.0 ``ConvectionDiffusionReactionEnv`` constructor defaults."""


def control_support(n_state: int, n_action: int, control_sup_width: float) -> np.ndarray:
    """controlgym's ``PDE._compute_control_sup``: ``(n_state, n_action)`` 0/1 actuator footprints.

    The width is quantised on the grid (phi = 0.07, 0.08, 0.09 all give 5 points at n_state = 64).
    """
    control_sup = np.zeros((n_state, n_action))
    domain_width = control_sup_width * n_state
    domain_spacing = int(n_state / n_action)
    for u_i in range(n_action):
        center_idx = int((0.5 + u_i) * domain_spacing)
        left_idx = int(center_idx - 0.5 * domain_width)
        right_idx = int(center_idx + 0.5 * domain_width)
        control_sup[left_idx:right_idx, u_i] = 1
    return control_sup


def sensor_indices(n_state: int, n_observation: int) -> np.ndarray:
    """Grid indices of controlgym's PDE sensors (``C`` selects them): ``(n_state // n_observation) * k``."""
    return (n_state // n_observation) * np.arange(n_observation)


class _BatchedPDE(BatchedControlEnv):
    """Shared PDE parts: grid, actuators, sensors, sech initial pulse, target-tracking reward, sensor noise."""

    _defaults: dict[str, Any] = _PDE_COMMON_DEFAULTS
    _row_keys: tuple[str, ...] = ()

    def __init__(
        self,
        params: Sequence[Mapping[str, Any]],
        *,
        seed: SeedLike = None,
        rng: RngMode = "per_row",
        divergence_threshold: float = 1e100,
    ) -> None:
        """``params``: one controlgym constructor-kwargs dict per row (missing keys take controlgym's defaults)."""
        rows = [dict(p) for p in params]
        if not rows:
            raise ValueError("no rows")
        allowed = set(self._defaults)
        for r in rows:
            unknown = set(r) - allowed
            if unknown:
                raise ValueError(f"unknown {self.family} parameters: {sorted(unknown)}")
        full = [{**self._defaults, **r} for r in rows]
        shared: dict[str, Any] = {}
        for k in _PDE_SHARED_KEYS:
            values = [f[k] for f in full]
            if any(v != values[0] for v in values):
                raise ValueError(f"{k} must be the same for every row, got {values}")
            shared[k] = values[0]
        n = len(full)
        n_state, n_action, n_obs = shared["n_state"], shared["n_action"], shared["n_observation"]
        if n_state % 2:
            raise ValueError("n_state must be even.")
        self.params = full
        self.domain_length = float(shared["domain_length"])
        self.sample_time = shared["sample_time"]
        self.integration_time = shared["integration_time"]
        if self.integration_time is not None and round(self.sample_time * 1e8) % round(self.integration_time * 1e8):
            raise ValueError("sample_time must be a integer multiple of integration_time.")
        L = self.domain_length
        self.domain_coordinates = np.linspace(0, L - (L / n_state), n_state)
        self.domain_wavenumbers = np.fft.rfftfreq(n_state, L / n_state) * 2 * np.pi
        self.control_sup_width = np.array([f["control_sup_width"] for f in full], dtype=float)
        if np.any(self.control_sup_width * n_action > 1):
            raise ValueError("control_sup_width * n_actions must be less than or equal to 1.")
        self.control_sup = GroupedLinearMap(
            np.stack([control_support(n_state, n_action, w) for w in self.control_sup_width]), n
        )
        self.sensor_idx = sensor_indices(n_state, n_obs)
        self.target_state = np.stack(
            [np.zeros(n_state) if f["target_state"] is None else np.asarray(f["target_state"], float) for f in full]
        )
        if self.target_state.shape != (n, n_state):
            raise ValueError(f"target_state must have shape ({n_state},)")
        self.Q_weight = np.array([f["Q_weight"] for f in full], dtype=float)
        self.R_weight = np.array([f["R_weight"] for f in full], dtype=float)
        for k in ("init_amplitude_mean", "init_amplitude_width", "init_spread_mean", "init_spread_width"):
            setattr(self, k, np.array([f[k] for f in full], dtype=float))
        self.process_noise_cov = np.array([f["process_noise_cov"] for f in full], dtype=float)
        self.sensor_noise_cov = np.array([f["sensor_noise_cov"] for f in full], dtype=float)
        self._w_scale = np.stack([_mvn_factor_diag(c, n_state) for c in self.process_noise_cov])
        self._v_scale = np.stack([_mvn_factor_diag(c, n_obs) for c in self.sensor_noise_cov])
        for k in self._row_keys:
            setattr(self, k, np.array([f[k] for f in full], dtype=float))
        rl = np.array([np.inf if f["reward_limit"] is None else f["reward_limit"] for f in full], dtype=float)
        super().__init__(
            n_envs=n,
            n_state=n_state,
            n_action=n_action,
            n_observation=n_obs,
            n_steps=shared["n_steps"],
            step_noise_dim=n_state + n_obs,  # process noise then sensor noise, as controlgym's step draws them
            reward_limit=rl,
            action_limit=np.inf if shared["action_limit"] is None else shared["action_limit"],
            observation_limit=np.inf if shared["observation_limit"] is None else shared["observation_limit"],
            seed=seed,
            row_seeds=[f["seed"] for f in full],
            rng=rng,
            divergence_threshold=divergence_threshold,
        )
        self.reset()  # as controlgym's constructor

    @classmethod
    def from_envs(cls, envs: Sequence[Any], **kwargs: Any) -> _BatchedPDE:
        """Build from constructed controlgym envs of this family (their parameters and target states).

        The batch continues from the envs (:meth:`adopt`): same states, step count and RNG states.
        """
        params = []
        for e in envs:
            p = {k: getattr(e, k) for k in cls._defaults if hasattr(e, k)}
            p["target_state"] = np.asarray(e.target_state, dtype=float).copy()
            for k in ("action_limit", "observation_limit", "reward_limit"):
                p[k] = None if p[k] == np.inf else p[k]
            params.append(p)
        batched = cls(params, **kwargs)
        batched.adopt(envs)
        return batched

    def _obs(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C x + v`` (``C`` selects the sensor grid points)."""
        return x[:, self.sensor_idx] + v

    def _reset_rows(self, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if state is None:
            amp = self.init_amplitude_mean + self._draw_uniform(
                -0.5 * self.init_amplitude_width, 0.5 * self.init_amplitude_width
            )
            spread = self.init_spread_mean + self._draw_uniform(
                -0.5 * self.init_spread_width, 0.5 * self.init_spread_width
            )
            offset = self.domain_coordinates - 0.5 * self.domain_length
            state = amp[:, None] * np.cosh((1 / spread)[:, None] * offset[None, :]) ** (-1)
        v = self._draw_normal(self.n_observation) * self._v_scale
        return state, self._obs(state, v)

    def _reward(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``-((x - x*)' Q (x - x*) + u' R u)`` with ``Q = Q_weight I``, ``R = R_weight I``."""
        d = x - self.target_state
        return -(_row_quadratic(d, d * self.Q_weight[:, None]) + _row_quadratic(u, u * self.R_weight[:, None]))

    def _dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Noise-free state after one sample time."""
        raise NotImplementedError

    def _advance(
        self, x: np.ndarray, u: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        w = z[:, : self.n_state] * self._w_scale
        v = z[:, self.n_state :] * self._v_scale
        obs = self._obs(x, v)
        x_next = self._dynamics(x, u) + w
        return obs, self._reward(x, u), x_next, {}


_DFT_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _dft_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """controlgym's ``ft_matrix`` / ``ift_matrix`` (same Python ``omega ** (i * j)`` loop, so the same bits)."""
    if n not in _DFT_CACHE:
        dft = np.zeros((n, n), dtype=np.complex128)
        omega = np.exp(-2j * np.pi / n)
        for i in range(n):
            for j in range(n):
                dft[i, j] = omega ** (i * j)
        idft = np.conjugate(dft.T) / n
        _DFT_CACHE[n] = (dft, idft)
    return _DFT_CACHE[n]


class BatchedCDREnv(_BatchedPDE):
    """Batched ``convection_diffusion_reaction``: ``x' = A x + B2 u + w`` with controlgym's exact ``A``.

    Per-row parameters: ``diffusivity_constant`` (nu), ``convective_velocity`` (c), ``reaction_constant`` (zeta),
    ``control_sup_width`` (phi), targets, noise levels, initial-state ranges, weights. Rows sharing (nu, c, zeta)
    share one ``A``.
    """

    family = "convection_diffusion_reaction"
    _defaults = CDR_DEFAULTS
    _row_keys = ("diffusivity_constant", "convective_velocity", "reaction_constant")

    def __init__(
        self,
        params: Sequence[Mapping[str, Any]],
        *,
        seed: SeedLike = None,
        rng: RngMode = "per_row",
        divergence_threshold: float = 1e100,
    ) -> None:
        """See :class:`_BatchedPDE`; ``A`` is computed once per distinct (nu, c, zeta)."""
        super().__init__(params, seed=seed, rng=rng, divergence_threshold=divergence_threshold)
        cache: dict[tuple[float, float, float], np.ndarray] = {}
        mats = []
        for nu, c, zeta in zip(
            self.diffusivity_constant, self.convective_velocity, self.reaction_constant, strict=True
        ):
            key = (float(nu), float(c), float(zeta))
            if key not in cache:
                cache[key] = self._compute_A(*key)
            mats.append(cache[key])
        self.A = GroupedLinearMap(np.stack(mats), self.n_envs)
        self.B2 = self.control_sup

    def _compute_A(self, nu: float, c: float, zeta: float) -> np.ndarray:
        """controlgym's ``ConvectionDiffusionReactionEnv._compute_A`` for one parameter set."""
        n, L = self.n_state, self.domain_length
        dft, idft = _dft_matrices(n)
        k = np.fft.fftfreq(n, L / n) * 2 * np.pi
        eigen = np.exp((-c * 1j * k - nu * k**2 + zeta) * self.sample_time)
        return np.real(idft @ np.diag(eigen) @ dft)

    def _dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.A(x) + self.B2(u)


def _etdrk4_coefficients(linear_op: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    """controlgym's ETDRK4 scalars (Kassam-Trefethen contour means, M = 32) for a diagonal linear operator."""
    E = np.exp(h * linear_op)
    E2 = np.exp(h * linear_op / 2)
    M = 32
    r = np.exp(1j * np.pi * (np.arange(1, M + 1) - 0.5) / M)
    LR = h * linear_op[:, np.newaxis] + r[np.newaxis, :]
    Q = h * np.real(np.mean((np.exp(LR / 2) - 1) / LR, axis=1))
    f1 = h * np.real(np.mean((-4 - LR + np.exp(LR) * (4 - 3 * LR + LR**2)) / LR**3, axis=1))
    f2 = h * np.real(np.mean((2 + LR + np.exp(LR) * (-2 + LR)) / LR**3, axis=1))
    f3 = h * np.real(np.mean((-4 - 3 * LR - LR**2 + np.exp(LR) * (4 - LR)) / LR**3, axis=1))
    return E, E2, Q, f1, f2, f3


class BatchedBurgersEnv(_BatchedPDE):
    """Batched ``burgers``: ``u_t = nu u_xx - u u_x + B2 a`` by controlgym's ETDRK4 (integration_time substeps).

    Per-row ``diffusivity_constant`` (nu) and ``control_sup_width`` (phi) (plus targets, noise, ...). Each
    substep is controlgym's ETDRK4 stage sequence with its 3/2-rule de-aliased nonlinear term; the FFTs
    (``numpy.fft``) run over blocks of ``chunk_rows`` rows as 2-D arrays (blocks keep the working set in cache).
    The algebra is regrouped so that the constant parts are precomputed per row (``N = G R(v) + F`` with
    ``R(v) = rfft(irfft(v, 3n/2)^2)``), which changes results only at round-off level.
    """

    family = "burgers"
    _defaults = BURGERS_DEFAULTS
    _row_keys = ("diffusivity_constant",)

    def __init__(
        self,
        params: Sequence[Mapping[str, Any]],
        *,
        seed: SeedLike = None,
        rng: RngMode = "per_row",
        divergence_threshold: float = 1e100,
        chunk_rows: int = 128,
    ) -> None:
        """See :class:`_BatchedPDE`; ETDRK4 coefficients are computed once per distinct nu."""
        super().__init__(params, seed=seed, rng=rng, divergence_threshold=divergence_threshold)
        if chunk_rows < 1:
            raise ValueError("chunk_rows must be positive")
        self.chunk_rows = int(chunk_rows)
        h = self.integration_time
        self.n_substeps = int(self.sample_time // h)
        cache: dict[float, tuple[np.ndarray, ...]] = {}
        coeffs = []
        for nu in self.diffusivity_constant:
            if float(nu) not in cache:
                cache[float(nu)] = _etdrk4_coefficients(-float(nu) * self.domain_wavenumbers**2, h)
            coeffs.append(cache[float(nu)])
        E, E2, Q, f1, f2, f3 = (np.stack([c[j] for c in coeffs]) for j in range(6))
        self._aa_factor = 3 / 2
        self._n_aa = int(self.n_state * self._aa_factor)
        self._n_modes = int(self.n_state / 2) + 1
        # controlgym: N(v) = (-0.5j k / aa) * rfft((aa * irfft(v, n_aa))**2)[:n_modes] + F  =  G * R(v) + F
        G = (-0.5j * self.domain_wavenumbers * (1 / self._aa_factor)) * self._aa_factor**2
        self._E = E.astype(np.complex128)
        self._E2 = E2.astype(np.complex128)
        self._Q = Q.astype(np.complex128)
        self._QG = Q * G
        self._G1 = f1 * G
        self._G2 = 2 * f2 * G
        self._G3 = f3 * G
        self._S = (f1 + 4 * f2 + f3).astype(np.complex128)  # forcing weight of the final ETDRK4 combination
        fourier_sup = np.stack([np.fft.rfft(m, axis=0) for m in self.control_sup.unique])
        self._fourier_sup = GroupedLinearMap(fourier_sup[self.control_sup.group_of_row], self.n_envs)

    def _squared_spectrum(self, v: np.ndarray) -> np.ndarray:
        """``R(v) = rfft(irfft(v, n=3n/2)**2)[:, :n/2+1]`` (de-aliased spectrum of ``u^2``, unscaled)."""
        s = np.fft.irfft(v, n=self._n_aa, axis=1)
        np.multiply(s, s, out=s)
        return np.fft.rfft(s, axis=1)[:, : self._n_modes]

    def _dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        forcing = self._fourier_sup(u)
        QF_all = self._Q * forcing
        Fs_all = self._S * forcing
        R = self._squared_spectrum
        out = np.empty_like(x)
        for lo in range(0, x.shape[0], self.chunk_rows):
            rows = slice(lo, lo + self.chunk_rows)
            E, E2, QG = self._E[rows], self._E2[rows], self._QG[rows]
            G1, G2, G3 = self._G1[rows], self._G2[rows], self._G3[rows]
            QF, Fs = QF_all[rows], Fs_all[rows]
            v = np.fft.rfft(x[rows], axis=1)
            for _ in range(self.n_substeps):
                # ETDRK4 (Cox-Matthews), stages as controlgym: a, b, c then the weighted combination
                Rv = R(v)
                P = E2 * v
                P += QF
                a = QG * Rv
                a += P
                Ra = R(a)
                b = QG * Ra
                b += P
                Rb = R(b)
                c = 2 * Rb
                c -= Rv
                c *= QG
                c += QF
                c += E2 * a
                Rc = R(c)
                v_next = E * v
                v_next += G1 * Rv
                Ra += Rb
                v_next += G2 * Ra
                v_next += G3 * Rc
                v_next += Fs
                v = v_next
            out[rows] = np.fft.irfft(v, n=self.n_state, axis=1)
        return out


# ==================================================================================================== factories
def make_batched(
    env_id: str, params: Sequence[Mapping[str, Any]] | int, **kwargs: Any
) -> BatchedControlEnv:
    """Batched counterpart of ``[controlgym.make(env_id, **kwargs, **p) for p in params]``.

    Args:
        env_id: ``"burgers"``, ``"convection_diffusion_reaction"`` or a controlgym linear id (``"he1"`` ...).
        params: per-row parameter dicts (PDEs: controlgym constructor kwargs such as ``diffusivity_constant``,
            ``control_sup_width``, ``target_state``; linear: matrix overrides such as ``{"A": A_i, "B2": B2_i}``),
            or an int ``N`` for ``N`` identical rows.
        **kwargs: kwargs shared by every row (merged under each row's dict for PDEs; passed to the nominal
            controlgym constructor for linear ids) plus the simulator's own keywords (``seed``, ``rng``,
            ``divergence_threshold``; Burgers also ``chunk_rows``).
    """
    if env_id in LINEAR_IDS:
        return BatchedLinearEnv.from_params(env_id, params, **kwargs)
    cls: type[_BatchedPDE]
    if env_id == "burgers":
        cls = BatchedBurgersEnv
    elif env_id == "convection_diffusion_reaction":
        cls = BatchedCDREnv
    else:
        raise ValueError(f"no batched simulator for {env_id!r}; supported: {PDE_IDS} and {LINEAR_IDS}")
    own_keys = [k for k, p in inspect.signature(cls.__init__).parameters.items() if p.kind is p.KEYWORD_ONLY]
    own = {k: kwargs.pop(k) for k in own_keys if k in kwargs}
    rows: list[Mapping[str, Any]] = [{}] * params if isinstance(params, int) else list(params)
    return cls([{**kwargs, **r} for r in rows], **own)


def from_envs(envs: Sequence[Any], **kwargs: Any) -> BatchedControlEnv:
    """Batch constructed controlgym envs of one family (same id and shared sizes) into one batched simulator."""
    if not envs:
        raise ValueError("no envs")
    ids = {e.id for e in envs}
    if len(ids) != 1:
        raise ValueError(f"all envs must have the same id, got {sorted(ids)}")
    env_id = ids.pop()
    if env_id == "burgers":
        return BatchedBurgersEnv.from_envs(envs, **kwargs)
    if env_id == "convection_diffusion_reaction":
        return BatchedCDREnv.from_envs(envs, **kwargs)
    if getattr(envs[0], "category", None) == "linear":
        return BatchedLinearEnv.from_envs(envs, **kwargs)
    raise ValueError(f"no batched simulator for {env_id!r}")
