"""Configuration dataclasses, saved as ``config.json`` beside the weights.

Everything needed to rebuild a policy and to run it lives here: the
architecture, the backbone (compact from scratch or a pretrained GPT-2 with
LoRA), and the normalisation statistics and default target return fitted from
data. Nothing about a model has to be read off a README.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

CONFIG_NAME = "config.json"
FORMAT_VERSION = 1


class ConfigError(ValueError):
    """A configuration value or file is invalid."""


def read_config(folder: str | Path) -> dict[str, Any]:
    """The JSON object in ``folder/config.json`` (a policy's or a shared backbone's)."""
    path = Path(folder) / CONFIG_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no {CONFIG_NAME} in {folder}: not a dtpolicy model folder")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a JSON object")
    return data


def _check_keys(cls: type, data: dict[str, Any], where: str) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; expected a subset of {sorted(known)}")


@dataclass
class LoraSettings:
    """LoRA adapter settings (peft ``LoraConfig``) applied to the GPT-2 backbone."""

    r: int = 32
    alpha: int = 64
    dropout: float = 0.1
    target_modules: list[str] = field(default_factory=lambda: ["c_attn"])

    def __post_init__(self) -> None:
        if self.r < 1:
            raise ConfigError(f"LoRA rank r must be >= 1, got {self.r}")
        if not self.target_modules:
            raise ConfigError("LoRA target_modules must name at least one module")


@dataclass
class Normalization:
    """Statistics that map raw environment quantities to model inputs.

    Observations are standardised with ``obs_mean``/``obs_std``, actions with
    ``action_mean``/``action_std``, returns-to-go are divided by
    ``return_scale``. ``action_low``/``action_high`` (optional) clip actions
    the policy emits.
    """

    obs_mean: list[float]
    obs_std: list[float]
    action_mean: list[float]
    action_std: list[float]
    return_scale: float = 1.0
    action_low: list[float] | None = None
    action_high: list[float] | None = None

    @classmethod
    def identity(cls, obs_dim: int, act_dim: int) -> Normalization:
        """Statistics that leave every quantity unchanged."""
        return cls([0.0] * obs_dim, [1.0] * obs_dim, [0.0] * act_dim, [1.0] * act_dim)

    def validate(self, obs_dim: int, act_dim: int) -> None:
        """Raise :class:`ConfigError` unless the statistics fit the dimensions."""
        for name, values, dim in (
            ("obs_mean", self.obs_mean, obs_dim),
            ("obs_std", self.obs_std, obs_dim),
            ("action_mean", self.action_mean, act_dim),
            ("action_std", self.action_std, act_dim),
            ("action_low", self.action_low, act_dim),
            ("action_high", self.action_high, act_dim),
        ):
            if values is None:
                continue
            if len(values) != dim:
                raise ConfigError(f"normalization.{name} has length {len(values)}, expected {dim}")
            bounds = name in ("action_low", "action_high")  # may be infinite, never NaN
            if any(math.isnan(v) if bounds else not math.isfinite(v) for v in values):
                raise ConfigError(f"normalization.{name} must be {'non-NaN' if bounds else 'finite'}, got {values}")
        for name in ("obs_std", "action_std"):
            if any(v <= 0 for v in getattr(self, name)):
                raise ConfigError(f"normalization.{name} must be > 0, got {getattr(self, name)}")
        if not (math.isfinite(self.return_scale) and self.return_scale > 0):
            raise ConfigError(f"normalization.return_scale must be finite and > 0, got {self.return_scale}")
        if (self.action_low is None) != (self.action_high is None):
            raise ConfigError("normalization.action_low and action_high must be given together")
        if self.action_low is not None and any(
            lo > hi for lo, hi in zip(self.action_low, self.action_high, strict=True)
        ):
            raise ConfigError("normalization.action_low must be <= action_high elementwise")


@dataclass
class DTConfig:
    """Architecture and data statistics of a Decision Transformer policy.

    Args:
        obs_dim: observation size.
        act_dim: action size.
        context_length: K, the number of (return-to-go, observation, action) steps seen.
        backbone: ``"compact"`` for a GPT-2 architecture trained from scratch
            (sized by ``n_layer``/``n_head``/``n_embd``), or the Hub id or
            local path of a pretrained GPT-2 checkpoint (e.g.
            ``"openai-community/gpt2"``), which is frozen and adapted with LoRA.
        backbone_revision: revision of the pretrained checkpoint.
        n_layer, n_head, n_embd: compact backbone size (ignored for pretrained).
        dropout: dropout in the backbone and the embeddings.
        mlp_hidden: hidden width of the embedding and action-head MLPs (default n_embd).
        use_timestep: add a learned embedding of the absolute timestep.
        action_inputs: feed the window's past actions to the model. ``False`` zeroes them
            (the token layout stays), so the policy conditions on returns and observations
            only and cannot copy its own previous action ("copycat" imitation).
        max_timestep: size of that embedding; later steps reuse the last entry.
        lora: LoRA settings when the backbone carries an adapter, else ``None``.
        base_policy: for an adapter over a compact backbone, where the base
            policy's weights come from (zoo name, folder or Hub id); ``None``
            when the base weights are stored with the adapter.
        base_revision: Hub revision of ``base_policy``.
        target_return: default return-to-go prompt for :meth:`DTPolicy.reset`.
        normalization: statistics, fitted from data by the trainer.
        task: free-form name of the task family the policy was trained on.
    """

    obs_dim: int
    act_dim: int
    context_length: int = 20
    backbone: str = "compact"
    backbone_revision: str | None = None
    n_layer: int = 3
    n_head: int = 1
    n_embd: int = 128
    dropout: float = 0.1
    mlp_hidden: int | None = None
    use_timestep: bool = True
    action_inputs: bool = True
    max_timestep: int = 1024
    lora: LoraSettings | None = None
    base_policy: str | None = None
    base_revision: str | None = None
    target_return: float = 0.0
    normalization: Normalization | None = None
    task: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.lora, dict):
            self.lora = LoraSettings(**self.lora)
        if isinstance(self.normalization, dict):
            self.normalization = Normalization(**self.normalization)
        for name in ("obs_dim", "act_dim", "context_length", "n_layer", "n_head", "n_embd", "max_timestep"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"DTConfig.{name} must be a positive integer, got {value!r}")
        if self.backbone == "compact" and self.n_embd % self.n_head:
            raise ConfigError(f"DTConfig.n_embd ({self.n_embd}) must be divisible by n_head ({self.n_head})")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"DTConfig.dropout must be in [0, 1), got {self.dropout}")
        if not math.isfinite(self.target_return):
            raise ConfigError(f"DTConfig.target_return must be finite, got {self.target_return}")
        if self.normalization is None:
            self.normalization = Normalization.identity(self.obs_dim, self.act_dim)
        self.normalization.validate(self.obs_dim, self.act_dim)

    @property
    def is_pretrained_backbone(self) -> bool:
        """Whether the backbone is a pretrained GPT-2 checkpoint (paper recipe)."""
        return self.backbone != "compact"

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form, with a format version."""
        return {"format_version": FORMAT_VERSION, "model_type": "dtpolicy", **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DTConfig:
        """Build from :meth:`to_dict` output, rejecting unknown keys."""
        data = dict(data)
        version = data.pop("format_version", FORMAT_VERSION)
        if version > FORMAT_VERSION:
            raise ConfigError(f"config format_version {version} is newer than this dtpolicy ({FORMAT_VERSION})")
        model_type = data.pop("model_type", "dtpolicy")
        if model_type != "dtpolicy":
            raise ConfigError(f"config model_type is {model_type!r}, expected 'dtpolicy'")
        _check_keys(cls, data, "config")
        for key, sub in (("lora", LoraSettings), ("normalization", Normalization)):
            if isinstance(data.get(key), dict):
                _check_keys(sub, data[key], f"config.{key}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ConfigError(f"invalid config: {exc}") from exc

    def save(self, folder: str | Path) -> Path:
        """Write ``config.json`` into ``folder``."""
        path = Path(folder) / CONFIG_NAME
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, folder: str | Path) -> DTConfig:
        """Read ``config.json`` from ``folder``."""
        data = read_config(folder)
        return cls.from_dict(data)
