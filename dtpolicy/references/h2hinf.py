"""Output-feedback mixed H2/H-infinity (soft-constrained game) controller, finite horizon."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ._design import Design, InfeasibleDesignError, design, stationary_design
from .linear_controller import LinearFeedbackController, closed_loop_expected_return
from .linear_model import LinearModel, as_model

__all__ = ["PAPER_GAMMAS", "H2HinfController", "H2HinfInfeasibleError", "min_feasible_gamma", "select_gamma"]

PAPER_GAMMAS: tuple[float, ...] = (0.5, 1, 2, 3, 4, 5, 10, 20, 50, 100, 200, 500, 1000)
"""The robustness parameters the paper selects from."""

H2HinfInfeasibleError = InfeasibleDesignError
"""Raised when ``gamma`` is too small: ``.condition`` ('disturbance', 'filter' or 'coupling'), ``.step``."""


def _weighted(model: LinearModel, weighting: str) -> LinearModel:
    if weighting == "model":
        return model
    if weighting == "raw":
        return model.replace(disturbance_cov=np.eye(model.n_disturbance), x0_cov=np.eye(model.n_state))
    raise ValueError(f"weighting must be 'model' or 'raw', got {weighting!r}")


def _theta(gamma: float) -> float:
    gamma = float(gamma)
    if not gamma > 0:
        raise ValueError(f"gamma must be positive, got {gamma}")
    return 0.0 if np.isinf(gamma) else gamma**-2


def _design(model: LinearModel, theta: float, stationary: bool) -> Design:
    return stationary_design(model, theta) if stationary else design(model, theta)


class H2HinfController(LinearFeedbackController):
    """Central controller of the finite-horizon soft-constrained LQ game with controlgym's information structure.

    Designed on a (nominal) model, it minimises the worst case over disturbances of
    ``sum_t c(x_t, u_t) - gamma^2 (|x_0 - x0_mean|^2_{Pi^-1} + |w'|^2_{W^-1} + sum_t |w_t|^2_{W^-1})``
    (Basar & Bernhard 1995, ch. 6, one-step-delayed measurements; cross term ``S``, correlated
    state/observation noise and a target are handled). When it exists, the closed loop on the design model
    has finite-horizon l2 gain ``<= gamma`` from the normalised disturbances to the cost output
    (:func:`~dtpolicy.references.linear_controller.closed_loop_gain`); as ``gamma -> inf`` it tends to
    :class:`~dtpolicy.references.lqg.FiniteHorizonLQG`. It is then run on the true env, whose disturbance is
    random, not worst case.

    Args:
        model: the design model (:class:`LinearModel` or a controlgym env).
        gamma: robustness parameter (> 0; ``inf`` gives LQG).
        n_steps: design horizon (default: the model's).
        stationary: use the infinite-horizon (time-invariant) controller instead: stabilising solutions of
            the game and filter algebraic Riccati equations, gains held for the whole episode; the initial state
            is then not part of the game (no 'prior' condition).
        weighting: ``"model"`` (default) weighs ``w`` and ``x_0`` by the model's covariances
            (``W = noise_cov I``, ``Pi = random_init_state_cov I``), so gamma is the gain for disturbances
            measured in their own standard deviations; ``"raw"`` uses ``W = I`` and ``Pi = I`` (the textbook
            ``|w|^2`` penalty on controlgym's raw ``w``; then large gamma gives LQG for those covariances).

    Raises:
        H2HinfInfeasibleError: ``gamma`` below the existence threshold (see :func:`min_feasible_gamma`).
    """

    def __init__(self, model: LinearModel | Any, gamma: float, n_steps: int | None = None,
                 weighting: str = "model", stationary: bool = False) -> None:
        self.model = as_model(model, n_steps)
        self.gamma = float(gamma)
        self.weighting = weighting
        self.stationary = bool(stationary)
        self.design: Design = _design(_weighted(self.model, weighting), _theta(gamma), self.stationary)
        d = self.design
        super().__init__(d.E0, d.e0, d.F, d.G, d.f, d.H, d.h)

    @staticmethod
    def is_feasible(model: LinearModel | Any, gamma: float, n_steps: int | None = None,
                    weighting: str = "model", stationary: bool = False) -> bool:
        """Whether the controller exists for ``gamma`` (the flag form of the constructor's exception)."""
        try:
            _design(_weighted(as_model(model, n_steps), weighting), _theta(gamma), stationary)
        except InfeasibleDesignError:
            return False
        return True


def min_feasible_gamma(model: LinearModel | Any, n_steps: int | None = None, weighting: str = "model",
                       stationary: bool = False, rtol: float = 1e-3, upper: float = 1e8) -> float:
    """Smallest feasible gamma (to relative precision ``rtol``), by bisection on ``log gamma``.

    Raises:
        ValueError: if even ``upper`` is infeasible.
    """
    model = _weighted(as_model(model, n_steps), weighting)

    def ok(g: float) -> bool:
        try:
            _design(model, _theta(g), stationary)
        except InfeasibleDesignError:
            return False
        return True

    hi = 1.0
    while not ok(hi):
        hi *= 4.0
        if hi > upper:
            raise ValueError(f"no feasible gamma below {upper}")
    lo = hi / 4.0
    while ok(lo):
        hi, lo = lo, lo / 4.0
        if lo < 1e-12:
            return hi
    while hi / lo > 1 + rtol:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def select_gamma(design_model: LinearModel | Any, eval_models: Iterable[LinearModel] | None = None,
                 gammas: Sequence[float] = PAPER_GAMMAS, weighting: str = "model",
                 stationary: bool = False) -> tuple[float, float]:
    """Pick gamma from ``gammas`` maximising the mean exact expected return over ``eval_models``.

    Args:
        design_model: nominal model the controllers are designed on.
        eval_models: true systems to score on (default: the design model).
        gammas: candidates; infeasible ones are skipped.

    Returns:
        ``(gamma, mean expected return)``.

    Raises:
        ValueError: if no candidate is feasible.
    """
    design_model = as_model(design_model)
    evals = [design_model] if eval_models is None else [as_model(m) for m in eval_models]
    best: tuple[float, float] | None = None
    for g in gammas:
        try:
            ctrl = H2HinfController(design_model, g, weighting=weighting, stationary=stationary)
        except InfeasibleDesignError:
            continue
        score = float(np.mean([closed_loop_expected_return(m, ctrl) for m in evals]))
        if best is None or score > best[1]:
            best = (float(g), score)
    if best is None:
        raise ValueError(f"no feasible gamma among {list(gammas)}")
    return best
