"""A Gymnasium adapter around controlgym 1.0.0 for the paper's five tasks.

What the adapter fixes (see ../shared/reference/controlgym.md):

* ``reset(seed=, options=)`` seeds ``self.np_random`` and reseeds controlgym's own ``rng`` from it, so the same
  seed gives the same episode (controlgym has no ``options`` and never seeds ``np_random``).
* The horizon is reported as ``truncated=True`` (controlgym reports it as ``terminated``).
* Actions may be lists or arrays of shape ``(n_action,)``; anything else raises ``ValueError``.
* controlgym is imported lazily, with ``warnings.filters`` saved and restored around the import (its import calls
  ``warnings.filterwarnings("error")`` for the whole process). Each step runs under a local
  ``warnings.catch_warnings()`` and ``numpy.errstate(over/invalid/divide="raise")``, so numerical blow-up is
  detected there and only there.

Divergence is reported, not raised: when a step overflows (numpy floating-point error), or leaves a non-finite
state, or a state with ``max|x| > max_abs_state``, that step returns ``terminated=True``, ``truncated=False``,
``info["diverged"] = True`` and ``info["divergence_reason"]`` (a string). Its observation and reward are still the
ones of the pre-transition state (controlgym returns ``C x_t + noise`` and the cost of ``(x_t, u_t)``), which is
finite; a non-finite reward is replaced by ``-numpy.finfo(float).max``. Observations are never NaN. Stepping again
before ``reset()`` raises ``gymnasium.error.ResetNeeded``. ``info["diverged"]`` is ``False`` on every other step.

Observation timing is controlgym's: ``step(u_t)`` returns the observation of ``x_t`` (the state *before* the
transition) and the reward of ``(x_t, u_t)``; ``info["state"]`` is a copy of ``x_{t+1}``, the true state after it.
"""

from __future__ import annotations

import importlib
import math
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from .tasks import DIMS, LINEAR_TASKS, SETTINGS, TaskSpec, canonical_task, perturbation_matrices, validate_params

__all__ = ["ControlGymEnv", "import_controlgym"]

_NEG_MAX = -float(np.finfo(np.float64).max)


def import_controlgym() -> Any:
    """Import controlgym and return the module, leaving ``warnings.filters`` exactly as they were.

    ``import controlgym`` runs ``warnings.filterwarnings("error")`` at module level (controllers/h2hinf.py);
    the import happens inside ``warnings.catch_warnings()``, which restores the caller's filters afterwards.
    """
    with warnings.catch_warnings():
        return importlib.import_module("controlgym")


def _pde_target(task: str, x: np.ndarray, length: float) -> np.ndarray:
    if task == "burgers":
        return -0.1 * np.cos(2 * np.pi * x / length)
    return 0.5 - 0.5 / np.cosh(20 * x - 10 * length)


class ControlGymEnv(gym.Env):
    """One of the paper's controlgym tasks with the paper's settings, as a well-behaved ``gymnasium.Env``.

    Args:
        task: ``"he1"``, ``"ac4"``, ``"cm3"``, ``"cdr"`` or ``"burgers"`` (see :data:`dtpolicy.envs.TASKS`).
        params: ``None`` (nominal task), a dict of task parameters (missing keys take nominal values), or a
            :class:`~dtpolicy.envs.tasks.TaskSpec` whose ``task`` matches. See
            :func:`~dtpolicy.envs.tasks.validate_params` for the keys and ranges.
        seed: if given, the first ``reset()`` without a seed uses it, and the action and observation spaces are
            seeded with it.
        max_abs_state: a state with ``max|x|`` above this counts as diverged (``None``: only non-finite values or
            floating-point errors do). The default, 1e10, is far beyond anything the tasks reach under any
            sensible controller.
        render_mode: only ``None`` is supported.

    Attributes:
        inner: the raw controlgym env (``LinearControlEnv``, ``ConvectionDiffusionReactionEnv`` or ``BurgersEnv``).
        task: the canonical task name.
        task_spec: the :class:`TaskSpec` the env was built from (split ``"custom"`` when built from a dict that
            differs from the nominal parameters).
        spec_params: the full, validated parameter dict (``task_spec.params``).
        perturbation: linear tasks: ``(dA, dB2)`` added to the continuous- or discrete-time matrices (per
            ``spec_params["mode"]``), or ``None`` when unperturbed; PDE tasks: ``None``.
        n_state, n_action, n_observation, n_steps, sample_time: dimensions, horizon and sample time.
        target_state: the PDE target profile (zeros for the linear tasks, which regulate to 0).

    (``spec`` is Gymnasium's ``EnvSpec`` set by ``gymnasium.make``, not the task spec.)
    """

    metadata = {"render_modes": []}

    def __init__(self, task: str, params: dict[str, Any] | TaskSpec | None = None, seed: int | None = None,
                 max_abs_state: float | None = 1e10, render_mode: str | None = None) -> None:
        self.task = canonical_task(task)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (rendering is not supported), got {render_mode!r}")
        self.render_mode = None
        if isinstance(params, TaskSpec):
            if params.task != self.task:
                raise ValueError(f"TaskSpec is for task {params.task!r} but the env is {self.task!r}")
            resolved = validate_params(self.task, params.params)
            self.task_spec = TaskSpec(params.task, params.split, params.index, resolved)
        else:
            resolved = validate_params(self.task, params)
            split = "nominal" if resolved == validate_params(self.task, None) else "custom"
            self.task_spec = TaskSpec(self.task, split, 0, resolved)
        if max_abs_state is not None and not (max_abs_state > 0):
            raise ValueError(f"max_abs_state must be > 0 or None, got {max_abs_state!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be None or an int >= 0, got {seed!r}")
        self.max_abs_state = None if max_abs_state is None else float(max_abs_state)
        self.perturbation: tuple[np.ndarray, np.ndarray] | None = None
        self.inner = self._build()
        self.n_state, self.n_action, self.n_observation = DIMS[self.task]
        self.n_steps = int(self.inner.n_steps)
        self.sample_time = float(self.inner.sample_time)
        self.target_state = (np.zeros(self.n_state) if self.task in LINEAR_TASKS
                             else np.array(self.inner.target_state, dtype=np.float64))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.n_observation,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, shape=(self.n_action,), dtype=np.float64)
        self._pending_seed = None if seed is None else int(seed)
        if seed is not None:
            self.action_space.seed(int(seed))
            self.observation_space.seed(int(seed))
        self._needs_reset = True
        self._last_obs = np.zeros(self.n_observation)

    # ------------------------------------------------------------------ construction
    @property
    def spec_params(self) -> dict[str, Any]:
        """The full, validated task parameters (a copy of ``task_spec.params``)."""
        return dict(self.task_spec.params)

    def _build(self) -> Any:
        cg = import_controlgym()
        settings = dict(SETTINGS[self.task])
        cg_id = settings.pop("id")
        p = self.task_spec.params
        with warnings.catch_warnings():
            # controlgym 1.0.0 loads its .mat files with the deprecated importlib.resources.path.
            warnings.simplefilter("ignore", DeprecationWarning)
            if self.task in LINEAR_TASKS:
                inner = cg.make(cg_id, **settings)
                self._perturb(inner, p)
                return inner
            kw = {"diffusivity_constant": p["nu"], "control_sup_width": p["phi"]}
            if self.task == "cdr":
                kw.update(convective_velocity=p["c"], reaction_constant=p["zeta"])
            inner = cg.make(cg_id, **settings, **kw)
        inner.set_target_state(_pde_target(self.task, inner.domain_coordinates, inner.domain_length))
        if self.task == "cdr" and not np.all(np.isfinite(inner.A)):
            raise ValueError(f"cdr: parameters {dict(p)} give a non-finite transition matrix")
        return inner

    def _perturb(self, inner: Any, p: dict[str, Any]) -> None:
        if p["size_A"] == 0 and p["size_B2"] == 0:
            return
        d_a, d_b = perturbation_matrices(inner.n_state, inner.n_action, p["perturbation_seed"], p["size_A"],
                                         p["size_B2"])
        self.perturbation = (d_a, d_b)
        if p["mode"] == "discrete":
            inner.A = inner.A + d_a
            inner.B2 = inner.B2 + d_b
            return
        from controlgym.envs.utils import c2d  # zero-order hold, as controlgym does for the nominal system

        mat = continuous_matrices(self.task)
        inner.A, inner.B1, inner.B2, inner.C1, inner.D11, inner.D12 = c2d(
            mat["A"] + d_a, mat["B1"], mat["B2"] + d_b, mat["C1"], mat["D11"], mat["D12"], inner.sample_time)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``seed`` seeds ``np_random`` (and, from it, controlgym's ``rng``).

        ``options`` may be ``None``/``{}`` or ``{"state": x0}`` to start from the exact state ``x0`` (shape
        ``(n_state,)``) instead of a random one. Returns ``(observation, {"state": x0 copy})``.
        """
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = sorted(set(options) - {"state"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; supported: ['state']")
        state = options.get("state")
        if state is not None:
            state = np.array(state, dtype=np.float64)
            if state.shape != (self.n_state,):
                raise ValueError(f"options['state'] must have shape ({self.n_state},), got {state.shape}")
            if not np.all(np.isfinite(state)):
                raise ValueError("options['state'] must be finite")
        self.inner.rng = np.random.default_rng(int(self.np_random.integers(0, 2**63 - 1)))
        with warnings.catch_warnings(), np.errstate(over="ignore", invalid="ignore"):
            if state is None:
                obs, _ = self.inner.reset()
            elif self.task in LINEAR_TASKS:
                # controlgym's linear reset(state=) samples N(state, cov) and keeps state as the new mean.
                mean, cov = self.inner.init_state, self.inner.random_init_state_cov
                self.inner.random_init_state_cov = 0.0
                try:
                    obs, _ = self.inner.reset(state=state)
                finally:
                    self.inner.init_state, self.inner.random_init_state_cov = mean, cov
                self.inner.state = state.copy()
            else:
                obs, _ = self.inner.reset(state=state)
        obs = np.array(obs, dtype=np.float64)
        if not np.all(np.isfinite(obs)):
            raise ValueError("the initial observation is not finite (is options['state'] absurdly large?)")
        self._last_obs = obs
        self._needs_reset = False
        return obs.copy(), {"state": np.array(self.inner.state, dtype=np.float64)}

    def _action(self, action: Any) -> np.ndarray:
        try:
            u = np.array(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be numeric with shape ({self.n_action},), got {action!r}") from err
        if u.shape != (self.n_action,):
            raise ValueError(f"action must have shape ({self.n_action},) for task {self.task!r}, got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u}")
        return u

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` (shape ``(n_action,)``) for one sample period.

        Returns ``(obs, reward, terminated, truncated, info)``: ``truncated`` is True at the horizon;
        ``terminated`` is True only on divergence (``info["diverged"]``, see the module docstring).
        """
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ends)")
        u = self._action(action)
        inner = self.inner
        rng_state = inner.rng.bit_generator.state
        reason = None
        try:
            with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise", divide="raise"):
                obs, reward, _, _, info = inner.step(u)
        except FloatingPointError as err:
            # Replay the same step (same noise draws) with errors ignored, to get its observation and reward.
            reason = f"floating-point error during the step: {err}"
            inner.rng.bit_generator.state = rng_state
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                obs, reward, _, _, info = inner.step(u)
        state = np.array(inner.state, dtype=np.float64)
        peak = float(np.abs(state).max())  # NaN if any entry is NaN
        limit = math.inf if self.max_abs_state is None else self.max_abs_state
        if reason is None and not (math.isfinite(peak) and peak <= limit):
            if not math.isfinite(peak):
                reason = "the state became non-finite"
            elif peak > limit:
                reason = f"max|state| = {peak:.3g} exceeds max_abs_state = {limit:g}"
        reward = float(reward)
        if not math.isfinite(reward):
            reason = reason or "the reward is not finite"
            reward = _NEG_MAX
        obs = np.array(obs, dtype=np.float64)
        if not np.isfinite(obs).all():
            reason = reason or "the observation is not finite"
            obs = self._last_obs.copy()
        self._last_obs = obs
        diverged = reason is not None
        truncated = (not diverged) and inner.step_count >= self.n_steps
        self._needs_reset = diverged or truncated
        out_info: dict[str, Any] = {"state": state, "diverged": diverged}
        if "output" in info:
            out_info["output"] = np.array(info["output"], dtype=np.float64)
        if diverged:
            out_info["divergence_reason"] = reason
        return obs.copy(), reward, diverged, truncated, out_info

    def render(self) -> None:
        """Rendering is not supported; returns None."""
        return None

    def __repr__(self) -> str:
        return f"ControlGymEnv(task={self.task!r}, spec={self.task_spec.name}, params={self.task_spec.params})"


_MAT_CACHE: dict[str, dict[str, np.ndarray]] = {}


def continuous_matrices(task: str) -> dict[str, np.ndarray]:
    """The continuous-time COMPleib matrices (A, B1, B2, C1, D11, D12, C, D21) of a linear task, as copies."""
    task = canonical_task(task)
    if task not in LINEAR_TASKS:
        raise ValueError(f"continuous_matrices: {task!r} is not a linear task ({', '.join(LINEAR_TASKS)})")
    if task not in _MAT_CACHE:
        import_controlgym()
        import importlib.resources

        import scipy.io

        path = importlib.resources.files("controlgym.envs.linear_control_src") / f"{task}.mat"
        with importlib.resources.as_file(path) as file:
            mat = scipy.io.loadmat(str(file))
        _MAT_CACHE[task] = {k: np.asarray(mat[k], dtype=np.float64)
                            for k in ("A", "B1", "B2", "C1", "D11", "D12", "C", "D21")}
    return {k: v.copy() for k, v in _MAT_CACHE[task].items()}
