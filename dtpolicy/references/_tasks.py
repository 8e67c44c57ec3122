"""The paper's controlgym tasks, built without leaking controlgym's global warning filter.

Used by ``python -m dtpolicy.references``; the controllers themselves never import controlgym.
"""

from __future__ import annotations

import warnings
from types import ModuleType
from typing import Any

import numpy as np

LINEAR_TASKS: dict[str, dict[str, float]] = {
    "he1": {"n_steps": 50, "sample_time": 0.05, "noise_cov": 0.01},
    "ac4": {"n_steps": 50, "sample_time": 0.05, "noise_cov": 0.01},
    "cm3": {"n_steps": 50, "sample_time": 0.25, "noise_cov": 0.01},
}

CDR_NOMINAL: dict[str, float] = {"nu": 0.01, "c": 0.1, "zeta": 0.0, "phi": 0.1}


def import_controlgym() -> ModuleType:
    """``import controlgym`` with ``warnings.filters`` restored afterwards (it sets them to 'error')."""
    with warnings.catch_warnings():
        import controlgym
    return controlgym


def make(task_id: str, **kwargs: Any) -> Any:
    """``controlgym.make`` with its ``importlib.resources`` DeprecationWarning silenced, filters restored."""
    controlgym = import_controlgym()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return controlgym.make(task_id, **kwargs)


def make_linear(name: str, **overrides: Any) -> Any:
    """One of the paper's linear tasks (he1, ac4, cm3) with the paper's settings."""
    return make(name, **{**LINEAR_TASKS[name], **overrides})


def make_cdr(nu: float = 0.01, c: float = 0.1, zeta: float = 0.0, phi: float = 0.1, **overrides: Any) -> Any:
    """The paper's convection-diffusion-reaction task with target ``0.5 - 0.5 sech(20 x - 10 L)``."""
    kwargs = {"n_steps": 100, "sample_time": 0.1, "n_state": 64, "n_action": 5, "n_observation": 10,
              "diffusivity_constant": nu, "convective_velocity": c, "reaction_constant": zeta,
              "control_sup_width": phi, "process_noise_cov": 0.0, "sensor_noise_cov": 0.25, **overrides}
    env = make("convection_diffusion_reaction", **kwargs)
    x, length = env.domain_coordinates, env.domain_length
    env.set_target_state(0.5 - 0.5 / np.cosh(20 * x - 10 * length))
    return env


def episode_returns(env: Any, controller: Any, seeds: range | list[int]) -> np.ndarray:
    """Returns of one episode per seed (``env.reset(seed=s)``), the DTPolicy loop: reset obs first."""
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        controller.reset()
        total, reward, done = 0.0, None, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(controller.act(obs, reward))
            total += reward
            done = terminated or truncated
        out.append(total)
    return np.asarray(out)
