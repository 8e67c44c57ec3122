"""LoRA adapters on the GPT-2 backbone, through peft."""

from __future__ import annotations

from pathlib import Path

import torch
from peft import LoraConfig, PeftModel, get_peft_model
from transformers import GPT2Model

from .config import LoraSettings

ADAPTER_CONFIG_NAME = "adapter_config.json"
ADAPTER_WEIGHTS_NAME = "adapter_model.safetensors"


class AdapterMismatchError(ValueError):
    """A LoRA adapter does not fit the backbone it is loaded onto."""


def peft_config(settings: LoraSettings, base_name: str | None = None) -> LoraConfig:
    """The peft ``LoraConfig`` for our settings (GPT-2's Conv1D needs ``fan_in_fan_out``)."""
    return LoraConfig(
        r=settings.r,
        lora_alpha=settings.alpha,
        lora_dropout=settings.dropout,
        target_modules=list(settings.target_modules),
        fan_in_fan_out=True,
        base_model_name_or_path=base_name,
    )


def add_adapter(backbone: GPT2Model, settings: LoraSettings, base_name: str | None = None) -> PeftModel:
    """Wrap a plain backbone with a fresh LoRA adapter; base weights are frozen."""
    return get_peft_model(backbone, peft_config(settings, base_name))


def load_adapter(backbone: GPT2Model, folder: str | Path, trainable: bool = False) -> PeftModel:
    """Load the adapter saved in ``folder`` onto ``backbone``."""
    try:
        return PeftModel.from_pretrained(backbone, str(folder), is_trainable=trainable)
    except RuntimeError as exc:
        raise AdapterMismatchError(
            f"the LoRA adapter in {folder} does not fit its base backbone "
            f"(n_embd={backbone.config.n_embd}, n_layer={backbone.config.n_layer}): {exc}"
        ) from exc


def is_adapted(backbone: torch.nn.Module) -> bool:
    """Whether the backbone carries a peft adapter."""
    return isinstance(backbone, PeftModel)


def plain_backbone_state_dict(backbone: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The backbone's base weights under plain GPT-2 names, without any LoRA tensors."""
    if not is_adapted(backbone):
        return dict(backbone.state_dict())
    state = backbone.get_base_model().state_dict()
    return {k.replace(".base_layer.", "."): v for k, v in state.items() if "lora_" not in k}
