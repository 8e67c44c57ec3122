"""dtpolicy: Decision Transformer controllers for partially observable continuous control."""

from .config import ConfigError, DTConfig, LoraSettings, Normalization
from .hub import UnknownModelError, available_models
from .io import WeightsError
from .lora import AdapterMismatchError
from .policy import DTPolicy
from .training import TrainConfig, Trainer, TrainResult
from .trajectory import Trajectory, returns_to_go

__version__ = "0.1.0"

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
