"""Exponential moving average of a model's weights (used by DP / FM at inference).

After optimiser update k (1-based), every floating-point parameter and buffer follows
    ema <- decay_k * ema + (1 - decay_k) * live,   decay_k = min(max_decay, 1 - k ** -power)
so early updates follow the live model closely (decay_1 = 0) and the averaging window grows
with training (power 0.75: ~400 updates wide at k = 3000), as in Diffusion Policy's EMA.
The average lives in a full copy of the model (``module``), so it predicts like the model;
its ``state_dict`` is what the checkpoint stores (``ema.safetensors``).
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    def __init__(self, model: nn.Module, power: float = 0.75, max_decay: float = 0.9999):
        self.module = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay = float(power), float(max_decay)

    def decay(self, update: int) -> float:
        """Decay applied at the ``update``-th call of ``update`` (1-based)."""
        return min(self.max_decay, 1.0 - float(update) ** -self.power)

    @torch.no_grad()
    def update(self, model: nn.Module, update: int) -> None:
        """Blend the live ``model`` in; ``update`` is the optimiser step just taken (1-based)."""
        w = 1.0 - self.decay(update)
        live = dict(model.named_parameters())
        live.update(model.named_buffers())
        for name, avg in [*self.module.named_parameters(), *self.module.named_buffers()]:
            src = live[name]
            if avg.dtype.is_floating_point:
                avg.lerp_(src.detach(), w)
            else:
                avg.copy_(src)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.module.state_dict()

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.module.load_state_dict(state, strict=True)
