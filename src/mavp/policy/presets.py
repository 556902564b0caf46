"""Hyper-parameter presets and how overrides resolve against them.

A preset has one section per component: ``encoder`` (EncoderConfig), one per policy family
(``act`` -> ACTConfig; DP / FM add theirs) and ``train`` (TrainConfig). Overrides name a
field as ``"section.field"`` or, where unambiguous, just ``"field"``; ``variant.pose_input``,
``variant.pose_noise`` and ``variant.relative_targets`` change the variant. The resolved dict
is what ``config.json`` stores.

``paper``: the paper's training setup (Sec. IV): ACT with batch 32, lr 3e-5, chunk 30, 30k
steps, mixed precision; d = 512 and 4 encoder / 7 decoder layers as in ACT.

``cpu``: sized to train on ~20 demos x ~300 frames in about ten minutes on two CPU cores:
d = 128, 2 + 2 layers (+ 2 CVAE encoder layers), 3 cameras at 64 x 48, 1.65 M parameters,
chunk 30 as in the paper; lr 3e-4, the rate at which lidded_box_packing is learnt in this budget
and at which DP and FM learn disassemble_and_deliver (docs/results/policy_recipe.md). bf16
autocast where the CPU computes it (``autocast: auto``, ``resolve_autocast``): it validated as
well as fp32 and trains faster there, while a CPU that only emulates bf16 trains far slower
than in fp32. ``dropout.FastDropout`` draws its masks four
to a 64-bit number: torch's one draw per element was a visible part of the fp32 step.

DP / FM (``dp``, ``fm``: the same DiT, see ``generative.GenerativeConfig``):
``paper``: the paper's DP / FM setup (Sec. IV): batch 64, lr 2e-5, 2 observation steps,
prediction horizon 32 with 24 executed steps; the DiT width and depth are not in the paper
(d = 512, 6 blocks here). ``cpu``: horizon 32 / 24 executed as in the paper, but ONE
observation step: a second step doubles the image-encoder cost of every training sample and
every chunk, and the eval loop queries the policy only every ``replan_every`` frames, so a
second observation would come from the previous query, not the previous frame
(``LoadedPolicy.observe`` keeps the history right where the caller feeds it every
frame). d = 128, 4 blocks, 10 sampling steps, bf16 autocast as ACT's. ``paper`` keeps the
published objectives (epsilon for DP, velocity for FM); ``cpu`` has both predict the clean chunk
("sample"), which learns far faster in a short CPU budget: the target is easy at every noise
level, while DDIM's first step from an epsilon prediction divides by sqrt(abar) ~ 0.

The measurements behind these choices (step times and throughput per host, the validation
losses that chose the learning rate, bf16 and the prediction target) are in docs/results/results.md,
"How the policy presets were sized"; benchmarks/bench_policy.py measures the step times again.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

from mavp.policy.act import ACTConfig
from mavp.policy.diffusion import DiffusionConfig
from mavp.policy.encoder import EncoderConfig
from mavp.policy.flow import FlowMatchingConfig


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 3000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    schedule: str = "cosine"            # "cosine" (to min_lr_ratio * lr) | "constant"
    min_lr_ratio: float = 0.1
    grad_clip: float = 10.0             # max global grad norm; 0 disables
    autocast: str = "none"              # "none" | "bf16" | "auto" (bf16 where the hardware has it)
    device: str = "cpu"
    num_threads: int = 0                # torch threads while training; 0 keeps torch's
    image_shift_px: int = 2             # random-shift augmentation; 0 disables
    val_fraction: float = 0.1           # of episodes; at least 1 when >= 5 episodes
    val_max_samples: int = 256
    eval_every: int = 250
    log_every: int = 25
    checkpoint_every: int = 500
    keep_checkpoints: int = 2
    include_failed: bool = False
    mask_padded_steps: bool = False     # drop chunk steps past the episode end from the loss
    pose_noise_sigma: tuple[float, float, float] | None = None  # (m, m, rad); else dataset's
    arm_state_noise: float = 0.0        # rad, std of noise on the arm joints' state input
    min_std: float = 1e-2
    progress: bool = True
    # With a frozen encoder (encoder.frozen): where features are cached (None: RUN/features),
    # and how many shifted copies of each image (by up to image_shift_px) are cached and
    # drawn from; 0: none, the features of the images as recorded only.
    feature_cache: str | None = None
    feature_shift_views: int = 0

    def __post_init__(self):
        if self.schedule not in ("cosine", "constant"):
            raise ValueError(f"schedule must be 'cosine' or 'constant', got {self.schedule!r}")
        if self.autocast not in AUTOCAST:
            raise ValueError(f"autocast must be one of {AUTOCAST}, got {self.autocast!r}")
        for name in ("steps", "batch_size", "checkpoint_every", "log_every", "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.feature_shift_views < 0 or (self.feature_shift_views
                                            and self.image_shift_px < 1):
            raise ValueError(f"feature_shift_views must be >= 0 and needs image_shift_px >= 1,"
                             f" got {self.feature_shift_views}, {self.image_shift_px}")
        if not self.arm_state_noise >= 0:
            raise ValueError(f"arm_state_noise must be >= 0 rad, got {self.arm_state_noise}")
        if self.pose_noise_sigma is not None and len(self.pose_noise_sigma) != 3:
            raise ValueError("pose_noise_sigma must be (sigma_x_m, sigma_y_m, sigma_yaw_rad)")


AUTOCAST = ("none", "bf16", "auto")


def resolve_autocast(mode: str, device: str) -> str:
    """"bf16" or "none" for ``TrainConfig.autocast`` on ``device`` ("cpu", "cuda", "cuda:1").
    "auto" takes bf16 only where the hardware computes it: a CUDA GPU that supports it, a CPU
    with AVX512-BF16 or AMX. Elsewhere PyTorch emulates bf16 on the CPU, which trains far slower
    than fp32 (docs/platform_notes.md, "Cores and threads")."""
    import torch

    if mode != "auto":
        return mode
    if device.startswith("cuda"):
        return "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "none"
    native = getattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)() or \
        getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)()
    return "bf16" if native else "none"


SECTION_TYPES = {"encoder": EncoderConfig, "act": ACTConfig, "dp": DiffusionConfig,
                 "fm": FlowMatchingConfig, "train": TrainConfig}
VARIANT_FIELDS = ("pose_input", "pose_noise", "relative_targets")

_CPU_DIT = {"chunk_size": 32, "n_action_steps": 24, "n_obs_steps": 1, "d_model": 128,
            "n_heads": 4, "n_layers": 4, "ff_dim": 512, "dropout": 0.0,
            "num_inference_steps": 10, "use_ema": True, "ema_power": 0.75,
            "base_loss_weight": 3.0}
_PAPER_DIT = {"chunk_size": 32, "n_action_steps": 24, "n_obs_steps": 2, "d_model": 512,
              "n_heads": 8, "n_layers": 6, "ff_dim": 2048, "dropout": 0.1,
              "num_inference_steps": 10, "use_ema": True, "ema_power": 0.75}

PRESETS: dict[str, dict[str, dict]] = {
    "cpu": {
        "encoder": {"cameras": ["head_left", "wrist_left", "wrist_right"],
                    "image_size": [64, 48], "channels": [32, 64, 128, 128]},
        "act": {"chunk_size": 30, "d_model": 128, "n_heads": 4, "ff_dim": 512,
                "n_encoder_layers": 2, "n_decoder_layers": 2, "n_vae_layers": 2,
                "latent_dim": 32, "dropout": 0.1, "kl_weight": 10.0, "base_loss_weight": 3.0},
        "dp": {**_CPU_DIT, "num_train_timesteps": 100, "prediction_type": "sample"},
        "fm": {**_CPU_DIT, "integrator": "euler", "prediction_type": "sample"},
        "train": {"steps": 3000, "batch_size": 32, "lr": 3e-4, "warmup_steps": 100,
                  "schedule": "cosine", "autocast": "auto", "device": "cpu",
                  "checkpoint_every": 500, "eval_every": 250},
    },
    "paper": {
        "encoder": {"cameras": ["head_left", "wrist_left", "wrist_right"],
                    "image_size": [128, 96], "channels": [64, 128, 256, 256]},
        "act": {"chunk_size": 30, "d_model": 512, "n_heads": 8, "ff_dim": 3200,
                "n_encoder_layers": 4, "n_decoder_layers": 7, "n_vae_layers": 4,
                "latent_dim": 32, "dropout": 0.1, "kl_weight": 10.0},
        "dp": {**_PAPER_DIT, "num_train_timesteps": 100, "prediction_type": "epsilon"},
        "fm": {**_PAPER_DIT, "integrator": "euler", "prediction_type": "velocity"},
        "train": {"steps": 30000, "batch_size": 32, "lr": 3e-5, "warmup_steps": 500,
                  "schedule": "constant", "autocast": "auto", "device": "cuda",
                  "checkpoint_every": 2000, "eval_every": 1000},
    },
}
# Train fields of one family that differ from its preset's ``train`` section. (cpu DP / FM
# take the preset's bf16 autocast where the CPU has bf16: faster, validation L1 and success as
# in fp32; docs/results/results.md, "DP and FM need twice ACT's steps".)
FAMILY_TRAIN: dict[str, dict[str, dict]] = {
    "paper": {"dp": {"batch_size": 64, "lr": 2e-5}, "fm": {"batch_size": 64, "lr": 2e-5}},
}


def resolve(policy: str, preset: str, steps: int | None = None,
            overrides: dict | None = None) -> dict:
    """-> {"encoder": {...}, policy: {...}, "train": {...}, "variant": {...}} of plain JSON
    values, every field filled in and validated."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    if policy not in PRESETS[preset]:
        raise ValueError(f"unknown policy {policy!r} for preset {preset!r}; choose one of "
                         f"{sorted(k for k in PRESETS[preset] if k not in ('encoder', 'train'))}")
    sections = {"encoder": "encoder", policy: policy, "train": "train"}
    hyper = {name: copy.deepcopy(PRESETS[preset][name]) for name in sections}
    hyper["train"].update(FAMILY_TRAIN.get(preset, {}).get(policy, {}))
    hyper["variant"] = {}
    if steps is not None:
        hyper["train"]["steps"] = int(steps)
    for key, value in (overrides or {}).items():
        section, name = _locate(key, policy)
        hyper[section][name] = value
    for section in sections:
        hyper[section] = _to_json(dataclasses.asdict(build(section, hyper[section])))
    return hyper


def build(section: str, values: dict):
    """The frozen config object of one section from its JSON dict (keys and types checked:
    ``mavp.fields``)."""
    from mavp.fields import check_fields

    cls = SECTION_TYPES[section]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"unknown {section} fields {unknown}; known: {sorted(fields)}")
    check_fields(cls, values, section)
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def _locate(key: str, policy: str) -> tuple[str, str]:
    sections = ("encoder", policy, "train")
    if "." in key:
        section, name = key.split(".", 1)
        if section == "variant" and name in VARIANT_FIELDS:
            return section, name
        if section in sections and name in _field_names(section):
            return section, name
        if section in sections:
            raise ValueError(f"unknown override {key!r}: {section} has no field {name!r}; its fields: "
                             f"{sorted(_field_names(section))}")
        if section == "variant":
            raise ValueError(f"unknown override {key!r}: the variant's fields are {list(VARIANT_FIELDS)}")
        raise ValueError(f"unknown override {key!r}: the sections of a {policy!r} training are "
                         f"{[*sections, 'variant']} (a key without a section names its field alone)")
    if key in VARIANT_FIELDS:
        return "variant", key
    owners = [s for s in sections if key in _field_names(s)]
    if len(owners) != 1:
        raise ValueError(f"override {key!r} " + (f"is ambiguous, write one of "
                         f"{[f'{s}.{key}' for s in owners]}" if owners else "names no field"
                         f" of {sections} or variant {VARIANT_FIELDS}"))
    return owners[0], key


def _field_names(section: str) -> set[str]:
    return {f.name for f in dataclasses.fields(SECTION_TYPES[section])}


def _to_json(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}
