import torch
from _toy import random_trajectories, tiny_policy
from transformers import GPT2Config, GPT2Model

from dtpolicy import LoraSettings
from dtpolicy.fast_forward import fast_forward, supports_fast_forward


def check_equal(backbone, batch=3, length=24, width=32):
    backbone.eval()
    torch.manual_seed(0)
    x = torch.randn(batch, length, width)
    mask = torch.ones(batch, length, dtype=torch.bool)
    mask[0, :7] = False
    mask[1, :1] = False
    pos = (mask.long().cumsum(1) - 1).clamp(min=0)
    with torch.no_grad():
        ref = backbone(inputs_embeds=x, attention_mask=mask.long(), position_ids=pos).last_hidden_state
        gpt2 = backbone.get_base_model() if hasattr(backbone, "get_base_model") else backbone
        out = fast_forward(gpt2, x, pos, mask)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out[mask], ref[mask], rtol=1e-5, atol=1e-6)


def test_matches_gpt2model_compact_and_multihead():
    torch.manual_seed(0)
    check_equal(GPT2Model(GPT2Config(n_layer=2, n_head=4, n_embd=32, n_positions=64, vocab_size=1)))


def test_matches_gpt2model_with_lora():
    policy = tiny_policy()
    policy.finetune(random_trajectories(2, 10), steps=2, progress=False, lora=LoraSettings(r=2))
    with torch.no_grad():  # make the adapter non-trivial
        for name, p in policy.model.backbone.named_parameters():
            if "lora_B" in name:
                p.normal_()
    check_equal(policy.model.backbone)


def test_unusual_configs_fall_back():
    config = GPT2Config(n_layer=1, n_head=1, n_embd=8, vocab_size=1, scale_attn_by_inverse_layer_idx=True)
    assert not supports_fast_forward(GPT2Model(config))
