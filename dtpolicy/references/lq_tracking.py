"""Finite-horizon LQ tracking with a Kalman predictor, for the convection-diffusion-reaction PDE."""

from __future__ import annotations

from typing import Any

from .linear_model import LinearModel
from .lqg import FiniteHorizonLQG

__all__ = ["LQTrackingController"]


class LQTrackingController(FiniteHorizonLQG):
    """LQ tracking of ``model.target`` on the Kalman one-step predictor.

    The same design as :class:`FiniteHorizonLQG` (whose backward pass carries the affine tracking term
    ``k_t`` driven by the target); this name documents the PDE use. For CDR, ``LinearModel.from_controlgym``
    supplies ``x' = A x + B2 u + d`` with ``d ~ N(0, process_noise_cov I)``, sensor noise
    ``N(0, sensor_noise_cov I)`` independent of ``d``, the target from ``env.target_state`` and the exact
    mean and covariance of the random sech initial pulse. The initial state is not Gaussian, so this is the
    optimal *linear* controller; ``expected_return`` is exact.

    Args:
        model: a :class:`LinearModel` (or a CDR env); its ``target`` is tracked (``None``: regulate to 0).
        n_steps: design horizon (default: the model's).
    """

    def __init__(self, model: LinearModel | Any, n_steps: int | None = None) -> None:
        super().__init__(model, n_steps)
