"""ACT: Action Chunking with Transformers (Zhao et al., 2023), a CVAE over action chunks.

Training::

    CVAE encoder  [CLS, state, a_1 .. a_H]  --transformer-->  CLS -> (mu, log sigma^2) -> z
    policy        [z, state, pose?, image tokens] --transformer encoder--> memory
                  H learned queries --transformer decoder (memory)--> chunk (B, H, Da)
    loss = L1(chunk, actions) + kl_weight * KL(q(z | state, actions) || N(0, I))

Inference uses z = 0 (the prior mean). Every tensor here is normalised (``Normalizer``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mavp.policy.dropout import fast_dropout
from mavp.policy.encoder import ObservationEncoder, visual_input


@dataclass(frozen=True)
class ACTConfig:
    chunk_size: int = 30
    d_model: int = 128
    n_heads: int = 4
    ff_dim: int = 512
    n_encoder_layers: int = 2
    n_decoder_layers: int = 2
    n_vae_layers: int = 2
    latent_dim: int = 32
    dropout: float = 0.1
    kl_weight: float = 10.0
    # Weight of the base dims (the first ``base_dims`` encoded action dims) in the L1 loss.
    # Pose targets must be centimetre-precise where velocities need not be; a small CPU model
    # trained briefly spends its capacity where the loss is.
    base_loss_weight: float = 1.0
    base_dims: int = 4

    def __post_init__(self):
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model={self.d_model} must be divisible by "
                             f"n_heads={self.n_heads}")
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {self.chunk_size}")


def _encoder(cfg: ACTConfig, n_layers: int) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(cfg.d_model, cfg.n_heads, cfg.ff_dim, cfg.dropout,
                                       batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, n_layers, norm=nn.LayerNorm(cfg.d_model),
                                 enable_nested_tensor=False)


class ACT(nn.Module):
    """batch: ``images`` (B, N_cam, 3, H, W) float [0, 1] (or, with a frozen encoder,
    ``features`` (B, N_cam, C, h, w)), ``state`` (B, S), ``pose`` (B, P) when the variant has
    a pose input, ``action`` (B, H, Da) and ``action_pad`` (B, H) bool
    for training."""

    def __init__(self, cfg: ACTConfig, encoder: ObservationEncoder, state_dim: int,
                 action_dim: int):
        super().__init__()
        self.cfg, self.encoder, self.action_dim = cfg, encoder, action_dim
        d = cfg.d_model
        # CVAE posterior q(z | state, action chunk)
        self.vae_cls = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.vae_state = nn.Linear(state_dim, d)
        self.vae_action = nn.Linear(action_dim, d)
        self.vae_pos = nn.Parameter(torch.randn(1, cfg.chunk_size + 2, d) * 0.02)
        self.vae_encoder = _encoder(cfg, cfg.n_vae_layers)
        self.vae_head = nn.Linear(d, 2 * cfg.latent_dim)
        # policy
        self.latent_proj = nn.Linear(cfg.latent_dim, d)
        self.latent_pos = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.obs_encoder = _encoder(cfg, cfg.n_encoder_layers)
        self.queries = nn.Parameter(torch.randn(1, cfg.chunk_size, d) * 0.02)
        layer = nn.TransformerDecoderLayer(d, cfg.n_heads, cfg.ff_dim, cfg.dropout,
                                           batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.n_decoder_layers,
                                             norm=nn.LayerNorm(d))
        self.action_head = nn.Linear(d, action_dim)
        fast_dropout(self)  # the transformer layers' nn.Dropout: the same masks' law, cheaper on the CPU

    def posterior(self, state: torch.Tensor, action: torch.Tensor):
        """-> mu, logvar (B, latent_dim) of q(z | state, action chunk)."""
        b = state.shape[0]
        x = torch.cat([self.vae_cls.expand(b, -1, -1), self.vae_state(state)[:, None],
                       self.vae_action(action)], dim=1) + self.vae_pos
        mu, logvar = self.vae_head(self.vae_encoder(x)[:, 0]).chunk(2, dim=-1)
        return mu, logvar

    def decode_chunk(self, batch: dict, z: torch.Tensor) -> torch.Tensor:
        """z (B, latent_dim) -> normalised chunk (B, H, Da)."""
        obs = self.encoder(visual_input(batch), batch["state"], batch.get("pose"))
        z_tok = self.latent_proj(z)[:, None] + self.latent_pos
        memory = self.obs_encoder(torch.cat([z_tok, obs], dim=1))
        q = self.queries.expand(z.shape[0], -1, -1)
        return self.action_head(self.decoder(q, memory))

    def compute_loss(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """-> {"loss", "l1", "kl"} scalars; ``generator`` draws the reparameterisation noise."""
        action = batch["action"]
        mu, logvar = self.posterior(batch["state"], action)
        # drawn on the CPU so that one CPU generator serves every device
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype).to(mu.device)
        z = mu + torch.exp(0.5 * logvar) * eps
        pred = self.decode_chunk(batch, z)
        err = (pred.float() - action).abs()
        if self.cfg.base_loss_weight != 1.0:
            w = torch.ones(err.shape[-1], dtype=err.dtype, device=err.device)
            w[: self.cfg.base_dims] = self.cfg.base_loss_weight
            err = err * (w * err.shape[-1] / w.sum())
        pad = batch.get("action_pad")
        if pad is not None:
            keep = (~pad).unsqueeze(-1).to(err.dtype)
            l1 = (err * keep).sum() / (keep.sum() * err.shape[-1]).clamp_min(1.0)
        else:
            l1 = err.mean()
        mu, logvar = mu.float(), logvar.float()
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
        return {"loss": l1 + self.cfg.kl_weight * kl, "l1": l1, "kl": kl}

    @torch.no_grad()
    def predict(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Normalised chunk (B, H, Da) with z = 0 (the prior mean); deterministic, so
        ``generator`` (the families' common signature) is unused."""
        b = batch["state"].shape[0]
        z = torch.zeros(b, self.cfg.latent_dim, device=batch["state"].device,
                        dtype=batch["state"].dtype)
        return self.decode_chunk(batch, z)
