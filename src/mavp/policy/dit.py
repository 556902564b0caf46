"""DiT denoiser (Peebles & Xie, 2023) over the tokens of an action chunk.

Shared by Diffusion Policy (``diffusion.py``) and Flow Matching (``flow.py``); the two differ
only in what the network is trained to output and how it is integrated at inference.

    x     (B, H, Da)  noisy normalised chunk        -> one token per chunk step
    t     (B,)        noise level in [0, 1]         -> sinusoidal embedding -> MLP
    memory (B, M, d)  observation tokens (``ObservationEncoder``, all observation steps)
    -> (B, H, Da)     the objective's target (epsilon, x0 or a velocity)

Conditioning, and why both kinds: every block is adaLN-Zero modulated (shift, scale and a
zero-initialised gate per sub-layer, from c = emb(t) + MLP(mean(memory))), as in DiT, so the
global condition (noise level, a summary of the scene) steers every layer and each block starts
as the identity. A global vector alone would have to squeeze ~40 image tokens into d numbers,
so each block also cross-attends to the observation tokens (the spatial detail the arm
targets need). Block: x += g1 * SelfAttn(mod(LN x)); x += g2 * CrossAttn(mod(LN x), memory);
x += g3 * MLP(mod(LN x)). The output layer is zero-initialised too, so an untrained DiT
predicts 0.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as nnf
from torch import nn

from mavp.policy.dropout import FastDropout


def timestep_embedding(t: torch.Tensor, dim: int, scale: float = 1000.0) -> torch.Tensor:
    """t (B,) in [0, 1] -> (B, dim) sinusoidal features of ``scale * t`` (periods 1 .. 10^4)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device,
                                                         dtype=torch.float32) / half)
    args = scale * t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    return nnf.pad(emb, (0, dim % 2))


class _Attention(nn.Module):
    """Multi-head attention of queries x (B, N, d) over context (B, M, d) (itself if None).

    Training on a CPU takes the explicit softmax(QK^T / sqrt(dh)) V (the softmax in float32),
    whose backward is plain matrix products: the backward of PyTorch's CPU flash-attention
    kernel, which ``scaled_dot_product_attention`` picks there, is many times slower than its
    forward at these sizes under bf16 autocast (docs/results/policy_recipe.md, "DP and FM
    train 1.6-2.2x faster on a CPU"). Inference and other devices keep
    ``scaled_dot_product_attention``."""

    def __init__(self, d: int, n_heads: int, dropout: float):
        super().__init__()
        self.n_heads, self.dropout = n_heads, dropout
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        ctx = x if context is None else context
        b, n, d = x.shape
        q = self.q(x).view(b, n, self.n_heads, -1).transpose(1, 2)
        k, v = self.kv(ctx).view(b, ctx.shape[1], 2, self.n_heads, -1).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        if x.device.type == "cpu" and torch.is_grad_enabled():
            w = torch.softmax((q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5, -1, dtype=torch.float32)
            y = nnf.dropout(w, p, self.training).to(v.dtype) @ v
        else:
            y = nnf.scaled_dot_product_attention(q, k, v, dropout_p=p)
        return self.out(y.transpose(1, 2).reshape(b, n, d))


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    def __init__(self, d: int, n_heads: int, ff_dim: int, dropout: float):
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
                                   for _ in range(3))
        self.self_attn = _Attention(d, n_heads, dropout)
        self.cross_attn = _Attention(d, n_heads, dropout)
        self.mlp = nn.Sequential(nn.Linear(d, ff_dim), nn.GELU(approximate="tanh"),
                                 FastDropout(dropout), nn.Linear(ff_dim, d))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 9 * d))
        nn.init.zeros_(self.ada[1].weight)   # adaLN-Zero: every gate starts at 0
        nn.init.zeros_(self.ada[1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        m = self.ada(c).chunk(9, dim=-1)
        x = x + m[2][:, None] * self.self_attn(_modulate(self.norms[0](x), m[0], m[1]))
        x = x + m[5][:, None] * self.cross_attn(_modulate(self.norms[1](x), m[3], m[4]), memory)
        return x + m[8][:, None] * self.mlp(_modulate(self.norms[2](x), m[6], m[7]))


class DiT(nn.Module):
    """x (B, H, Da), t (B,) in [0, 1], memory (B, M, d) -> (B, H, Da); see the module docstring."""

    def __init__(self, action_dim: int, horizon: int, d_model: int, n_heads: int,
                 n_layers: int, ff_dim: int, dropout: float = 0.0):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model={d_model} must be divisible by n_heads={n_heads}")
        self.horizon, self.action_dim, self.d_model = horizon, action_dim, d_model
        self.action_in = nn.Linear(action_dim, d_model)
        self.pos = nn.Parameter(torch.randn(1, horizon, d_model) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d_model, d_model), nn.SiLU(),
                                      nn.Linear(d_model, d_model))
        self.obs_mlp = nn.Sequential(nn.Linear(d_model, d_model), nn.SiLU(),
                                     nn.Linear(d_model, d_model))
        self.memory_norm = nn.LayerNorm(d_model)
        self.blocks = nn.ModuleList(DiTBlock(d_model, n_heads, ff_dim, dropout)
                                    for _ in range(n_layers))
        self.final_norm = nn.LayerNorm(d_model, elementwise_affine=False, eps=1e-6)
        self.final_ada = nn.Sequential(nn.SiLU(), nn.Linear(d_model, 2 * d_model))
        self.head = nn.Linear(d_model, action_dim)
        for layer in (self.final_ada[1], self.head):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def condition(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """memory (B, M, d) -> (normalised memory (B, M, d), observation summary (B, d)).

        Depends on the observation only: samplers compute it once per chunk."""
        memory = self.memory_norm(memory)
        return memory, self.obs_mlp(memory.mean(dim=1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, memory: torch.Tensor,
                obs_summary: torch.Tensor) -> torch.Tensor:
        """x (B, H, Da), t (B,), (memory, obs_summary) from ``condition``."""
        if x.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(f"DiT expects chunks (B, {self.horizon}, {self.action_dim}), got "
                             f"{tuple(x.shape)}")
        c = self.time_mlp(timestep_embedding(t, self.d_model).to(x.dtype)) + obs_summary
        h = self.action_in(x) + self.pos
        for block in self.blocks:
            h = block(h, c, memory)
        shift, scale = self.final_ada(c).chunk(2, dim=-1)
        return self.head(_modulate(self.final_norm(h), shift, scale))
