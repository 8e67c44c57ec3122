"""The linear-Gaussian model of a controlgym task, as plain data.

Every reference controller in :mod:`dtpolicy.references` is designed from a :class:`LinearModel`;
nothing here imports controlgym. :meth:`LinearModel.from_controlgym` reads the *live* attributes of a
controlgym environment (perturbed tasks reassign ``env.A`` / ``env.B2`` after construction).

Conventions (verified against controlgym 1.0.0's ``step``/``reset``)::

    x_{t+1} = A x_t + B2 u_t + B1 w_t,            w_t ~ N(0, W) i.i.d.
    y_t     = C x_t + D21 w_t                       (returned by step(u_t): the state *before* the move)
    z       = C x_0 + D21 w',                       (returned by reset(); w' independent of everything)
    x_0     ~ (x0_mean, x0_cov)
    reward_t = -[(x_t - r)' Q (x_t - r) + u_t' R u_t + 2 (x_t - r)' S u_t],   t = 0 .. n_steps - 1

so the same ``w_t`` drives the next state and corrupts this step's observation (cross-covariance
``B1 W D21'``). For the linear tasks ``W = noise_cov * I`` and ``r = 0``. For the convection-diffusion-
reaction PDE (an exact linear map) ``w = [process noise; sensor noise]``, ``B1 = [I 0]``, ``D21 = [0 I]``,
``W = diag(process_noise_cov I, sensor_noise_cov I)``, ``S = 0`` and ``r`` is the env's target state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["LinearModel", "as_model", "cdr_initial_moments", "unwrap_controlgym"]


def sym(m: np.ndarray) -> np.ndarray:
    """The symmetric part of a square matrix."""
    return 0.5 * (m + m.T)


def psd_sqrt_factor(m: np.ndarray, rtol: float = 1e-13) -> np.ndarray:
    """A factor ``L`` (n x k, k = numerical rank) with ``L @ L.T == m`` for a symmetric PSD ``m``."""
    m = sym(np.asarray(m, dtype=np.float64))
    if m.size == 0:
        return np.zeros((m.shape[0], 0))
    vals, vecs = np.linalg.eigh(m)
    keep = vals > rtol * max(float(vals.max(initial=0.0)), np.finfo(float).tiny)
    return vecs[:, keep] * np.sqrt(vals[keep])


def psd_project(m: np.ndarray) -> np.ndarray:
    """Nearest symmetric PSD matrix (clips the negative eigenvalues that rounding leaves)."""
    vals, vecs = np.linalg.eigh(sym(m))
    return sym((vecs * np.clip(vals, 0.0, None)) @ vecs.T)


def psd_pinv(m: np.ndarray, atol: float) -> np.ndarray:
    """Pseudo-inverse of a symmetric PSD matrix, treating eigenvalues ``<= atol`` as exact zeros."""
    vals, vecs = np.linalg.eigh(sym(m))
    inv = np.zeros_like(vals)
    keep = vals > atol
    inv[keep] = 1.0 / vals[keep]
    return sym((vecs * inv) @ vecs.T)


def _as_matrix(a: Any, name: str, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    arr = np.array(a, dtype=np.float64, copy=True)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D matrix, got shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name} has {arr.shape[0]} rows, expected {rows}")
    if cols is not None and arr.shape[1] != cols:
        raise ValueError(f"{name} has {arr.shape[1]} columns, expected {cols}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries")
    return arr


@dataclass(frozen=True, eq=False)
class LinearModel:
    """A finite-horizon linear-quadratic-Gaussian control problem with controlgym's information structure.

    Attributes:
        A, B1, B2, C, D21: system matrices (see the module docstring).
        Q, R, S: stage-cost weights; ``[[Q, S], [S', R]]`` must be PSD and ``R`` positive definite.
        disturbance_cov: covariance ``W`` of the disturbance ``w_t`` (and of the reset one ``w'``).
        x0_mean, x0_cov: mean and covariance of the initial state (its distribution need not be Gaussian;
            the controllers are then the optimal *linear* ones and the expected returns stay exact).
        n_steps: horizon: rewards per episode.
        target: state the cost is measured from (``None``: the origin).
        name: free-form label (the controlgym id).
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C: np.ndarray
    D21: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    disturbance_cov: np.ndarray
    x0_mean: np.ndarray
    x0_cov: np.ndarray
    n_steps: int
    target: np.ndarray | None = None
    name: str = ""
    _derived: dict[str, np.ndarray] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = np.shape(self.A)[0]
        a = _as_matrix(self.A, "A", n, n)
        b2 = _as_matrix(self.B2, "B2", n)
        m = b2.shape[1]
        b1 = _as_matrix(self.B1, "B1", n)
        k = b1.shape[1]
        c = _as_matrix(self.C, "C", None, n)
        p = c.shape[0]
        d21 = _as_matrix(self.D21, "D21", p, k)
        q = sym(_as_matrix(self.Q, "Q", n, n))
        r = sym(_as_matrix(self.R, "R", m, m))
        s = _as_matrix(self.S, "S", n, m)
        w = sym(_as_matrix(self.disturbance_cov, "disturbance_cov", k, k))
        mu = np.array(self.x0_mean, dtype=np.float64).reshape(-1)
        if mu.shape != (n,):
            raise ValueError(f"x0_mean has shape {mu.shape}, expected ({n},)")
        p0 = sym(_as_matrix(self.x0_cov, "x0_cov", n, n))
        if int(self.n_steps) < 1:
            raise ValueError(f"n_steps must be >= 1, got {self.n_steps}")
        target = None
        if self.target is not None:
            target = np.array(self.target, dtype=np.float64).reshape(-1)
            if target.shape != (n,):
                raise ValueError(f"target has shape {target.shape}, expected ({n},)")
        if np.linalg.eigvalsh(r).min() <= 0:
            raise ValueError("R must be positive definite")
        for name, mat in (("disturbance_cov", w), ("x0_cov", p0)):
            if mat.size and np.linalg.eigvalsh(mat).min() < -1e-10 * max(1.0, np.abs(mat).max()):
                raise ValueError(f"{name} must be positive semidefinite")
        for attr, val in (("A", a), ("B1", b1), ("B2", b2), ("C", c), ("D21", d21), ("Q", q), ("R", r), ("S", s),
                          ("disturbance_cov", w), ("x0_mean", mu), ("x0_cov", p0), ("target", target),
                          ("n_steps", int(self.n_steps))):
            if isinstance(val, np.ndarray):
                val.setflags(write=False)
            object.__setattr__(self, attr, val)

    # ---- dimensions and derived covariances --------------------------------------------------------------
    @property
    def n_state(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def n_action(self) -> int:
        """Action dimension."""
        return self.B2.shape[1]

    @property
    def n_observation(self) -> int:
        """Observation dimension."""
        return self.C.shape[0]

    @property
    def n_disturbance(self) -> int:
        """Disturbance dimension."""
        return self.B1.shape[1]

    @property
    def process_cov(self) -> np.ndarray:
        """Covariance of the state noise ``B1 w``: ``B1 W B1'``."""
        return sym(self.B1 @ self.disturbance_cov @ self.B1.T)

    @property
    def measurement_cov(self) -> np.ndarray:
        """Covariance of the observation noise ``D21 w``: ``D21 W D21'``."""
        return sym(self.D21 @ self.disturbance_cov @ self.D21.T)

    @property
    def cross_cov(self) -> np.ndarray:
        """``E[(B1 w)(D21 w)'] = B1 W D21'``: same-step state/observation noise correlation."""
        return self.B1 @ self.disturbance_cov @ self.D21.T

    @property
    def target_state(self) -> np.ndarray:
        """The target as an array (zeros when :attr:`target` is ``None``)."""
        return np.zeros(self.n_state) if self.target is None else self.target

    @property
    def noise_factors(self) -> tuple[np.ndarray, np.ndarray]:
        """``(G, H)`` with ``G = B1 W^{1/2}``, ``H = D21 W^{1/2}``: ``[G; H] v`` with ``v ~ N(0, I)``."""
        if "noise_factors" not in self._derived:
            half = psd_sqrt_factor(self.disturbance_cov)
            self._derived["noise_factors"] = (self.B1 @ half, self.D21 @ half)
        return self._derived["noise_factors"]

    def stage_cost(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Stage cost (the negative reward) of states ``x`` (..., n) and actions ``u`` (..., m)."""
        e = np.asarray(x) - self.target_state
        u = np.asarray(u)
        return (np.einsum("...i,ij,...j->...", e, self.Q, e) + np.einsum("...i,ij,...j->...", u, self.R, u)
                + 2 * np.einsum("...i,ij,...j->...", e, self.S, u))

    def replace(self, **changes: Any) -> LinearModel:
        """A copy with some fields changed, e.g. ``model.replace(A=A_perturbed)``."""
        return dataclasses.replace(self, **changes)

    def regularized(self, state_penalty: float = 0.0, measurement_noise: float = 0.0) -> LinearModel:
        """A *design* model: ``Q + state_penalty I`` and extra independent sensor noise ``N(0, measurement_noise I)``.

        The exact optimum of he1 is fragile: ``Q - S R^-1 S' = 0``, so it cancels the cost output while the rest
        of the state diverges (|x|, |u| ~ 1e5-1e6 at t = 50), and its noise-free sensor gives predictor gains
        ~100. Designing on a regularized model and scoring on the true one
        (``closed_loop_expected_return(true, ctrl)``) trades nominal return for robustness.
        """
        if state_penalty < 0 or measurement_noise < 0:
            raise ValueError("state_penalty and measurement_noise must be >= 0")
        model = self.replace(Q=self.Q + float(state_penalty) * np.eye(self.n_state)) if state_penalty else self
        if not measurement_noise:
            return model
        n, p, k = self.n_state, self.n_observation, self.n_disturbance
        w = np.block([[self.disturbance_cov, np.zeros((k, p))],
                      [np.zeros((p, k)), float(measurement_noise) * np.eye(p)]])
        return model.replace(B1=np.hstack([self.B1, np.zeros((n, p))]), D21=np.hstack([self.D21, np.eye(p)]),
                             disturbance_cov=w)

    # ---- construction from controlgym --------------------------------------------------------------------
    @classmethod
    def from_controlgym(cls, env: Any, n_quadrature: int = 64) -> LinearModel:
        """Read the model off a controlgym environment.

        Args:
            env: a raw controlgym env (``LinearControlEnv`` or the convection-diffusion-reaction PDE), an object
                with an ``.inner`` attribute holding one (dtpolicy's gymnasium adapter) or a gymnasium wrapper
                around either (``.unwrapped`` is followed).
            n_quadrature: Gauss-Legendre nodes for the moments of the CDR initial state (a sech pulse of random
                amplitude and spread).

        Raises:
            TypeError: if no controlgym env can be found.
            ValueError: for a controlgym env that is not linear (Burgers and the other nonlinear PDEs).
        """
        raw = unwrap_controlgym(env)
        category = getattr(raw, "category", None)
        if category == "linear":
            return cls._from_linear_env(raw)
        if getattr(raw, "id", None) == "convection_diffusion_reaction":
            return cls._from_cdr_env(raw, n_quadrature)
        raise ValueError(f"controlgym env {getattr(raw, 'id', raw)!r} is not a linear task; "
                         "supported: the LinearControlEnv tasks and convection_diffusion_reaction")

    @classmethod
    def _from_linear_env(cls, env: Any) -> LinearModel:
        k = np.shape(env.B1)[1]
        n = np.shape(env.A)[0]
        return cls(A=env.A, B1=env.B1, B2=env.B2, C=env.C, D21=env.D21, Q=env.Q, R=env.R, S=env.S,
                   disturbance_cov=float(env.noise_cov) * np.eye(k),
                   x0_mean=np.asarray(env.init_state, dtype=np.float64).reshape(n),
                   x0_cov=float(env.random_init_state_cov) * np.eye(n),
                   n_steps=int(env.n_steps), target=None, name=str(env.id))

    @classmethod
    def _from_cdr_env(cls, env: Any, n_quadrature: int) -> LinearModel:
        n = int(env.n_state)
        p = int(env.n_observation)
        m = int(env.n_action)
        b1 = np.hstack([np.eye(n), np.zeros((n, p))])
        d21 = np.hstack([np.zeros((p, n)), np.eye(p)])
        w = np.diag(np.concatenate([np.full(n, float(env.process_noise_cov)),
                                    np.full(p, float(env.sensor_noise_cov))]))
        mean, cov = cdr_initial_moments(env, n_quadrature)
        return cls(A=env.A, B1=b1, B2=env.B2, C=env.C, D21=d21, Q=env.Q, R=env.R, S=np.zeros((n, m)),
                   disturbance_cov=w, x0_mean=mean, x0_cov=cov, n_steps=int(env.n_steps),
                   target=np.asarray(env.target_state, dtype=np.float64), name=str(env.id))


def cdr_initial_moments(env: Any, n_quadrature: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of the CDR initial state ``a * sech((x - L/2) / s)``.

    ``a ~ U[a_mean -+ a_width/2]`` and ``s ~ U[s_mean -+ s_width/2]`` are independent (controlgym's
    ``select_init_state``), so ``E x0 = E[a] E[f(s)]`` and ``E x0 x0' = E[a^2] E[f(s) f(s)']``; the
    expectations over ``s`` are Gauss-Legendre quadratures (the integrand is smooth in ``s``).
    """
    x = np.asarray(env.domain_coordinates, dtype=np.float64)
    half_l = 0.5 * float(env.domain_length)
    a_mean, a_width = float(env.init_amplitude_mean), float(env.init_amplitude_width)
    s_mean, s_width = float(env.init_spread_mean), float(env.init_spread_width)
    if s_width > 0:
        nodes, weights = np.polynomial.legendre.leggauss(n_quadrature)
        spreads = s_mean + 0.5 * s_width * nodes
        weights = 0.5 * weights  # density 1/s_width times ds = s_width/2 d(node)
    else:
        spreads, weights = np.array([s_mean]), np.array([1.0])
    profiles = 1.0 / np.cosh((x[None, :] - half_l) / spreads[:, None])  # (nodes, n)
    ef = weights @ profiles
    eff = (profiles * weights[:, None]).T @ profiles
    ea, ea2 = a_mean, a_mean**2 + a_width**2 / 12.0
    mean = ea * ef
    cov = psd_project(ea2 * eff - np.outer(mean, mean))
    return mean, cov


def unwrap_controlgym(env: Any, max_depth: int = 32) -> Any:
    """Find the raw controlgym env inside adapters (``.inner``) and gymnasium wrappers (``.unwrapped``)."""
    import gymnasium

    obj = env
    for _ in range(max_depth):
        if isinstance(obj, gymnasium.Wrapper):  # not getattr: 0.29 wrappers forward attributes with warnings
            obj = obj.env
            continue
        if hasattr(obj, "inner"):
            obj = obj.inner
            continue
        if getattr(obj, "category", None) in ("linear", "pde") and hasattr(obj, "n_steps"):
            return obj
        unwrapped = getattr(obj, "unwrapped", None)
        if unwrapped is not None and unwrapped is not obj:
            obj = unwrapped
            continue
        break
    raise TypeError(f"no controlgym environment found in {type(env).__name__}")


def as_model(model_or_env: Any, n_steps: int | None = None) -> LinearModel:
    """``model_or_env`` as a :class:`LinearModel` (built with ``from_controlgym`` if it is an env)."""
    model = model_or_env if isinstance(model_or_env, LinearModel) else LinearModel.from_controlgym(model_or_env)
    if n_steps is not None and int(n_steps) != model.n_steps:
        model = model.replace(n_steps=int(n_steps))
    return model
