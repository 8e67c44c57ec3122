"""Finite-horizon LQG: the optimal causal controller for the linear controlgym tasks."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._design import Design, design, lqg_expected_cost
from .linear_controller import LinearFeedbackController
from .linear_model import LinearModel, as_model

__all__ = ["FiniteHorizonLQG", "as_model", "expected_return"]


class FiniteHorizonLQG(LinearFeedbackController):
    """LQR (cross term ``S``, optional target) on the Kalman one-step predictor, over the model's horizon.

    Information structure as in controlgym: the action ``u_t`` sees the reset observation
    ``C x_0 + D21 w'`` and ``y_0 .. y_{t-1}`` with ``y_s = C x_s + D21 w_s``, where the same ``w_s`` drives
    ``x_{s+1}``; the predictor handles that cross-covariance and starts from the prior ``(x0_mean, x0_cov)``
    updated with the reset observation. Optimal among all causal policies for Gaussian ``x_0`` (the linear
    tasks), among linear ones otherwise.

    Args:
        model: a :class:`LinearModel`, or a controlgym env (see ``LinearModel.from_controlgym``).
        n_steps: design horizon (default: the model's). Gains are held at their last value beyond it.

    On he1 the optimum is fragile (see ``LinearModel.regularized``): design on a regularized model and score
    on the true one with ``expected_return_on(true_model)`` for a bounded, more robust loop.

    Attributes:
        model: the design model. design: all gains (``K``, ``k``, ``Kf``, ``P``, ``Sigma``, ...).
    """

    def __init__(self, model: LinearModel | Any, n_steps: int | None = None) -> None:
        self.model = as_model(model, n_steps)
        self.design: Design = design(self.model, theta=0.0)
        d = self.design
        super().__init__(d.E0, d.e0, d.F, d.G, d.f, d.H, d.h)

    @property
    def expected_return(self) -> float:
        """Exact expected return on the design model (the optimum there: the evaluation ceiling)."""
        return -lqg_expected_cost(self.model, self.design)

    @property
    def estimate(self) -> np.ndarray | None:
        """Current state estimate ``E[x_t | data]`` (``None`` before the first ``act``)."""
        return self.state


def expected_return(model: LinearModel | Any, n_steps: int | None = None) -> float:
    """Expected return of the optimal (finite-horizon LQG) controller: the ceiling for evaluations.

    Computed with the Riccati/Kalman cost formula; it is exact also for non-Gaussian initial states
    (then it is the best return of a *linear* controller).
    """
    model = as_model(model, n_steps)
    return -lqg_expected_cost(model, design(model, theta=0.0))
