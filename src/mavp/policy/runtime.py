"""A trained policy, loaded from its run folder (safetensors + JSON only), for deployment.

    policy = load_policy("runs/act_map_pose")
    policy.reset()
    out = policy.predict({"images": {"head_left": img, ...}, "state": q, "base_pose": b})
    out["base"]     (H, 3)  body velocity (vx, vy, wz) m/s, rad/s, or pose target
                            (x, y, yaw) m, rad in the variant's frame, yaw in (-pi, pi]
    out["torso"]    (H, 2)  lift m, yaw rad
    out["arm"]      (H, 14) joint targets rad, left then right
    out["gripper"]  (H, 2)  0 open .. 1 closed

DP / FM sample their chunks from noise drawn from the policy's ``torch.Generator`` (seeded by
``load_policy(..., seed=)``), so a loaded policy repeats its outputs call for call; weights
are the EMA ones where the run kept an EMA. A policy with ``n_obs_steps`` > 1 keeps the last
observations it was given: call ``observe(obs)`` on frames where you do not ``predict``, so
that its history holds consecutive frames as in training. A run trained on a frozen encoder
carries its copy (``frozen_encoder.safetensors``, checked against the sha256 in config.json);
the policy computes that encoder's features from the live images, as training cached them.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from mavp.data.features import STATE_DIM
from mavp.policy import checkpoint as ckpt_io
from mavp.policy.encoder import images_to_float
from mavp.policy.ensemble import TemporalEnsembler, check_ensemble_newest
from mavp.policy.families import action_steps, build_policy, chunk_size, obs_steps
from mavp.policy.frozen import FrozenEncoder, load_run_encoder
from mavp.policy.normalize import Normalizer, wrap_angle
from mavp.policy.variants import ACTION_PARTS, BASE_SLICE, VariantSpec, targets_from_relative


class LoadedPolicy:
    """A policy ready to act: inputs in physical units, outputs in physical units.

    ``temporal_ensemble_m``: if set, ``step(obs)`` returns one temporally ensembled action
    per call (ACT's exponential weights w_i = exp(-m i)); ``predict`` always returns chunks.
    ``ensemble_newest``: action parts (``ACTION_PARTS`` names) that ``step`` takes from the
    newest chunk instead of the average (``TemporalEnsembler.newest_dims``).
    ``action_steps``: how many steps of a chunk the family is meant to execute (DP / FM: 24
    of 32 in the paper; ACT: the whole chunk).
    """

    def __init__(self, model: torch.nn.Module, normalizer: Normalizer, config: dict,
                 spec: VariantSpec, step: int, temporal_ensemble_m: float | None = None,
                 seed: int = 0, frozen: FrozenEncoder | None = None, ensemble_newest: tuple[str, ...] = ()):
        self.model, self.normalizer, self.config = model.eval(), normalizer, config
        self.spec, self.variant, self.step_trained = spec, config["variant"], step
        self.policy = config["policy"]
        enc = config["hyper"]["encoder"]
        self.cameras: tuple[str, ...] = tuple(enc["cameras"])
        self.frozen = frozen
        self.image_size: tuple[int, int] = (frozen.image_size if frozen is not None   # (W, H)
                                            else tuple(enc["image_size"]))
        self.chunk_size = chunk_size(self.policy, config["hyper"])
        self.n_obs_steps = obs_steps(self.policy, config["hyper"])
        self.action_steps = action_steps(self.policy, config["hyper"])
        self.generator = torch.Generator().manual_seed(int(seed))
        self._history: list[dict[str, torch.Tensor]] = []
        newest = tuple(d for part in check_ensemble_newest(ensemble_newest, temporal_ensemble_m is not None)
                       for d in range(ACTION_PARTS[part].start, ACTION_PARTS[part].stop))
        self._ensembler = (TemporalEnsembler(temporal_ensemble_m, self.chunk_size,
                                             spec.action_angle_dims, newest)
                           if temporal_ensemble_m is not None else None)

    def reset(self, seed: int | None = None) -> None:
        """Call at the start of every episode: clears the observation history (and the
        ensembler); ``seed`` also restarts the sampling generator."""
        if self._ensembler is not None:
            self._ensembler.reset()
        self._history.clear()
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def predict(self, obs: dict) -> dict[str, np.ndarray]:
        """obs: {"images": {camera: (H, W, 3) uint8, any size}, "state": (18,),
        "base_pose": (3,) x m, y m, yaw rad, or None} -> chunks (see the module docstring)."""
        return self._split(self._predict_physical(obs))

    def observe(self, obs: dict) -> None:
        """Record a frame without predicting (only matters when ``n_obs_steps`` > 1)."""
        if self.n_obs_steps > 1:
            self._with_history(self.prepare(obs))

    def step(self, obs: dict) -> dict[str, np.ndarray]:
        """One temporally ensembled action {"base": (3,), "torso": (2,), ...}; query every
        control step."""
        if self._ensembler is None:
            raise RuntimeError("load_policy(..., temporal_ensemble_m=0.01) to use step()")
        return self._split(self._ensembler.update(self._predict_physical(obs)))

    def _with_history(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Append one prepared frame; -> the model's batch of the last ``n_obs_steps`` frames
        (B = 1, To leading after B), the oldest repeated at an episode start as in training."""
        if self.n_obs_steps == 1:
            return batch
        self._history = (self._history + [batch])[-self.n_obs_steps:]
        frames = [self._history[0]] * (self.n_obs_steps - len(self._history)) + self._history
        return {k: torch.stack([f[k] for f in frames], dim=1) for k in batch}

    def _predict_physical(self, obs: dict) -> np.ndarray:
        batch = self._with_history(self.prepare(obs))
        with torch.no_grad():
            pred = self.model.predict(batch, generator=self.generator)[0].float()
        actions = self.normalizer.decode("action", pred).numpy().astype(np.float64)
        if self.spec.relative_targets:  # offsets from the pose input -> absolute targets
            pose = _vector(obs.get("base_pose"), 3, "base_pose")
            actions[:, BASE_SLICE] = targets_from_relative(actions[:, BASE_SLICE], pose)
        return actions

    def _split(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        out = {name: actions[..., s].copy() for name, s in ACTION_PARTS.items()}
        if self.spec.base_is_pose:
            out["base"][..., 2] = wrap_angle(out["base"][..., 2])
        return out

    def prepare(self, obs: dict) -> dict[str, torch.Tensor]:
        """Validate obs and turn it into the normalised batch of one frame (B = 1): images
        (1, N_cam, 3, H, W) (frozen encoder: features (1, N_cam, C, h, w)), state (1, 18),
        pose (1, 4) for pose-input variants."""
        if not isinstance(obs, dict):
            raise TypeError(f"obs must be a dict with images/state/base_pose, got {type(obs)}")
        images = obs.get("images")
        if not isinstance(images, dict):
            raise ValueError(f"obs['images'] must be a dict camera -> (H, W, 3) uint8; this "
                             f"policy needs cameras {list(self.cameras)}")
        w, h = self.image_size
        frames = []
        for cam in self.cameras:
            if cam not in images or images[cam] is None:
                raise ValueError(f"obs['images'] lacks camera {cam!r}; this policy needs "
                                 f"{list(self.cameras)}")
            img = np.asarray(images[cam])
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"image {cam!r} must be (H, W, 3) uint8, got "
                                 f"{img.shape} {img.dtype}")
            if img.shape[:2] != (h, w):
                img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            frames.append(img)
        state = _vector(obs.get("state"), STATE_DIM, "state")
        if self.frozen is not None:
            batch = {"features": self.frozen.features(np.stack(frames))[None]}
        else:
            batch = {"images": images_to_float(torch.from_numpy(np.stack(frames))[None])}
        batch["state"] = torch.from_numpy(self.normalizer.encode("state", state[None]))
        if self.spec.has_pose_input:
            pose = obs.get("base_pose")
            if pose is None:
                raise ValueError(f"variant {self.variant!r} needs obs['base_pose'] = (x, y, "
                                 f"yaw) in the {self.spec.pose_input} frame; got None")
            pose = _vector(pose, 3, "base_pose")
            batch["pose"] = torch.from_numpy(self.normalizer.encode("pose", pose[None]))
        return batch


def _vector(value, dim: int, name: str) -> np.ndarray:
    if value is None:
        raise ValueError(f"obs[{name!r}] is missing; expected ({dim},) floats")
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (dim,):
        raise ValueError(f"obs[{name!r}] must have shape ({dim},), got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"obs[{name!r}] contains NaN or inf: {v}")
    return v


def load_policy(run_dir, checkpoint: str | Path | None = None,
                temporal_ensemble_m: float | None = None, use_ema: bool = True,
                seed: int = 0, ensemble_newest: tuple[str, ...] = ()) -> LoadedPolicy:
    """Load the newest checkpoint of ``run_dir`` (or ``checkpoint``) on the CPU.

    use_ema: take the EMA weights where the checkpoint has them (DP / FM); seed: of the
    generator DP / FM sample their chunks with; ensemble_newest: see ``LoadedPolicy``."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a training run (no config.json)")
    ckpt = Path(checkpoint) if checkpoint is not None else ckpt_io.latest_checkpoint(run_dir)
    if ckpt is None:
        raise FileNotFoundError(f"{run_dir} has no finished checkpoint yet")
    state = ckpt_io.read_state(ckpt)
    config = state["config"]
    try:
        spec = VariantSpec(**config["variant_spec"])
        frozen = None
        if config.get("frozen_encoder"):
            frozen = load_run_encoder(run_dir, config["frozen_encoder"])
        model = build_policy(config["policy"], config["hyper"], spec,
                             frozen.feature_shape if frozen is not None else None)
    except (KeyError, TypeError, ValueError) as e:
        raise ckpt_io.CheckpointError(f"{Path(ckpt) / 'state.json'}: its run config is damaged "
                                      f"({type(e).__name__}: {e})") from None
    ema = ckpt_io.load_weights(ckpt, "ema") if use_ema else None
    if ema is not None:
        ckpt_io.load_into(model, ema, Path(ckpt) / "ema.safetensors")
    else:
        ckpt_io.load_model(ckpt, model)
    return LoadedPolicy(model, Normalizer.from_json(state["normalizer"]), config, spec,
                        int(state["step"]), temporal_ensemble_m, seed, frozen, ensemble_newest)
