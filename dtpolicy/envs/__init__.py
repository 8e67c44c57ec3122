"""Environments for dtpolicy. Importing this module registers their Gymnasium ids."""

from __future__ import annotations

import gymnasium

from .toy import ScalarLinearEnv, linear_feedback_gain

TOY_ID = "dtpolicy/toy-linear-v0"

if TOY_ID not in gymnasium.registry:
    gymnasium.register(TOY_ID, entry_point="dtpolicy.envs.toy:ScalarLinearEnv")

__all__ = ["TOY_ID", "ScalarLinearEnv", "linear_feedback_gain"]
