"""Policy families by name: how each is built from the resolved hyper-parameters.

Every family shares ``ObservationEncoder`` and exposes ``compute_loss(batch, generator) ->
{"loss", ...}`` for training and ``predict(batch, generator=None) -> (B, H, Da)`` normalised
chunks. ``act``: ACT (CVAE transformer); ``dp``: Diffusion Policy and ``fm``: Flow Matching,
both on the same DiT (``generative.py``), differing only in objective and sampler.
"""

from __future__ import annotations

from torch import nn

from mavp.data.features import STATE_DIM
from mavp.policy.act import ACT
from mavp.policy.diffusion import DiffusionPolicy
from mavp.policy.encoder import ObservationEncoder
from mavp.policy.flow import FlowMatchingPolicy
from mavp.policy.presets import build
from mavp.policy.variants import ACTION_DIM, VariantSpec

POSE_INPUT_DIM = 4  # (x, y, cos yaw, sin yaw)
FAMILIES = ("act", "dp", "fm")
_DIT_FAMILIES = {"dp": DiffusionPolicy, "fm": FlowMatchingPolicy}


def action_dim(spec: VariantSpec) -> int:
    """Encoded (network-side) action width: the yaw of a pose target becomes (cos, sin)."""
    return ACTION_DIM + len(spec.action_angle_dims)


def chunk_size(policy: str, hyper: dict) -> int:
    return int(hyper[policy]["chunk_size"])


def obs_steps(policy: str, hyper: dict) -> int:
    """Observation steps a sample holds (t - To + 1 .. t); ACT reads one."""
    return int(hyper[policy].get("n_obs_steps", 1))


def action_steps(policy: str, hyper: dict) -> int:
    """Chunk steps the family is meant to execute per query (DP / FM: n_action_steps)."""
    return int(hyper[policy].get("n_action_steps", hyper[policy]["chunk_size"]))


def uses_ema(policy: str, hyper: dict) -> bool:
    return bool(hyper[policy].get("use_ema", False))


def build_policy(policy: str, hyper: dict, spec: VariantSpec,
                 feature_shape: tuple[int, int, int] | None = None) -> nn.Module:
    """``feature_shape`` (C, h, w): a frozen encoder's features (``encoder.frozen`` set)."""
    if policy not in FAMILIES:
        raise ValueError(f"unknown policy family {policy!r}; choose one of {FAMILIES}")
    cfg = build(policy, hyper[policy])
    encoder = ObservationEncoder(build("encoder", hyper["encoder"]), cfg.d_model, STATE_DIM,
                                 POSE_INPUT_DIM if spec.has_pose_input else 0, feature_shape)
    if policy == "act":
        return ACT(cfg, encoder, STATE_DIM, action_dim(spec))
    base_dims = 3 + len(spec.action_angle_dims)  # (vx, vy, wz) or (x, y, cos, sin)
    return _DIT_FAMILIES[policy](cfg, encoder, action_dim(spec), base_dims)
