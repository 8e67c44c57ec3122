"""Shared design recursions: (game) Riccati backward pass and (H-infinity) Kalman predictor forward pass.

With ``theta = 0`` this is finite-horizon LQG (LQR with cross term and target on the Kalman one-step
predictor); with ``theta = gamma^-2 > 0`` it is the central controller of the soft-constrained
discrete-time game (Basar & Bernhard 1995, ch. 6, delayed-measurement case; equivalently Whittle's
risk-sensitive LEQG controller) with cost ``sum_t c(x_t, u_t) - gamma^2 (|x_0 - x0_mean|^2_{x0_cov^-1}
+ |w'|^2_{W^-1} + sum_t |w_t|^2_{W^-1})``:

* backward: ``V_t(x) = x' P_t x + 2 p_t' x + const``, the upper value of the full-state game, and its
  saddle-point feedback ``u = -K_t x - k_t``;
* forward: the information state ``W_t(x) = -gamma^2 (x - m_t)' Sigma_t^-1 (x - m_t) + const`` (worst past
  cost consistent with the observations), which is a Kalman predictor run on a prior whose precision is
  lowered by ``theta Q`` and whose mean is shifted by the known past cost terms;
* certainty equivalence: ``u_t = -K_t xcheck_t - k_t`` with ``xcheck_t = argmax_x W_t(x) + V_t(x) =
  (I - theta Sigma_t P_t)^-1 (m_t + theta Sigma_t p_t)``.

Existence (finite game value, so a closed-loop l2 gain <= gamma) needs, with ``P~_{t+1}`` the
disturbance-maximised ``P_{t+1}`` and ``Sigma_t = L L'``:

* 'disturbance': ``I - theta G' P_{t+1} G > 0`` (the full-state game is concave in ``w_t``);
* 'estimation': ``I - theta L' (Q + A' P~_{t+1} A) L > 0``: the worst case over the states consistent with
  the data is finite for the action actually taken (``u_t`` cannot depend on ``x_t``); this implies the
  filter condition ``Sigma_t^-1 > theta Q`` and the coupling ``Sigma_t^-1 > theta P_t``;
* 'prior': ``I - theta Pi^1/2 P_0 Pi^1/2 > 0``: the adversary also picks the reset observation.

(Checking only the coupling ``rho(Sigma_t P_t) < gamma^2`` is not enough here: the reset observation makes
the information at ``t = 0`` a filtered one.) Violations raise :class:`InfeasibleDesignError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linear_model import LinearModel, psd_pinv, psd_project, psd_sqrt_factor, sym

INNOVATION_RTOL = 1e-12


class InfeasibleDesignError(ValueError):
    """The game Riccati / filter conditions fail: ``gamma`` is too small for this model and horizon."""

    def __init__(self, message: str, condition: str, step: int, margin: float) -> None:
        super().__init__(message)
        self.condition = condition
        self.step = step
        self.margin = margin


@dataclass
class Design:
    """Gains and matrices of a design over ``T`` steps (arrays indexed by step ``t``)."""

    K: np.ndarray  # (T, m, n) feedback gains
    k: np.ndarray  # (T, m) feedforward (tracking) terms
    P: np.ndarray  # (T + 1, n, n) cost-to-go quadratic, P[T] = 0
    p: np.ndarray  # (T + 1, n) cost-to-go linear term
    Mu: np.ndarray  # (T, m, m) R + B' P~ B
    Kf: np.ndarray  # (T, n, p) predictor gains
    Sigma: np.ndarray  # (T + 1, n, n) estimation-error covariance (theta = 0) / information-state matrix
    E0: np.ndarray
    e0: np.ndarray
    F: np.ndarray
    G: np.ndarray
    f: np.ndarray
    H: np.ndarray
    h: np.ndarray
    margins: dict[str, float]  # smallest 1 - theta*eig over the horizon per condition (1.0 when theta = 0)


def _fail(condition: str, step: int, margin: float, theta: float) -> InfeasibleDesignError:
    gamma = np.inf if theta == 0 else theta ** -0.5
    return InfeasibleDesignError(
        f"no H2/H-infinity controller for gamma={gamma:.6g}: condition '{condition}' fails at step {step} "
        f"(margin {margin:.3g}); increase gamma", condition, step, margin)


def _check(mat: np.ndarray, condition: str, step: int, theta: float, margins: dict[str, float]) -> None:
    margin = float(np.linalg.eigvalsh(mat).min()) if mat.size else 1.0
    margins[condition] = min(margins[condition], margin)
    if margin <= 0:
        raise _fail(condition, step, margin, theta)


def _backward_step(model: LinearModel, theta: float, P1: np.ndarray, p1: np.ndarray, t: int,
                   margins: dict[str, float]) -> tuple[np.ndarray, ...]:
    """One (game) Riccati step from ``(P_{t+1}, p_{t+1})``: returns ``P_t, p_t, K_t, k_t, Mu_t, P~_{t+1}``."""
    A, B, Q, R, S = model.A, model.B2, model.Q, model.R, model.S
    r = model.target_state
    Gw = model.noise_factors[0]
    n = model.n_state
    if theta > 0 and Gw.shape[1] > 0:
        inner = sym(np.eye(Gw.shape[1]) - theta * Gw.T @ P1 @ Gw)
        _check(inner, "disturbance", t, theta, margins)
        gam = theta * Gw @ np.linalg.solve(inner, Gw.T)  # G (gamma^2 I - G' P G)^-1 G'
        Pt = sym(P1 + P1 @ gam @ P1)
        pt = p1 + P1 @ (gam @ p1)
    else:
        Pt, pt = P1, p1
    mu = sym(R + B.T @ Pt @ B)
    lin = B.T @ Pt @ A + S.T
    sol = np.linalg.solve(mu, np.column_stack([lin, B.T @ pt - S.T @ r]))
    K, k = sol[:, :n], sol[:, n]
    P = sym(Q + A.T @ Pt @ A - lin.T @ K)
    p = -Q @ r + A.T @ pt - lin.T @ k
    return P, p, K, k, mu, Pt


def _forward_step(model: LinearModel, theta: float, Sig: np.ndarray, P_t: np.ndarray, p_t: np.ndarray,
                  Pnext: np.ndarray, K: np.ndarray, k: np.ndarray, atol: float, t: int,
                  margins: dict[str, float]) -> tuple[np.ndarray, ...]:
    """One predictor step from ``Sigma_t``: returns ``H_t, h_t, F_t, G_t (= Kf_t), f_t, Sigma_{t+1}``."""
    A, B, C, Q, S = model.A, model.B2, model.C, model.Q, model.S
    r = model.target_state
    Gw, Hw = model.noise_factors
    V, Sxy = model.measurement_cov, model.cross_cov
    I_n = np.eye(model.n_state)
    if theta > 0:
        L = psd_sqrt_factor(Sig)
        I_r = np.eye(L.shape[1])
        _check(sym(I_r - theta * L.T @ (Q + A.T @ Pnext @ A) @ L), "estimation", t, theta, margins)
        fil = sym(I_r - theta * L.T @ Q @ L)  # both positive definite once 'estimation' holds
        cou = sym(I_r - theta * L.T @ P_t @ L)
        # (I - theta Sig P)^-1 = I + theta L (I - theta L' P L)^-1 L' P, and likewise with Q
        Y = I_n + theta * L @ np.linalg.solve(cou, L.T @ P_t)
        Z = I_n + theta * L @ np.linalg.solve(fil, L.T @ Q)
        Sig_t = sym(L @ np.linalg.solve(fil, L.T))  # (Sigma^-1 - theta Q)^-1
        shift = theta * Y @ (Sig @ p_t)
    else:
        Y = Z = I_n
        Sig_t = Sig
        shift = np.zeros(model.n_state)
    H = -K @ Y
    h = -K @ shift - k
    innov = sym(C @ Sig_t @ C.T + V)
    Kf = (A @ Sig_t @ C.T + Sxy) @ psd_pinv(innov, atol)
    AK = A - Kf @ C
    if theta > 0:
        F = AK @ (Z + theta * Sig_t @ S @ H) + B @ H
        f = AK @ (theta * Sig_t @ (S @ h - Q @ r)) + B @ h
    else:
        F = AK + B @ H
        f = B @ h
    noise = Gw - Kf @ Hw
    return H, h, F, Kf, f, sym(AK @ Sig_t @ AK.T + noise @ noise.T)


def _initial_update(model: LinearModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Prior updated with the reset observation: ``E0, e0, Sigma_0`` and the innovation tolerance."""
    C, V = model.C, model.measurement_cov
    P0, mu0 = model.x0_cov, model.x0_mean
    scale = max(np.linalg.norm(C @ P0 @ C.T, 2), np.linalg.norm(V, 2), np.linalg.norm(C @ model.process_cov @ C.T, 2),
                np.finfo(float).tiny)
    atol = INNOVATION_RTOL * scale
    K0 = P0 @ C.T @ psd_pinv(C @ P0 @ C.T + V, atol)
    I_K = np.eye(model.n_state) - K0 @ C
    return K0, mu0 - K0 @ (C @ mu0), sym(I_K @ P0 @ I_K.T + K0 @ V @ K0.T), atol


def design(model: LinearModel, theta: float = 0.0) -> Design:
    """Run both recursions for ``model`` over ``model.n_steps`` steps (see the module docstring)."""
    n, m, p, T = model.n_state, model.n_action, model.n_observation, model.n_steps
    margins = {"disturbance": 1.0, "estimation": 1.0, "prior": 1.0}
    P = np.zeros((T + 1, n, n))
    pv = np.zeros((T + 1, n))
    K = np.zeros((T, m, n))
    k = np.zeros((T, m))
    Mu = np.zeros((T, m, m))
    Pnext = np.zeros((T, n, n))  # P~_{t+1}
    for t in range(T - 1, -1, -1):
        P[t], pv[t], K[t], k[t], Mu[t], Pnext[t] = _backward_step(model, theta, P[t + 1], pv[t + 1], t, margins)

    E0, e0, Sigma0, atol = _initial_update(model)
    if theta > 0:
        L0 = psd_sqrt_factor(model.x0_cov)
        _check(sym(np.eye(L0.shape[1]) - theta * L0.T @ P[0] @ L0), "prior", 0, theta, margins)
    Sigma = np.zeros((T + 1, n, n))
    Sigma[0] = Sigma0
    Kf = np.zeros((T, n, p))
    F = np.zeros((T, n, n))
    f = np.zeros((T, n))
    H = np.zeros((T, m, n))
    h = np.zeros((T, m))
    for t in range(T):
        H[t], h[t], F[t], Kf[t], f[t], Sigma[t + 1] = _forward_step(
            model, theta, Sigma[t], P[t], pv[t], Pnext[t], K[t], k[t], atol, t, margins)
    return Design(K=K, k=k, P=P, p=pv, Mu=Mu, Kf=Kf, Sigma=Sigma, E0=E0, e0=e0, F=F, G=Kf.copy(), f=f, H=H, h=h,
                  margins=margins)


def stationary_design(model: LinearModel, theta: float = 0.0, rtol: float = 1e-6) -> Design:
    """Infinite-horizon (time-invariant) version: stabilising solutions of the game and filter Riccati equations.

    The control DARE is solved with the stacked input ``[B2, G]`` and weight ``diag(R, -gamma^2 I)``, the
    filter DARE with the stacked output ``[C; Q^1/2]``, noise weight ``diag(H H', -gamma^2 I)`` and cross term
    ``[G H', 0]`` (``scipy.linalg.solve_discrete_are``). Conditions 'disturbance' and 'estimation' are checked
    on the solutions; there is no 'prior' condition (the initial state is not part of the stationary game,
    though the reset observation still updates the prior for ``xi_0``). One step of each recursion must
    reproduce the solution (relative residual ``< rtol``), otherwise the design is infeasible ('riccati').
    The returned arrays have a single step; the controller holds them for the whole episode.
    """
    from scipy.linalg import solve_discrete_are

    n, m = model.n_state, model.n_action
    A, B, C, Q, R, S = model.A, model.B2, model.C, model.Q, model.R, model.S
    Gw, Hw = model.noise_factors
    k_w = Gw.shape[1]
    margins = {"disturbance": 1.0, "estimation": 1.0, "prior": 1.0}
    gamma2 = np.inf if theta == 0 else 1.0 / theta

    def residual(new: np.ndarray, old: np.ndarray) -> float:
        return float(np.linalg.norm(new - old) / max(np.linalg.norm(old), np.finfo(float).tiny))

    try:
        if theta > 0 and k_w > 0:
            bb = np.hstack([B, Gw])
            rr = np.block([[R, np.zeros((m, k_w))], [np.zeros((k_w, m)), -gamma2 * np.eye(k_w)]])
            P = solve_discrete_are(A, bb, Q, rr, s=np.hstack([S, np.zeros((n, k_w))]))
        else:
            P = solve_discrete_are(A, B, Q, R, s=S)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise InfeasibleDesignError(f"control Riccati equation has no stabilising solution: {exc}", "riccati", 0,
                                    -np.inf) from exc
    P = sym(P)
    P_chk, _, K, _, Mu, Pnext = _backward_step(model, theta, P, np.zeros(n), 0, margins)
    if residual(P_chk, P) > rtol or np.linalg.eigvalsh(P).min() < -rtol * max(1.0, np.abs(P).max()):
        raise InfeasibleDesignError("control Riccati solution is not a valid game value", "riccati", 0, -np.inf)
    # affine (tracking) term: stationary p solves p = -Q r + K' S' r + (A - B K)' (P~ P^+ ...) p, linear in p
    r = model.target_state
    if np.any(r):
        gam = np.zeros((n, n))
        if theta > 0 and k_w > 0:
            gam = theta * Gw @ np.linalg.solve(sym(np.eye(k_w) - theta * Gw.T @ P @ Gw), Gw.T)
        lhs = np.eye(n) - (A - B @ K).T @ (np.eye(n) + P @ gam)
        p = np.linalg.solve(lhs, -Q @ r + K.T @ (S.T @ r))
    else:
        p = np.zeros(n)
    _, _, K, k, Mu, Pnext = _backward_step(model, theta, P, p, 0, margins)

    V, Sxy = model.measurement_cov, model.cross_cov
    Wp = model.process_cov
    E0, e0, _, atol = _initial_update(model)
    jitter = INNOVATION_RTOL * max(np.linalg.norm(V, 2), np.linalg.norm(C @ Wp @ C.T, 2), np.finfo(float).tiny)
    Vj = V + jitter * np.eye(model.n_observation)  # the pencil needs an invertible measurement weight
    try:
        if theta > 0:
            Cq = psd_sqrt_factor(Q).T
            nq = Cq.shape[0]
            cc = np.vstack([C, Cq])
            rr = np.block([[Vj, np.zeros((C.shape[0], nq))], [np.zeros((nq, C.shape[0])), -gamma2 * np.eye(nq)]])
            ss = np.hstack([Sxy, np.zeros((n, nq))])
            Sig = solve_discrete_are(A.T, cc.T, Wp, rr, s=ss)
        else:
            Sig = solve_discrete_are(A.T, C.T, Wp, Vj, s=Sxy)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise InfeasibleDesignError(f"filter Riccati equation has no stabilising solution: {exc}", "riccati", 0,
                                    -np.inf) from exc
    Sig = psd_project(Sig)
    H, h, F, Kf, f, Sig_next = _forward_step(model, theta, Sig, P, p, Pnext, K, k, atol, 0, margins)
    if residual(Sig_next, Sig) > max(rtol, 1e3 * jitter / max(np.linalg.norm(Sig), np.finfo(float).tiny)):
        raise InfeasibleDesignError("filter Riccati solution is not a fixed point of the predictor", "riccati", 0,
                                    -np.inf)
    one = np.newaxis
    return Design(K=K[one], k=k[one], P=np.stack([P, P]), p=np.stack([p, p]), Mu=Mu[one], Kf=Kf[one],
                  Sigma=np.stack([Sig, Sig]), E0=E0, e0=e0, F=F[one], G=Kf[one].copy(), f=f[one], H=H[one],
                  h=h[one], margins=margins)


def lqg_expected_cost(model: LinearModel, d: Design) -> float:
    """Expected episode cost of the LQG design ``d`` on its own model (Riccati/Kalman cost formula).

    ``E V_0(x_0) + sum_t [tr(P_{t+1} B1 W B1') + tr(K_t' Mu_t K_t Sigma_t)]``, where ``V_0`` is the
    full-information cost-to-go and the second term is the price of estimating ``x_t`` from the data.
    """
    r = model.target_state
    mu0, P0 = model.x0_mean, model.x0_cov
    Wp = model.process_cov
    total = float(np.sum(d.P[0] * (P0 + np.outer(mu0, mu0))) + 2 * d.p[0] @ mu0)
    rqr = float(r @ model.Q @ r)
    for t in range(model.n_steps):
        total += rqr - float(d.k[t] @ d.Mu[t] @ d.k[t]) + float(np.sum(d.P[t + 1] * Wp))
        total += float(np.sum((d.K[t].T @ d.Mu[t] @ d.K[t]) * d.Sigma[t]))
    return total
