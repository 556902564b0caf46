"""Diffusion Policy (Chi et al., 2023) with a DiT denoiser: DDPM training, DDIM sampling.

Training (Ho et al., 2020): k ~ U{0 .. K-1}, eps ~ N(0, I),
    x_k = sqrt(abar_k) x_0 + sqrt(1 - abar_k) eps,   loss = || f(x_k, k, obs) - y ||^2
with y = eps (``prediction_type="epsilon"``) or y = x_0 (``"sample"``), x_0 the normalised
chunk. Inference (Song et al., 2021, DDIM with eta = 0): from x ~ N(0, I) at k = K - 1, take
``num_inference_steps`` evenly spaced steps down to 0,
    x0_hat = clip((x - sqrt(1 - abar_k) eps_hat) / sqrt(abar_k)),
    x <- sqrt(abar_k') x0_hat + sqrt(1 - abar_k') eps_hat   (abar_k' = 1 after the last step)
The only randomness at inference is the initial noise, drawn from the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from mavp.policy.generative import DiTPolicy, GenerativeConfig


@dataclass(frozen=True)
class DiffusionConfig(GenerativeConfig):
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"  # | "linear" (1e-4 .. 2e-2)
    prediction_type: str = "epsilon"          # | "sample"
    clip_sample: float = 5.0                  # |x0_hat| bound in normalised units; 0 disables

    def __post_init__(self):
        super().__post_init__()
        if self.beta_schedule not in ("squaredcos_cap_v2", "linear"):
            raise ValueError(f"beta_schedule must be 'squaredcos_cap_v2' or 'linear', got "
                             f"{self.beta_schedule!r}")
        if self.prediction_type not in ("epsilon", "sample"):
            raise ValueError(f"prediction_type must be 'epsilon' or 'sample', got "
                             f"{self.prediction_type!r}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise ValueError(f"num_inference_steps={self.num_inference_steps} exceeds "
                             f"num_train_timesteps={self.num_train_timesteps}")


def alphas_cumprod(cfg: DiffusionConfig) -> torch.Tensor:
    """(K,) float64 abar_k = prod_{j <= k} (1 - beta_j)."""
    k = cfg.num_train_timesteps
    if cfg.beta_schedule == "linear":
        betas = torch.linspace(1e-4, 2e-2, k, dtype=torch.float64)
    else:  # Nichol & Dhariwal (2021), s = 0.008, betas capped at 0.999
        def abar(u):
            return math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2
        betas = torch.tensor([min(1 - abar((i + 1) / k) / abar(i / k), 0.999)
                              for i in range(k)], dtype=torch.float64)
    return torch.cumprod(1.0 - betas, dim=0)


class DiffusionPolicy(DiTPolicy):
    """DDPM objective, DDIM sampler; batch layout in ``generative``'s docstring."""

    cfg: DiffusionConfig

    def __init__(self, cfg: DiffusionConfig, encoder, action_dim: int, base_dims: int):
        super().__init__(cfg, encoder, action_dim, base_dims)
        self.register_buffer("abar", alphas_cumprod(cfg).float(), persistent=False)

    def _level(self, k: torch.Tensor) -> torch.Tensor:
        """Integer timesteps (B,) -> the DiT's noise level in [0, 1)."""
        return k.float() / self.cfg.num_train_timesteps

    def compute_loss(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """-> {"loss", "mse"}; ``generator`` draws the timesteps and the noise."""
        x0 = batch["action"]
        b = x0.shape[0]
        k = torch.randint(0, self.cfg.num_train_timesteps, (b,), generator=generator)
        eps = torch.randn(x0.shape, generator=generator, dtype=torch.float32)
        k, eps = k.to(x0.device), eps.to(x0.device)
        abar = self.abar[k][:, None, None]
        xk = abar.sqrt() * x0 + (1 - abar).sqrt() * eps
        memory, summary = self.observation_memory(batch)
        pred = self.dit(xk, self._level(k), memory, summary)
        target = eps if self.cfg.prediction_type == "epsilon" else x0
        mse = self.regression_loss(pred, target, batch.get("action_pad"))
        return {"loss": mse, "mse": mse}

    def timesteps(self, n_steps: int | None = None) -> list[int]:
        """The DDIM schedule: ``n_steps`` integer timesteps from K - 1 down to 0."""
        n = self.cfg.num_inference_steps if n_steps is None else int(n_steps)
        if not 1 <= n <= self.cfg.num_train_timesteps:
            raise ValueError(f"n_steps must be in [1, {self.cfg.num_train_timesteps}], got {n}")
        k = self.cfg.num_train_timesteps - 1
        return sorted({round(k - i * k / max(n - 1, 1)) for i in range(n)}, reverse=True)

    @torch.no_grad()
    def predict(self, batch: dict, generator: torch.Generator | None = None,
                n_steps: int | None = None) -> torch.Tensor:
        """Normalised chunk (B, H, Da) after ``n_steps`` DDIM steps (default: the config's)."""
        memory, summary = self.observation_memory(batch)
        x = self.initial_noise(batch, generator).to(memory.dtype)
        schedule = self.timesteps(n_steps)
        clip = self.cfg.clip_sample
        for i, k in enumerate(schedule):
            abar = self.abar[k]
            abar_next = self.abar[schedule[i + 1]] if i + 1 < len(schedule) else abar.new_ones(())
            level = torch.full((x.shape[0],), k / self.cfg.num_train_timesteps, device=x.device)
            out = self.dit(x, level, memory, summary).float()
            if self.cfg.prediction_type == "epsilon":
                x0 = (x - (1 - abar).sqrt() * out) / abar.sqrt()
            else:
                x0 = out
            if clip > 0:
                x0 = x0.clamp(-clip, clip)
            eps = (x - abar.sqrt() * x0) / (1 - abar).sqrt()
            x = abar_next.sqrt() * x0 + (1 - abar_next).sqrt() * eps
        return x
