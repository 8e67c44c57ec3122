"""Environments for dtpolicy. Importing this module registers their Gymnasium ids.

* ``dtpolicy/toy-linear-v0``: the scalar toy task (:mod:`dtpolicy.envs.toy`).
* ``dtpolicy/he1-v0``, ``dtpolicy/ac4-v0``, ``dtpolicy/cm3-v0``, ``dtpolicy/cdr-v0``, ``dtpolicy/burgers-v0``: the
  paper's controlgym tasks (nominal by default; pass ``params=`` a dict or a :class:`TaskSpec` to
  ``gymnasium.make`` for another member of the family).

Importing this module does not import controlgym; that happens (with ``warnings.filters`` preserved) when the
first controlgym env is made.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from .controlgym_env import ControlGymEnv
from .tasks import (
    DEFAULT_MODE,
    FAMILY_SIZES,
    PERTURBATION_SIZES,
    SPLITS,
    TASKS,
    TaskSpec,
    nominal_spec,
    task_family,
    validate_params,
)
from .toy import ScalarLinearEnv, linear_feedback_gain

TOY_ID = "dtpolicy/toy-linear-v0"

ENV_IDS: dict[str, str] = {task: f"dtpolicy/{task}-v0" for task in TASKS}
"""Gymnasium id of each controlgym task."""

if TOY_ID not in gymnasium.registry:
    gymnasium.register(TOY_ID, entry_point="dtpolicy.envs.toy:ScalarLinearEnv")

for _task, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(_id, entry_point="dtpolicy.envs.controlgym_env:ControlGymEnv", kwargs={"task": _task})


def make(task: str, params: dict[str, Any] | TaskSpec | None = None, seed: int | None = None,
         **kwargs: Any) -> ControlGymEnv:
    """Build one of the paper's tasks as a :class:`ControlGymEnv` (no Gymnasium wrappers).

    Args:
        task: one of :data:`TASKS` (``"he1"``, ``"ac4"``, ``"cm3"``, ``"cdr"``, ``"burgers"``); unknown names raise
            ``ValueError`` listing the valid ones.
        params: ``None`` for the nominal task, a parameter dict, or a :class:`TaskSpec` (e.g. from
            :func:`task_family`). Invalid parameters raise ``ValueError`` naming the parameter and its range.
        seed: seeds the first ``reset()`` (if called without a seed) and the action/observation spaces.
        **kwargs: passed to :class:`ControlGymEnv` (``max_abs_state``).
    """
    return ControlGymEnv(task, params=params, seed=seed, **kwargs)


__all__ = [
    "DEFAULT_MODE",
    "ENV_IDS",
    "FAMILY_SIZES",
    "PERTURBATION_SIZES",
    "SPLITS",
    "TASKS",
    "TOY_ID",
    "ControlGymEnv",
    "ScalarLinearEnv",
    "TaskSpec",
    "linear_feedback_gain",
    "make",
    "nominal_spec",
    "task_family",
    "validate_params",
]
