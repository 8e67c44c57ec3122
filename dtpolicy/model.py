"""The Decision Transformer network: MLP token embeddings around a GPT-2 backbone.

Tokens are interleaved per step as (return-to-go, observation, action); the
action at step t is predicted from the hidden state of the observation token
of step t, so it sees R_0..R_t, o_0..o_t and a_0..a_{t-1} of the window.
GPT-2 position ids count from the first valid (unpadded) token of the window,
so a window means the same thing at the start of an episode as in its middle;
the optional timestep embedding carries absolute time.
"""

from __future__ import annotations

import torch
from torch import nn
from transformers import GPT2Config, GPT2Model

from .config import DTConfig
from .fast_forward import fast_forward, supports_fast_forward

TOKENS_PER_STEP = 3


class ResidualMLP(nn.Module):
    """Linear projection followed by a residual GELU MLP (LaMo's embedding block)."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.proj = nn.Linear(in_dim, out_dim)
        self.mlp = nn.Sequential(
            nn.GELU(), nn.Linear(out_dim, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, out_dim)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.proj(x)
        return h + self.mlp(h)


class ActionHead(nn.Module):
    """Three-layer MLP from a hidden state to a (normalised) action."""

    def __init__(self, n_embd: int, hidden: int, act_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(n_embd, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, act_dim)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def compact_backbone_config(config: DTConfig) -> GPT2Config:
    """The GPT-2 configuration of the compact, trained-from-scratch backbone."""
    gpt2 = GPT2Config(
        vocab_size=1,  # inputs are embeddings; the token table is unused
        n_positions=TOKENS_PER_STEP * config.context_length,
        n_embd=config.n_embd,
        n_layer=config.n_layer,
        n_head=config.n_head,
        resid_pdrop=config.dropout,
        embd_pdrop=config.dropout,
        attn_pdrop=config.dropout,
        bos_token_id=0,
        eos_token_id=0,
    )
    gpt2._attn_implementation = "sdpa"
    return gpt2


def build_backbone(config: DTConfig) -> GPT2Model:
    """A plain GPT-2 backbone: randomly initialised (compact) or loaded from a checkpoint."""
    if not config.is_pretrained_backbone:
        return GPT2Model(compact_backbone_config(config))
    try:
        backbone = GPT2Model.from_pretrained(config.backbone, revision=config.backbone_revision)
    except OSError as exc:
        raise OSError(f"could not load the pretrained GPT-2 backbone {config.backbone!r}: {exc}") from exc
    needed = TOKENS_PER_STEP * config.context_length
    if backbone.config.n_positions < needed:
        raise ValueError(
            f"backbone {config.backbone!r} has {backbone.config.n_positions} positions; "
            f"context_length={config.context_length} needs {needed}"
        )
    return backbone


class DecisionTransformer(nn.Module):
    """Maps windows of (return-to-go, observation, action) to predicted actions.

    All inputs and outputs are normalised; :class:`dtpolicy.DTPolicy` and the
    trainer convert raw quantities with :meth:`normalize_obs` and friends.
    """

    def __init__(self, config: DTConfig, backbone: GPT2Model | None = None) -> None:
        super().__init__()
        self.config = config
        self.backbone = backbone if backbone is not None else build_backbone(config)
        n_embd = self.backbone.config.n_embd
        hidden = config.mlp_hidden or n_embd
        self.n_embd = n_embd
        self.embed_return = ResidualMLP(1, n_embd, hidden, config.dropout)
        self.embed_obs = ResidualMLP(config.obs_dim, n_embd, hidden, config.dropout)
        self.embed_action = ResidualMLP(config.act_dim, n_embd, hidden, config.dropout)
        self.embed_timestep = nn.Embedding(config.max_timestep, n_embd) if config.use_timestep else None
        self.embed_ln = nn.LayerNorm(n_embd)
        self.embed_drop = nn.Dropout(config.dropout)
        self.predict_action = ActionHead(n_embd, hidden, config.act_dim)
        self._register_statistics()

    def _register_statistics(self) -> None:
        stats = self.config.normalization
        as_tensor = lambda values: torch.tensor(values, dtype=torch.float32)  # noqa: E731
        self.register_buffer("obs_mean", as_tensor(stats.obs_mean), persistent=False)
        self.register_buffer("obs_std", as_tensor(stats.obs_std), persistent=False)
        self.register_buffer("action_mean", as_tensor(stats.action_mean), persistent=False)
        self.register_buffer("action_std", as_tensor(stats.action_std), persistent=False)
        low = stats.action_low if stats.action_low is not None else [-float("inf")] * self.config.act_dim
        high = stats.action_high if stats.action_high is not None else [float("inf")] * self.config.act_dim
        self.register_buffer("action_low", as_tensor(low), persistent=False)
        self.register_buffer("action_high", as_tensor(high), persistent=False)

    def refresh_statistics(self) -> None:
        """Re-read the normalisation buffers from ``config.normalization``."""
        device = self.obs_mean.device
        self._register_statistics()
        self.to(device)

    # --- normalisation, shared by training and inference -------------------
    def normalize_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    def normalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_mean) / self.action_std

    def denormalize_action(self, action: torch.Tensor) -> torch.Tensor:
        """Raw action from a normalised prediction, clipped to the action bounds."""
        raw = action * self.action_std + self.action_mean
        return torch.maximum(torch.minimum(raw, self.action_high), self.action_low)

    def normalize_return(self, rtg: torch.Tensor) -> torch.Tensor:
        return rtg / self.config.normalization.return_scale

    # --- the network --------------------------------------------------------
    def _finish_token(self, embedding: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        if self.embed_timestep is not None:
            embedding = embedding + self.embed_timestep(timesteps.clamp(max=self.config.max_timestep - 1))
        return self.embed_drop(self.embed_ln(embedding))

    def embed_steps(self, returns_to_go: torch.Tensor, observations: torch.Tensor,
                    timesteps: torch.Tensor) -> torch.Tensor:
        """(..., 2, H) return-to-go and observation tokens; each token depends on its own step only."""
        return torch.stack((self._finish_token(self.embed_return(returns_to_go), timesteps),
                            self._finish_token(self.embed_obs(observations), timesteps)), dim=-2)

    def embed_actions(self, actions: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """(..., H) action tokens (of zeros when ``config.action_inputs`` is off)."""
        if not self.config.action_inputs:
            actions = torch.zeros_like(actions)
        return self._finish_token(self.embed_action(actions), timesteps)

    def encode(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Run the backbone over (B, K, 3, H) tokens; returns (B, K, H) observation-token states."""
        batch, steps = mask.shape
        token_mask = mask.repeat_interleave(TOKENS_PER_STEP, dim=1).long()
        position_ids = (token_mask.cumsum(dim=1) - 1).clamp(min=0)
        embeds = tokens.reshape(batch, TOKENS_PER_STEP * steps, self.n_embd)
        gpt2 = self.gpt2
        if not self.training and supports_fast_forward(gpt2):
            hidden = fast_forward(gpt2, embeds, position_ids, token_mask.bool())
        else:
            hidden = self.backbone(inputs_embeds=embeds, attention_mask=token_mask,
                                   position_ids=position_ids).last_hidden_state
        return hidden.reshape(batch, steps, TOKENS_PER_STEP, self.n_embd)[:, :, 1]

    def forward(
        self,
        returns_to_go: torch.Tensor,
        observations: torch.Tensor,
        actions: torch.Tensor,
        timesteps: torch.Tensor,
        mask: torch.Tensor,
    ) -> torch.Tensor:
        """Predict normalised actions for every step of a batch of windows.

        Args:
            returns_to_go: (B, K, 1) normalised returns-to-go.
            observations: (B, K, obs_dim) normalised observations.
            actions: (B, K, act_dim) normalised actions (the last may be a placeholder).
            timesteps: (B, K) absolute timesteps (int64).
            mask: (B, K) bool, True for real steps; padding comes first.

        Returns:
            (B, K, act_dim) normalised action predictions.
        """
        return self.predict_action(self.encode(self.embed(returns_to_go, observations, actions, timesteps), mask))

    def embed(self, returns_to_go: torch.Tensor, observations: torch.Tensor, actions: torch.Tensor,
              timesteps: torch.Tensor) -> torch.Tensor:
        """(B, K, 3, H) tokens R_t, o_t, a_t of a batch of windows (normalised inputs, as in :meth:`forward`)."""
        return torch.cat((self.embed_steps(returns_to_go, observations, timesteps),
                          self.embed_actions(actions, timesteps).unsqueeze(-2)), dim=-2)

    @property
    def gpt2(self) -> GPT2Model:
        """The plain GPT-2 module inside the backbone (beneath any peft wrapper)."""
        backbone = self.backbone
        return backbone.get_base_model() if hasattr(backbone, "get_base_model") else backbone

    def head_state_dict(self) -> dict[str, torch.Tensor]:
        """Weights of everything except the backbone (embeddings, head, layer norm)."""
        return {k: v for k, v in self.state_dict().items() if not k.startswith("backbone.")}
