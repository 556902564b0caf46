"""Dropout whose mask costs less on the CPU.

``torch.bernoulli_`` draws one Mersenne-Twister number per element on the CPU: in the ``cpu``
ACT preset's training step it took 14% of the time (torch.profiler, one thread, AMD EPYC).
``FastDropout`` draws 64 random bits and cuts them into four 16-bit numbers, one per element,
so the keep probability is ``1 - p`` to within 2**-17; elsewhere (a GPU) it is ``F.dropout``.
``fast_dropout(module)`` swaps every ``nn.Dropout`` inside ``module`` for one; the swap
changes no parameter or state-dict key.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

_LEVELS = 1 << 16


class FastDropout(nn.Module):
    def __init__(self, p: float = 0.5):
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"dropout probability must be in [0, 1), got {p}")
        self.p = float(p)
        # int16 draws at or above this are kept: P(keep) = 1 - round(p * 2**16) / 2**16
        self.threshold = round(self.p * _LEVELS) - _LEVELS // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        if x.device.type != "cpu":
            return F.dropout(x, self.p, True)
        n = x.numel()
        bits = torch.randint(-(1 << 63), (1 << 63) - 1, ((n + 3) // 4,), dtype=torch.int64)
        keep = bits.view(torch.int16)[:n].view(x.shape) >= self.threshold
        return x * keep.to(x.dtype).mul_(1.0 / (1.0 - self.p))

    def extra_repr(self) -> str:
        return f"p={self.p}"


def fast_dropout(module: nn.Module) -> nn.Module:
    """Replace every ``nn.Dropout`` in ``module`` (in place) by a ``FastDropout``; returns it."""
    for name, child in list(module.named_children()):
        if type(child) is nn.Dropout:
            setattr(module, name, FastDropout(child.p))
        else:
            fast_dropout(child)
    return module


__all__ = ["FastDropout", "fast_dropout"]
