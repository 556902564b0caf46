"""Flow Matching (Lipman et al., 2023) on the linear (rectified-flow) path, with the same DiT.

Time runs from noise to data: x_0 ~ N(0, I), x_1 the normalised chunk, t ~ U(0, 1),
    x_t = (1 - t) x_0 + t x_1,   target velocity u = x_1 - x_0.
``prediction_type="velocity"``: the DiT outputs v and loss = || v - u ||^2 (Lipman et al.).
``"sample"``: the DiT outputs x1_hat, loss = || x1_hat - x_1 ||^2, and the velocity is
v = (x1_hat - x_t) / (1 - t) — the same path and ODE, the velocity loss weighted by (1 - t)^2
(x-prediction, cf. Li & He 2025). Measured on a tiny overfitting task (250 steps): the velocity
loss fell 5.6x, the sample loss 32x; velocity regression must undo the 1 / (1 - t) near the
data end, where x_0 is barely visible in x_t.
Inference integrates dx/dt = v from t = 0 to 1 in ``num_inference_steps`` equal steps, with
Euler or the explicit midpoint rule (two network calls per step); no step evaluates t = 1.
The only randomness at inference is x_0, drawn from the generator passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mavp.policy.generative import DiTPolicy, GenerativeConfig


@dataclass(frozen=True)
class FlowMatchingConfig(GenerativeConfig):
    integrator: str = "euler"        # | "midpoint"
    prediction_type: str = "velocity"  # | "sample"

    def __post_init__(self):
        super().__post_init__()
        if self.prediction_type not in ("velocity", "sample"):
            raise ValueError(f"prediction_type must be 'velocity' or 'sample', got "
                             f"{self.prediction_type!r}")
        if self.integrator not in ("euler", "midpoint"):
            raise ValueError(f"integrator must be 'euler' or 'midpoint', got "
                             f"{self.integrator!r}")


class FlowMatchingPolicy(DiTPolicy):
    """Linear-path flow matching objective, Euler / midpoint ODE sampler."""

    cfg: FlowMatchingConfig

    def compute_loss(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """-> {"loss", "mse"}; ``generator`` draws the times and the noise."""
        x1 = batch["action"]
        b = x1.shape[0]
        t = torch.rand((b,), generator=generator)
        x0 = torch.randn(x1.shape, generator=generator, dtype=torch.float32)
        t, x0 = t.to(x1.device), x0.to(x1.device)
        xt = (1 - t)[:, None, None] * x0 + t[:, None, None] * x1
        memory, summary = self.observation_memory(batch)
        pred = self.dit(xt, t, memory, summary)
        target = x1 - x0 if self.cfg.prediction_type == "velocity" else x1
        mse = self.regression_loss(pred, target, batch.get("action_pad"))
        return {"loss": mse, "mse": mse}

    @torch.no_grad()
    def predict(self, batch: dict, generator: torch.Generator | None = None,
                n_steps: int | None = None) -> torch.Tensor:
        """Normalised chunk (B, H, Da) after ``n_steps`` ODE steps (default: the config's)."""
        n = self.cfg.num_inference_steps if n_steps is None else int(n_steps)
        if n < 1:
            raise ValueError(f"n_steps must be >= 1, got {n}")
        memory, summary = self.observation_memory(batch)
        x = self.initial_noise(batch, generator).to(memory.dtype)
        b, dt = x.shape[0], 1.0 / n

        def velocity(x, t: float):
            out = self.dit(x, torch.full((b,), t, device=x.device), memory, summary).float()
            return out if self.cfg.prediction_type == "velocity" else (out - x) / (1.0 - t)

        for i in range(n):
            t = i * dt
            if self.cfg.integrator == "euler":
                x = x + dt * velocity(x, t)
            else:
                x = x + dt * velocity(x + 0.5 * dt * velocity(x, t), t + 0.5 * dt)
        return x
