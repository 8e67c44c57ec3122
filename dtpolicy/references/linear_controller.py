"""Time-varying linear output-feedback controllers and their exact closed-loop statistics.

Every model-based reference controller is, once designed, a finite-dimensional linear system driven by
the observations::

    xi_0     = E0 z + e0                                  (z: the observation reset() returned)
    u_t      = H_t xi_t + h_t                             (t = 0 .. T-1)
    xi_{t+1} = F_t xi_t + G_t y_t + f_t                   (y_t: the observation step(u_t) returned)

:class:`LinearFeedbackController` runs such a system with the ``reset`` / ``act`` interface of
``dtpolicy.DTPolicy``; :func:`closed_loop_expected_return` computes its exact expected return on any
:class:`~dtpolicy.references.linear_model.LinearModel` (not necessarily the one it was designed on) by
propagating the mean and covariance of the joint state ``(x_t, xi_t)``, independently of the Riccati
recursions used for the design.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .linear_model import LinearModel, as_model, psd_sqrt_factor, sym

__all__ = ["LinearFeedbackController", "StaticOutputFeedback", "closed_loop_expected_return", "closed_loop_gain"]


class LinearFeedbackController:
    """A time-varying linear (affine) output-feedback controller with the DTPolicy interface.

    Args:
        E0, e0: initial controller state from the reset observation (``(k, p)``, ``(k,)``).
        F, G, f: state updates per step (``(T, k, k)``, ``(T, k, p)``, ``(T, k)``).
        H, h: output maps per step (``(T, m, k)``, ``(T, m)``).

    After ``T`` steps the last matrices are reused. ``act`` accepts one observation ``(p,)`` or a batch
    ``(n_envs, p)`` (fixed between resets) and returns ``(m,)`` or ``(n_envs, m)``.
    """

    supports_batch = True
    """``act`` takes ``(n_envs, p)`` batches (for ``dtpolicy.evaluation``'s batched path)."""

    def __init__(self, E0: np.ndarray, e0: np.ndarray, F: np.ndarray, G: np.ndarray, f: np.ndarray,
                 H: np.ndarray, h: np.ndarray) -> None:
        self.E0 = np.asarray(E0, dtype=np.float64)
        self.e0 = np.asarray(e0, dtype=np.float64)
        self.F = np.asarray(F, dtype=np.float64)
        self.G = np.asarray(G, dtype=np.float64)
        self.f = np.asarray(f, dtype=np.float64)
        self.H = np.asarray(H, dtype=np.float64)
        self.h = np.asarray(h, dtype=np.float64)
        t, k, p = self.G.shape
        m = self.H.shape[1]
        expected = {"E0": (k, p), "e0": (k,), "F": (t, k, k), "G": (t, k, p), "f": (t, k), "H": (t, m, k),
                    "h": (t, m)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        # transposed copies, contiguous, so act() is two small GEMVs
        self._Ft = np.ascontiguousarray(self.F.transpose(0, 2, 1))
        self._Gt = np.ascontiguousarray(self.G.transpose(0, 2, 1))
        self._Ht = np.ascontiguousarray(self.H.transpose(0, 2, 1))
        self._E0t = np.ascontiguousarray(self.E0.T)
        self._xi: np.ndarray | None = None
        self._t = 0
        self._batched: bool | None = None

    @property
    def horizon(self) -> int:
        """Number of steps the gains were designed for."""
        return self.G.shape[0]

    @property
    def n_action(self) -> int:
        """Action dimension."""
        return self.H.shape[1]

    @property
    def n_observation(self) -> int:
        """Observation dimension."""
        return self.G.shape[2]

    @property
    def state(self) -> np.ndarray | None:
        """The controller state ``xi_t`` (for a Kalman-based controller: the state estimate)."""
        return self._xi

    def expected_return_on(self, model: Any) -> float:
        """Exact expected return with random disturbance on ``model`` (e.g. a perturbed true system, or an env)."""
        return closed_loop_expected_return(as_model(model), self)

    def reset(self, target_return: float | Sequence[float] | np.ndarray | None = None) -> None:
        """Start an episode. ``target_return`` is accepted for interface compatibility and ignored."""
        self._xi = None
        self._t = 0
        self._batched = None

    def act(self, obs: np.ndarray, reward: float | np.ndarray | None = None) -> np.ndarray:
        """The action for the latest observation (the reset one first). ``reward`` is ignored."""
        obs = np.asarray(obs, dtype=np.float64)
        batched = obs.ndim == 2
        if obs.shape[-1] != self.n_observation or obs.ndim not in (1, 2):
            raise ValueError(f"observation shape {obs.shape}; expected ({self.n_observation},) or (n_envs, "
                             f"{self.n_observation})")
        if self._xi is None:
            self._batched = batched
            xi = obs @ self._E0t + self.e0
        else:
            if batched != self._batched or (batched and obs.shape[0] != self._xi.shape[0]):
                raise ValueError("act() changed between a single observation and a batch (or the batch size) "
                                 "without reset()")
            k = min(self._t - 1, self.horizon - 1)
            xi = self._xi @ self._Ft[k] + obs @ self._Gt[k] + self.f[k]
        k = min(self._t, self.horizon - 1)
        self._xi = xi
        self._t += 1
        return xi @ self._Ht[k] + self.h[k]


class StaticOutputFeedback(LinearFeedbackController):
    """Memoryless baseline ``u_t = K o_t + k`` on the latest observation ``o_t`` (the reset one at t=0)."""

    def __init__(self, gain: np.ndarray, offset: np.ndarray | None = None) -> None:
        gain = np.atleast_2d(np.asarray(gain, dtype=np.float64))
        m, p = gain.shape
        offset = np.zeros(m) if offset is None else np.asarray(offset, dtype=np.float64).reshape(m)
        super().__init__(E0=np.eye(p), e0=np.zeros(p), F=np.zeros((1, p, p)), G=np.eye(p)[None], f=np.zeros((1, p)),
                         H=gain[None], h=offset[None])
        self.gain = gain
        self.offset = offset

    @classmethod
    def optimal(cls, model: LinearModel, x0: np.ndarray | None = None, **minimize_kwargs: Any) -> StaticOutputFeedback:
        """The gain (no offset) maximising :func:`closed_loop_expected_return` on ``model`` (local search).

        Args:
            model: the model to tune on.
            x0: initial flattened gain (default zeros).
            minimize_kwargs: passed to ``scipy.optimize.minimize`` (default: Nelder-Mead).
        """
        from scipy.optimize import minimize

        m, p = model.n_action, model.n_observation
        start = np.zeros(m * p) if x0 is None else np.asarray(x0, dtype=np.float64).reshape(m * p)
        scale = max(1.0, abs(closed_loop_expected_return(model, cls(start.reshape(m, p)))))

        def objective(theta: np.ndarray) -> float:
            with np.errstate(over="ignore", invalid="ignore"):
                value = -closed_loop_expected_return(model, cls(theta.reshape(m, p))) / scale
            return float(value) if np.isfinite(value) else 1e300

        options = {"method": "Nelder-Mead", "options": {"xatol": 1e-6, "fatol": 1e-10, "maxiter": 4000}}
        options.update(minimize_kwargs)
        result = minimize(objective, start, **options)
        return cls(result.x.reshape(m, p))


def closed_loop_expected_return(model: LinearModel, controller: LinearFeedbackController,
                                n_steps: int | None = None) -> float:
    """Exact expected episode return of ``controller`` on ``model`` (any linear controller, any linear model).

    Propagates the mean and covariance of the joint state through the closed loop, including the
    correlation between ``y_t``'s noise and the next state's noise and the independent reset noise; the
    stage cost is ``E|zeta_t|^2`` with ``zeta_t = Cz (x_t - r) + Dz u_t`` a factor of the cost
    (``[Cz Dz]' [Cz Dz] = [[Q, S], [S', R]]``). Only first and second moments of the initial state enter,
    so the result is exact for non-Gaussian initial states too.

    When the controller state has the state's dimension (an estimator-based controller) the joint state is
    taken as ``(x_t, x_t - xi_t)``: the same numbers, but well conditioned when ``x_t`` itself grows while the
    estimation error stays small (he1's optimal closed loop is unstable in directions the cost ignores).
    """
    if controller.n_observation != model.n_observation or controller.n_action != model.n_action:
        raise ValueError("controller and model dimensions differ")
    n, k = model.n_state, controller.F.shape[1]
    steps = model.n_steps if n_steps is None else int(n_steps)
    A, B, C = model.A, model.B2, model.C
    Gw, Hw = model.noise_factors
    r = model.target_state
    factor = psd_sqrt_factor(np.block([[model.Q, model.S], [model.S.T, model.R]])).T
    Cz, Dz = factor[:, :n], factor[:, n:]
    # coordinates z = (x, T xi + c): T = -I, c = x for error coordinates, else T = I, c = 0
    err = k == n
    E0 = controller.E0
    P0, mu0 = model.x0_cov, model.x0_mean
    # xi_0 = E0 C x0 + E0 Hw v' + e0; second block = err ? x0 - xi_0 : xi_0
    sgn = -1.0 if err else 1.0
    x_part = np.eye(n) - E0 @ C if err else E0 @ C  # d(second block)/d x0
    v_part = sgn * E0 @ Hw
    mean = np.concatenate([mu0, x_part @ mu0 + sgn * controller.e0])
    cov = np.block([[P0, P0 @ x_part.T], [x_part @ P0, x_part @ P0 @ x_part.T + v_part @ v_part.T]])
    total = 0.0
    for t in range(steps):
        j = min(t, controller.horizon - 1)
        F, G, H, f, h = controller.F[j], controller.G[j], controller.H[j], controller.f[j], controller.h[j]
        if err:  # xi = x - e
            zeta = np.hstack([Cz + Dz @ H, -Dz @ H])
            acl = np.block([[A + B @ H, -B @ H], [A + B @ H - F - G @ C, F - B @ H]])
            drift = np.concatenate([B @ h, B @ h - f])
            noise = np.vstack([Gw, Gw - G @ Hw])
        else:
            zeta = np.hstack([Cz, Dz @ H])
            acl = np.block([[A, B @ H], [G @ C, F]])
            drift = np.concatenate([B @ h, f])
            noise = np.vstack([Gw, G @ Hw])
        zm = zeta @ mean + Dz @ h - Cz @ r
        total += float(np.sum((zeta @ cov) * zeta) + zm @ zm)
        mean = acl @ mean + drift
        cov = sym(acl @ cov @ acl.T + noise @ noise.T)
    return -total


def closed_loop_gain(model: LinearModel, controller: LinearFeedbackController, n_steps: int | None = None,
                     include_initial: bool = True) -> float:
    """Finite-horizon induced l2 gain from normalised disturbances to the cost output.

    The disturbances are ``x0 - x0_mean = x0_cov^{1/2} v_x``, the reset noise ``w' = W^{1/2} v'`` and
    ``w_t = W^{1/2} v_t``; the output is any ``zeta_t`` with ``|zeta_t|^2 = [e; u]' [[Q, S], [S', R]] [e; u]``
    (``e = x_t``: targets, means and offsets play no role in a gain). Returns
    ``sqrt(max sum |zeta|^2 / sum |v|^2)``: the H-infinity norm of the time-varying closed loop over the
    horizon. An H2/H-infinity controller designed with parameter ``gamma`` on ``model`` keeps this ``<= gamma``.
    With ``include_initial=False`` the initial state and the reset noise are zero (the inputs of the
    stationary game): then it lower-bounds the infinite-horizon H-infinity norm.
    """
    n, k, m = model.n_state, controller.F.shape[1], model.n_action
    steps = model.n_steps if n_steps is None else int(n_steps)
    Gw, Hw = model.noise_factors
    nv = Gw.shape[1]
    x_half = psd_sqrt_factor(model.x0_cov) if include_initial else np.zeros((n, 0))
    nx = x_half.shape[1]
    n_in = nx + nv * (steps + 1)
    cost_half = psd_sqrt_factor(np.block([[model.Q, model.S], [model.S.T, model.R]])).T  # zeta = cost_half [e; u]
    E0 = controller.E0
    state = np.zeros((n + k, n_in))  # columns: response of (x, xi) to each unit input
    state[:n, :nx] = x_half
    state[n:, :nx] = E0 @ model.C @ x_half
    if include_initial:
        state[n:, nx:nx + nv] = E0 @ Hw
    rows = []
    for t in range(steps):
        j = min(t, controller.horizon - 1)
        F, G, H = controller.F[j], controller.G[j], controller.H[j]
        L = np.block([[np.eye(n), np.zeros((n, k))], [np.zeros((m, n)), H]])
        rows.append(cost_half @ L @ state)
        acl = np.block([[model.A, model.B2 @ H], [G @ model.C, F]])
        state = acl @ state
        cols = slice(nx + nv * (t + 1), nx + nv * (t + 2))
        state[:n, cols] += Gw
        state[n:, cols] += G @ Hw
    return float(np.linalg.norm(np.vstack(rows), 2))
