"""What Diffusion Policy and Flow Matching share: config fields, observation conditioning over
several observation steps, the DiT, and the (masked, weighted) regression loss.

The families (``diffusion.DiffusionPolicy``, ``flow.FlowMatchingPolicy``) add only their
objective (``compute_loss``) and sampler (``predict``). Batches, all normalised::

    images (B, N_cam, 3, H, W) float [0, 1]      with n_obs_steps == 1, or
           (B, To, N_cam, 3, H, W)              with To = n_obs_steps (oldest first);
           with a frozen encoder ``features`` (B, [To,] N_cam, C, h, w) in their place
    state  (B, S) or (B, To, S);  pose (B, P) or (B, To, P) for pose-input variants
    action (B, H, Da), action_pad (B, H) bool (optional; True = past the episode end)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from mavp.policy.dit import DiT
from mavp.policy.encoder import ObservationEncoder, visual_input


@dataclass(frozen=True)
class GenerativeConfig:
    chunk_size: int = 32          # prediction horizon H (chunk steps)
    n_action_steps: int = 24      # steps of each chunk the runtime should execute
    n_obs_steps: int = 2          # observation steps t - To + 1 .. t the policy sees
    d_model: int = 128
    n_heads: int = 4
    n_layers: int = 4
    ff_dim: int = 512
    dropout: float = 0.0
    num_inference_steps: int = 10  # denoising / ODE steps per chunk at inference
    use_ema: bool = True          # keep an EMA of the weights, used at inference
    ema_power: float = 0.75       # EMA decay at update k: min(max, 1 - (1 + k) ** -power)
    ema_max_decay: float = 0.9999
    # Weight of the base dims in the loss (cf. ACTConfig.base_loss_weight).
    base_loss_weight: float = 1.0

    def __post_init__(self):
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model={self.d_model} must be divisible by "
                             f"n_heads={self.n_heads}")
        for name in ("chunk_size", "n_obs_steps", "n_layers", "num_inference_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(f"n_action_steps must be in [1, chunk_size={self.chunk_size}], "
                             f"got {self.n_action_steps}")
        if not 0.0 <= self.ema_max_decay < 1.0 or self.ema_power <= 0:
            raise ValueError("ema_max_decay must be in [0, 1) and ema_power > 0")


class DiTPolicy(nn.Module):
    """Observation encoder + DiT; subclasses define ``compute_loss`` and ``predict``."""

    def __init__(self, cfg: GenerativeConfig, encoder: ObservationEncoder, action_dim: int,
                 base_dims: int):
        super().__init__()
        self.cfg, self.encoder, self.action_dim, self.base_dims = (cfg, encoder, action_dim,
                                                                   base_dims)
        self.obs_step_pos = nn.Parameter(torch.randn(1, cfg.n_obs_steps, 1, cfg.d_model) * 0.02)
        self.dit = DiT(action_dim, cfg.chunk_size, cfg.d_model, cfg.n_heads, cfg.n_layers,
                       cfg.ff_dim, cfg.dropout)

    def observation_memory(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (memory (B, To * N_tok, d), observation summary (B, d)) for the DiT."""
        images, state, pose = visual_input(batch), batch["state"], batch.get("pose")
        to = self.cfg.n_obs_steps
        if images.ndim == 5:          # one observation step, the ACT layout
            images, state = images[:, None], state[:, None]
            pose = pose[:, None] if pose is not None else None
        if images.ndim != 6 or images.shape[1] != to or state.shape[1] != to:
            raise ValueError(f"this policy reads n_obs_steps={to} observation steps: images "
                             f"(B, {to}, N_cam, 3, H, W) or features (B, {to}, N_cam, C, h, "
                             f"w), state (B, {to}, S); got images "
                             f"{tuple(images.shape)}, state {tuple(state.shape)}")
        b = images.shape[0]
        tokens = self.encoder(images.flatten(0, 1), state.flatten(0, 1),
                              pose.flatten(0, 1) if pose is not None else None)
        tokens = tokens.unflatten(0, (b, to)) + self.obs_step_pos
        return self.dit.condition(tokens.flatten(1, 2))

    def regression_loss(self, pred: torch.Tensor, target: torch.Tensor,
                        pad: torch.Tensor | None) -> torch.Tensor:
        """Mean squared error over (B, H, Da), base dims weighted, padded steps dropped."""
        err = (pred.float() - target.float()).pow(2)
        if self.cfg.base_loss_weight != 1.0:
            w = torch.ones(err.shape[-1], dtype=err.dtype, device=err.device)
            w[: self.base_dims] = self.cfg.base_loss_weight
            err = err * (w * err.shape[-1] / w.sum())
        if pad is None:
            return err.mean()
        keep = (~pad).unsqueeze(-1).to(err.dtype)
        return (err * keep).sum() / (keep.sum() * err.shape[-1]).clamp_min(1.0)

    def initial_noise(self, batch: dict, generator: torch.Generator | None) -> torch.Tensor:
        """(B, H, Da) standard normal, drawn on the CPU so one generator serves every device."""
        b = batch["state"].shape[0]
        x = torch.randn((b, self.cfg.chunk_size, self.action_dim), generator=generator)
        return x.to(batch["state"].device)
