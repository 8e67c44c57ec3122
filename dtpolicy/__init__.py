"""dtpolicy: Decision Transformer controllers for partially observable continuous control.

The public names are imported lazily, so ``import dtpolicy.envs`` does not pay
for torch and transformers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "AdapterMismatchError": "lora",
    "ConfigError": "config",
    "DTConfig": "config",
    "DTPolicy": "policy",
    "LoraSettings": "config",
    "Normalization": "config",
    "TrainConfig": "training",
    "TrainResult": "training",
    "Trainer": "training",
    "Trajectory": "trajectory",
    "UnknownModelError": "hub",
    "WeightsError": "io",
    "available_models": "hub",
    "returns_to_go": "trajectory",
}

__all__ = [
    "AdapterMismatchError",
    "ConfigError",
    "DTConfig",
    "DTPolicy",
    "LoraSettings",
    "Normalization",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "Trajectory",
    "UnknownModelError",
    "WeightsError",
    "available_models",
    "returns_to_go",
]

if TYPE_CHECKING:
    from .config import ConfigError, DTConfig, LoraSettings, Normalization
    from .hub import UnknownModelError, available_models
    from .io import WeightsError
    from .lora import AdapterMismatchError
    from .policy import DTPolicy
    from .training import TrainConfig, Trainer, TrainResult
    from .trajectory import Trajectory, returns_to_go


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dtpolicy' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
