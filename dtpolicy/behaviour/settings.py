"""Per-task action bounds of the demonstrators and how they were chosen (PPO budgets: ``dtpolicy.data.collect``)."""

from __future__ import annotations

import numpy as np

from ..envs.tasks import DIMS, canonical_task

ACTION_BOUNDS: dict[str, tuple[float, ...]] = {
    "he1": (2.0, 4.0),
    "ac4": (2.0,),
    "cm3": (1.0,),
    "cdr": (0.7,) * 5,
    "burgers": (0.7,) * 5,
}
"""Symmetric action bound per action dimension (PPO acts in ``[-1, 1]``, scaled by this).

Rule: the largest ``|u_i|`` of a model-based reference controller over 200 episodes (x 50 or 100 steps) of the
nominal task, rounded up to one significant digit; PDE tasks take the largest over their five (physically
interchangeable) actuators. References: linear tasks, finite-horizon LQG (he1 with ``state_penalty=1e-4``: the
exact optimum cancels the output and reaches |u| ~ 1e6); CDR, finite-horizon LQ tracking; Burgers, LQ tracking
designed on its linearisation about 0 (the heat equation, nu = 1e-2, phi = 0.125, sample time 0.05). Measured
(q99 / q99.9 / max): he1 u1 0.84/1.18/1.36, u2 1.28/2.58/3.74; ac4 0.96/1.36/1.79; cm3 0.36/0.65/0.91;
CDR max over actuators 0.19/0.62/0.62; Burgers proxy 0.14/0.59/0.61. See docs/datasets.md.
"""


def action_bound(task: str) -> np.ndarray:
    """The action bound of ``task`` as an ``(n_action,)`` array."""
    task = canonical_task(task)
    bound = np.asarray(ACTION_BOUNDS[task], dtype=float)
    if bound.shape != (DIMS[task][1],):
        raise AssertionError(f"{task}: bound {bound} does not match n_action {DIMS[task][1]}")
    return bound

