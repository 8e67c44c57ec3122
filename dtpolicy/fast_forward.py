"""A lean inference pass through a transformers GPT-2 backbone.

``GPT2Model.forward`` spends most of a single-environment step in generic
machinery (mask construction, output bookkeeping, dispatch). In eval mode the
same computation is a short loop over the model's own submodules (layer norms,
``c_attn``/``c_proj`` projections, MLPs, including any peft LoRA wrappers on
them), which this module runs with one fused ``scaled_dot_product_attention``
per layer. It gives the same hidden states as ``GPT2Model`` (tested to agree
within float32 rounding) and is used only at inference; training always uses ``GPT2Model``.
This is also where an incremental key/value cache would go.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from transformers import GPT2Model
from transformers.activations import NewGELUActivation


def _mlp(mlp: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """GPT-2's MLP; its tanh-approximated GELU ("gelu_new") runs as PyTorch's fused kernel (same formula,
    within float32 rounding), which saves most of the elementwise work of a batched step."""
    h = mlp.c_fc(x)
    h = F.gelu(h, approximate="tanh") if isinstance(mlp.act, NewGELUActivation) else mlp.act(h)
    return mlp.c_proj(h)


def supports_fast_forward(backbone: GPT2Model) -> bool:
    """Whether the backbone's configuration is the plain GPT-2 computation this pass implements."""
    config = backbone.config
    return (
        not getattr(config, "scale_attn_by_inverse_layer_idx", False)
        and not getattr(config, "reorder_and_upcast_attn", False)
        and not getattr(config, "add_cross_attention", False)
        and getattr(config, "scale_attn_weights", True)
    )


def fast_forward(backbone: GPT2Model, inputs_embeds: torch.Tensor, position_ids: torch.Tensor,
                 mask: torch.Tensor) -> torch.Tensor:
    """Last hidden states of ``backbone`` (eval mode) for (B, T, H) embeddings and a (B, T) bool mask."""
    batch, length, width = inputs_embeds.shape
    n_head = backbone.config.n_head
    causal = torch.ones(length, length, dtype=torch.bool, device=mask.device).tril_()
    # padded queries attend to themselves only, so no row is fully masked; real tokens never see padding
    allowed = (causal & mask[:, None, :]) | torch.eye(length, dtype=torch.bool, device=mask.device)
    allowed = allowed[:, None]
    h = inputs_embeds + backbone.wpe(position_ids)
    for block in backbone.h:
        q, k, v = block.attn.c_attn(block.ln_1(h)).split(width, dim=2)
        q, k, v = (t.view(batch, length, n_head, width // n_head).transpose(1, 2) for t in (q, k, v))
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=allowed)
        h = h + block.attn.c_proj(attended.transpose(1, 2).reshape(batch, length, width))
        h = h + _mlp(block.mlp, block.ln_2(h))
    return backbone.ln_f(h)
