"""Model-based reference controllers for the controlgym tasks, with the ``DTPolicy`` interface.

All controllers have ``reset(target_return=None)`` and ``act(obs, reward=None) -> action`` so one evaluator
runs them and the Decision Transformer alike. They take the task as data: a :class:`LinearModel`, built from
a controlgym env with :meth:`LinearModel.from_controlgym` (this package never imports controlgym).

* :class:`ZeroController` - zeros.
* :class:`FiniteHorizonLQG` - the optimal causal controller of the linear tasks; :func:`expected_return`
  is its exact expected return (the ceiling).
* :class:`LQTrackingController` - LQ tracking + Kalman predictor for the convection-diffusion-reaction PDE.
* :class:`H2HinfController` - output-feedback H2/H-infinity (game) controller with robustness parameter gamma.
* :class:`StaticOutputFeedback` - memoryless linear baseline; :func:`closed_loop_expected_return` scores
  any of the linear controllers exactly on any linear model (e.g. a perturbed one).

Robustness caveat (he1): the finite-horizon designs are exact optima on their own model but rely on he1's
exact output cancellation (``Q - S R^-1 S' = 0``) and noise-free sensor; designed on the nominal model they
diverge on perturbed he1 systems, while ``H2HinfController(..., stationary=True)`` (stabilising algebraic
Riccati solutions) stays near -13 to -14. See ``LinearModel.regularized`` for a middle ground.
``python -m dtpolicy.references`` prints Monte Carlo and exact returns on the nominal tasks.
"""

from ._design import InfeasibleDesignError
from .h2hinf import PAPER_GAMMAS, H2HinfController, H2HinfInfeasibleError, min_feasible_gamma, select_gamma
from .linear_controller import (
    LinearFeedbackController,
    StaticOutputFeedback,
    closed_loop_expected_return,
    closed_loop_gain,
)
from .linear_model import LinearModel, as_model, cdr_initial_moments, unwrap_controlgym
from .lq_tracking import LQTrackingController
from .lqg import FiniteHorizonLQG, expected_return
from .zero import ZeroController

__all__ = [
    "PAPER_GAMMAS",
    "FiniteHorizonLQG",
    "H2HinfController",
    "H2HinfInfeasibleError",
    "InfeasibleDesignError",
    "LQTrackingController",
    "LinearFeedbackController",
    "LinearModel",
    "StaticOutputFeedback",
    "ZeroController",
    "as_model",
    "cdr_initial_moments",
    "closed_loop_expected_return",
    "closed_loop_gain",
    "expected_return",
    "min_feasible_gamma",
    "select_gamma",
    "unwrap_controlgym",
]
