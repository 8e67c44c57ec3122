"""Model cards: the README.md written beside every saved policy."""

from __future__ import annotations

from typing import Any

from huggingface_hub import ModelCard, ModelCardData

from .config import DTConfig


def build_model_card(config: DTConfig, n_parameters: int, n_trainable: int,
                     extra_metadata: dict[str, Any] | None = None, body: str | None = None) -> ModelCard:
    """A Hub model card with dtpolicy metadata (``extra_metadata`` may hold ``model-index``)."""
    base = config.backbone if config.is_pretrained_backbone else config.base_policy
    data = ModelCardData(
        library_name="dtpolicy",
        tags=["decision-transformer", "control", "reinforcement-learning", "dtpolicy"]
        + (["lora", "peft"] if config.lora else []),
        base_model=base,
        **(extra_metadata or {}),
    )
    stats = config.normalization
    backbone = (
        f"pretrained `{config.backbone}`" + (f" @ `{config.backbone_revision}`" if config.backbone_revision else "")
        if config.is_pretrained_backbone
        else f"compact GPT-2 ({config.n_layer} layers x {config.n_embd}, {config.n_head} head(s))"
    )
    lora = f"r={config.lora.r}, alpha={config.lora.alpha} on {config.lora.target_modules}" if config.lora else "none"
    lines = [
        f"# Decision Transformer policy{f' for {config.task}' if config.task else ''}",
        "",
        body or "A Decision Transformer controller saved by [dtpolicy](https://pypi.org/project/dtpolicy/).",
        "",
        "| property | value |",
        "|---|---|",
        f"| observation / action size | {config.obs_dim} / {config.act_dim} |",
        f"| context length K | {config.context_length} |",
        f"| backbone | {backbone} |",
        f"| LoRA | {lora} |",
        f"| base policy | {config.base_policy or '-'} |",
        f"| parameters (trainable) | {n_parameters:,} ({n_trainable:,}) |",
        f"| default target return | {config.target_return:g} |",
        f"| return scale | {stats.return_scale:g} |",
        "",
        "Normalisation statistics and the default target return are stored in `config.json`.",
        "",
        "```python",
        "from dtpolicy import DTPolicy",
        "policy = DTPolicy.from_pretrained(\"<this repo or folder>\")",
        "policy.reset()",
        "action = policy.act(obs, reward)  # reward earned by the previous action, None at the first step",
        "```",
    ]
    return ModelCard(f"---\n{data.to_yaml()}\n---\n\n" + "\n".join(lines) + "\n")
