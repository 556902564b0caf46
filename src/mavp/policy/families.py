"""Policy families by name: how each is built from the resolved hyper-parameters.

Every family shares ``ObservationEncoder`` and exposes ``compute_loss(batch, generator) ->
{"loss", ...}`` for training and ``predict(batch) -> (B, H, Da)`` normalised chunks.
"""

from __future__ import annotations

from torch import nn

from mavp.data.features import STATE_DIM
from mavp.policy.act import ACT
from mavp.policy.encoder import ObservationEncoder
from mavp.policy.presets import build
from mavp.policy.variants import ACTION_DIM, VariantSpec

POSE_INPUT_DIM = 4  # (x, y, cos yaw, sin yaw)
FAMILIES = ("act",)


def action_dim(spec: VariantSpec) -> int:
    """Encoded (network-side) action width: the yaw of a pose target becomes (cos, sin)."""
    return ACTION_DIM + len(spec.action_angle_dims)


def chunk_size(policy: str, hyper: dict) -> int:
    return int(hyper[policy]["chunk_size"])


def build_policy(policy: str, hyper: dict, spec: VariantSpec) -> nn.Module:
    if policy not in FAMILIES:
        raise ValueError(f"unknown policy family {policy!r}; choose one of {FAMILIES}")
    cfg = build(policy, hyper[policy])
    encoder = ObservationEncoder(build("encoder", hyper["encoder"]), cfg.d_model, STATE_DIM,
                                 POSE_INPUT_DIM if spec.has_pose_input else 0)
    return ACT(cfg, encoder, STATE_DIM, action_dim(spec))
