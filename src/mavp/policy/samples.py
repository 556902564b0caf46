"""Episodes in memory and the training samples drawn from them.

``EpisodeArrays`` / ``ArrayDataset`` give the part of ``mavp.data.Dataset``'s API that
training reads, over arrays already in memory (tests, notebooks, converted real data).
``FrameTable`` decodes every image of the chosen episodes once (uint8, at the policy's
size; or, with a frozen encoder, turns them into the encoder's features, cached on disk by
``frozen.FeatureCache``, and keeps only those) and assembles batches: a sample is one frame
t of one episode with its observation (or the To observations t - To + 1 .. t, repeating the
first frame before the episode start) and the chunk of H action labels that starts at t
(``variants.per_frame_actions``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from tqdm.auto import tqdm

from mavp.data import features as F
from mavp.policy.augment import PoseNoise, random_shift
from mavp.policy.frozen import FeatureCache, FrozenEncoder
from mavp.policy.normalize import FeatureStats, Normalizer
from mavp.policy.variants import (
    BASE_SLICE,
    VariantSpec,
    check_frames,
    per_frame_actions,
    targets_relative_to,
)


@dataclass
class EpisodeArrays:
    """One episode in memory: frames key -> (T, D) float32, images camera -> (T, H, W, 3)
    uint8 at any resolution."""

    frames: dict[str, np.ndarray]
    images: dict[str, np.ndarray]
    success: bool = True
    task: str = ""

    @property
    def length(self) -> int:
        return len(next(iter(self.frames.values())))


@dataclass
class ArrayDataset:
    """A list of ``EpisodeArrays`` behind the ``mavp.data.Dataset`` API that training reads."""

    episodes: Sequence[EpisodeArrays]
    fps: float = 10.0
    meta: dict = field(default_factory=dict)   # mavp_meta key -> value
    root: str = "<in-memory>"

    @property
    def episode_indices(self) -> list[int]:
        return list(range(len(self.episodes)))

    @property
    def cameras(self) -> list[str]:
        return list(self.episodes[0].images) if self.episodes else []

    def episode(self, i: int) -> EpisodeArrays:
        return self.episodes[i]

    def images(self, i: int, camera: str, size: tuple[int, int] | None = None) -> np.ndarray:
        frames = self.episodes[i].images[camera]
        if size is None or tuple(frames.shape[2:0:-1]) == tuple(size):
            return frames
        return np.stack([cv2.resize(f, tuple(size), interpolation=cv2.INTER_AREA)
                         for f in frames])

    def mavp_meta(self, key: str):
        return self.meta.get(key)


def _video_source(ds, index: int, camera: str, size: tuple[int, int]) -> str | None:
    """What names one episode's images of ``camera`` decoded at ``size`` (W, H) without
    decoding them: its video file's recorded sha256, the episode's span of it, the size and the
    decoder's and resizer's versions; None for a dataset without checksums (in-memory arrays,
    another tool's dataset), whose images are then keyed by their content."""
    checksum = getattr(ds, "checksum", None)
    sha = checksum(index, camera) if checksum is not None else None
    if not sha:
        return None
    import av

    start, end = ds.video_span(index, camera)
    return (f"video {sha}; span {start!r}-{end!r} s; frames {ds.length(index)}; size "
            f"{size[0]}x{size[1]}; av {av.__version__}; opencv {cv2.__version__}")


class FrameTable:
    """Every frame of the chosen episodes, concatenated, with images decoded once.

    images (N, N_cam, H, W, 3) uint8; state (N, 18); pose (N, 3) or None; actions (N, 21)
    physical; ``episode_start`` / ``episode_length`` (N,) locate each frame's episode.

    With ``frozen`` (a ``FrozenEncoder``): images is None and features (V, N, N_cam, C, h, w)
    float32 holds the encoder's features of every image (at the encoder's ``image_size``,
    ``image_size`` is then unused), through ``cache``. View 0 is the image as recorded; views
    1 .. ``shifted_views`` are the same images shifted by up to ``shift_px`` pixels (one
    offset per frame and camera, from ``shift_seed``), the cached form of random-shift
    augmentation.
    """

    def __init__(self, ds, episodes: Sequence[int], spec: VariantSpec,
                 cameras: Sequence[str], image_size: tuple[int, int], progress: bool = True,
                 frozen: FrozenEncoder | None = None, cache: FeatureCache | None = None,
                 shifted_views: int = 0, shift_px: int = 0, shift_seed: int = 0):
        if frozen is not None:
            image_size = frozen.image_size
        elif shifted_views:
            raise ValueError("shifted_views needs a frozen encoder (features are cached)")
        if shifted_views < 0 or (shifted_views and shift_px < 1):
            raise ValueError(f"shifted_views must be >= 0 and need shift_px >= 1, got "
                             f"{shifted_views}, {shift_px}")
        w, h = image_size
        eps = [ds.episode(i) for i in episodes]
        lengths = [int(ep.length) for ep in eps]
        n = sum(lengths)
        self.episodes, self.spec = list(episodes), spec
        self.images, self.features = None, None
        if frozen is None:
            self.images = np.empty((n, len(cameras), h, w, 3), dtype=np.uint8)
        else:
            cache = cache if cache is not None else FeatureCache(None)
            self.features = torch.empty((1 + shifted_views, n, len(cameras),
                                         *frozen.feature_shape), dtype=torch.float32)
        states, poses, actions, start, length = [], [], [], [], []
        o = 0
        bar = tqdm(total=len(eps) * len(cameras),
                   desc="decoding images" if frozen is None else "frozen features",
                   unit="video", disable=not progress, leave=False)
        for i, ep, t_len in zip(episodes, eps, lengths, strict=True):
            check_frames(ep.frames, spec, where=f" (episode {i})")
            states.append(np.asarray(ep.frames[F.STATE], dtype=np.float32))
            if spec.pose_input_key is not None:
                poses.append(np.asarray(ep.frames[spec.pose_input_key], dtype=np.float32))
            actions.append(per_frame_actions(ep.frames, spec))
            for c, cam in enumerate(cameras):
                def load(i=i, cam=cam, t_len=t_len):
                    frames = ds.images(i, cam, size=(w, h))
                    if frames.shape != (t_len, h, w, 3):
                        raise ValueError(f"episode {i} camera {cam}: images {frames.shape}, "
                                         f"expected {(t_len, h, w, 3)}")
                    return frames

                source = _video_source(ds, i, cam, (w, h)) if frozen is not None and not shifted_views else None
                if source is not None:   # a cache hit decodes nothing
                    self.features[0, o:o + t_len, c] = cache.features_of(frozen, source, t_len, load)
                    bar.update()
                    continue
                frames = load()
                if frozen is None:
                    self.images[o:o + t_len, c] = frames
                else:
                    self.features[0, o:o + t_len, c] = cache.features(frozen, frames)
                    for v in range(1, shifted_views + 1):
                        gen = torch.Generator().manual_seed(
                            int(np.random.SeedSequence([shift_seed, i, c, v]).generate_state(1)[0]))
                        self.features[v, o:o + t_len, c] = cache.features(
                            frozen, shift_uint8(frames, shift_px, gen))
                bar.update()
            start.append(np.full(t_len, o))
            length.append(np.full(t_len, t_len))
            o += t_len
        bar.close()
        self.state = np.concatenate(states)
        self.pose = np.concatenate(poses) if poses else None
        self.actions = np.concatenate(actions)
        self.episode_start = np.concatenate(start)
        self.episode_length = np.concatenate(length)
        for name, arr in (("state", self.state), ("pose", self.pose),
                          ("actions", self.actions)):
            if arr is not None and not np.isfinite(arr).all():
                raise ValueError(f"{name} of episodes {list(episodes)} contains NaN or inf")

    def __len__(self) -> int:
        return len(self.state)

    @property
    def views(self) -> int:
        """Feature views per frame (1 + shifted views); 1 without a frozen encoder."""
        return 1 if self.features is None else len(self.features)

    def label_chunks(self, frames: np.ndarray, horizon: int,
                     pose: np.ndarray | None = None) -> np.ndarray:
        """(B, H, ACTION_DIM) physical labels of the chunks starting at ``frames``; with
        ``relative_targets`` the base part is relative to ``pose`` (default: the clean pose)."""
        rows, _ = self.chunk_rows(frames, horizon)
        labels = self.actions[rows].astype(np.float64)
        if self.spec.relative_targets:
            pose = self.pose[frames] if pose is None else pose
            labels[..., BASE_SLICE] = targets_relative_to(labels[..., BASE_SLICE], pose)
        return labels.astype(np.float32)

    def compute_stats(self, min_std: float = 1e-2, horizon: int = 1) -> Normalizer:
        actions = self.actions
        if self.spec.relative_targets:  # statistics of what the network predicts
            actions = self.label_chunks(np.arange(len(self)), horizon)
            actions = actions.reshape(-1, self.actions.shape[1])
        stats = {"state": FeatureStats.compute(self.state, min_std=min_std),
                 "action": FeatureStats.compute(actions, self.spec.action_angle_dims,
                                                min_std=min_std)}
        if self.pose is not None:
            stats["pose"] = FeatureStats.compute(self.pose, angle_dims=(2,), min_std=min_std)
        return Normalizer(stats)

    def chunk_rows(self, frames: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """(B,) global frame indices -> (B, H) rows of each chunk's labels, (B, H) padding
        (action time past the episode end)."""
        start, length = self.episode_start[frames], self.episode_length[frames]
        t = frames - start
        local = t[:, None] + np.arange(horizon)[None, :]
        pad = local >= length[:, None]
        rows = start[:, None] + np.minimum(local, (length - 1)[:, None])
        return rows, pad

    def obs_rows(self, frames: np.ndarray, n_obs_steps: int) -> np.ndarray:
        """(B,) global frame indices -> (B, To) rows of frames t - To + 1 .. t, oldest first,
        clamped at each episode's first frame (as a runtime's history is at an episode start)."""
        back = np.arange(n_obs_steps - 1, -1, -1)[None, :]
        return np.maximum(frames[:, None] - back, self.episode_start[frames][:, None])


class BatchMaker:
    """Turns frame indices into a normalised batch of torch tensors for the policy.

    ``pose_noise`` (training only) perturbs the physical pose input before it is encoded;
    with several observation steps each step's pose gets its own draw (localisation noise
    at deployment is drawn per query too). ``n_obs_steps`` = 1 gives images (B, N_cam, H, W,
    3) uint8 (with a frozen encoder: features (B, N_cam, C, h, w) float32), state (B, S), pose
    (B, 4); To > 1 gives (B, To, ...) of each, oldest first.
    """

    def __init__(self, table: FrameTable, normalizer: Normalizer, horizon: int,
                 pose_noise: PoseNoise | None = None, n_obs_steps: int = 1,
                 arm_state_noise: float = 0.0):
        if n_obs_steps < 1:
            raise ValueError(f"n_obs_steps must be >= 1, got {n_obs_steps}")
        if not arm_state_noise >= 0:
            raise ValueError(f"arm_state_noise must be >= 0 rad, got {arm_state_noise}")
        self.table, self.norm, self.horizon, self.pose_noise = (table, normalizer, horizon,
                                                                pose_noise)
        self.n_obs_steps = n_obs_steps
        # std (rad) of the noise on the arm joints' state input (training only), per dimension
        self.state_noise = np.zeros(table.state.shape[1], np.float32)
        for part in ("left_arm", "right_arm"):
            self.state_noise[F.STATE_SLICES[part]] = arm_state_noise
        self.state = normalizer.encode("state", table.state)
        self.relative = table.spec.relative_targets
        self.actions = None if self.relative else normalizer.encode("action", table.actions)

    def __call__(self, frames: np.ndarray, rng: np.random.Generator | None = None) -> dict:
        rows, pad = self.table.chunk_rows(frames, self.horizon)
        obs = frames if self.n_obs_steps == 1 else self.table.obs_rows(frames, self.n_obs_steps)
        if self.table.features is None:
            batch = {"images": torch.from_numpy(self.table.images[obs])}
        elif self.table.views == 1 or rng is None:  # frozen features, as recorded
            batch = {"features": self.table.features[0][torch.from_numpy(obs)]}
        else:  # a random cached view of each image (training)
            n_cam = self.table.features.shape[2]
            view = torch.from_numpy(rng.integers(0, self.table.views, (*obs.shape, n_cam)))
            cam = torch.arange(n_cam).expand_as(view)
            frame = torch.from_numpy(obs)[..., None].expand_as(view)
            batch = {"features": self.table.features[view, frame, cam]}
        state = self.state[obs]
        if rng is not None and self.state_noise.any():
            noisy = self.table.state[obs] + rng.normal(size=state.shape) * self.state_noise
            state = self.norm.encode("state", noisy.astype(np.float32))
        batch |= {"state": torch.from_numpy(state), "action_pad": torch.from_numpy(pad)}
        pose = None
        if self.table.pose is not None:
            pose = self.table.pose[obs]
            if self.pose_noise is not None and rng is not None:
                pose = self.pose_noise(pose, rng)
            batch["pose"] = torch.from_numpy(self.norm.encode("pose", pose))
        if self.relative:  # labels relative to the (perturbed) input: absolute targets unchanged
            current = pose if pose is None or self.n_obs_steps == 1 else pose[:, -1]
            labels = self.table.label_chunks(frames, self.horizon, current)
            batch["action"] = torch.from_numpy(self.norm.encode("action", labels))
        else:
            batch["action"] = torch.from_numpy(self.actions[rows])
        return batch


def shift_uint8(images: np.ndarray, pad: int, generator: torch.Generator) -> np.ndarray:
    """(T, H, W, 3) uint8 -> the same images, each shifted by up to ``pad`` pixels
    (``augment.random_shift``: edge-replicate padding and a random crop; exact in uint8)."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float()
    out = random_shift(x, pad, generator)
    return out.permute(0, 2, 3, 1).round().clamp(0, 255).to(torch.uint8).numpy()
