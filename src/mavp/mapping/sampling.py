"""Stage 1: reference sampling (Sec. III-A).

Stereo pairs are sampled at uniformly spaced frames of every demonstration. For each sampled
frame the stage writes the left and right head images and records in ``references.json`` what
later stages need: the joint state (arm masks), the odometry pose, and the head cameras' pose
in ``base_link`` from forward kinematics (the map frame's floor fit).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from mavp.data import features as F
from mavp.geometry import invert, transform_from_pose2d
from mavp.mapping.layout import STEREO_ROLES, MapLayout, image_name, write_image, write_json
from mavp.mapping.progress import progress
from mavp.robot.cameras import stereo_cameras
from mavp.robot.kinematics import RobotModel

SCHEMA = "mavp.map_references/1"


def sample_frames(length: int, count: int) -> np.ndarray:
    """``count`` uniformly spaced frame indices in [0, length), distinct, sorted."""
    if length <= 0:
        raise ValueError("an episode with no frames cannot be sampled")
    return np.unique(np.round(np.linspace(0, length - 1, count)).astype(int))


def densify_frames(frames: np.ndarray, odom_from_cam: np.ndarray,
                   max_turn_deg: float) -> np.ndarray:
    """Insert frames between consecutive references whose head camera turned by more than
    ``max_turn_deg`` (from odometry and FK: odom_from_cam (T, 4, 4) of every frame), halving
    each such gap until it is small enough or one frame wide. Uniform sampling alone leaves
    no overlapping views across a quick turn of the base or torso."""
    out = [int(frames[0])]
    for b in frames[1:]:
        stack = [(out[-1], int(b))]
        while stack:
            a, c = stack.pop()
            R = odom_from_cam[a, :3, :3].T @ odom_from_cam[c, :3, :3]
            turn = np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
            if turn > max_turn_deg and c - a > 1:
                m = (a + c) // 2
                stack += [(m, c), (a, m)]  # left half first (a stack)
            else:
                out.append(c)
    return np.unique(out)


def dataset_fingerprint(dataset, episodes) -> str:
    """sha256 over the files that the map is built from (meta and each episode's files)."""
    h = hashlib.sha256()
    root = Path(dataset.root)
    files = [root / "meta" / "info.json", root / "meta" / "mavp" / "calibration.json"]
    urdf = dataset.mavp_file_path((dataset.calibration.get("robot") or {}).get("urdf",
                                                                                "robot.urdf"))
    if urdf is not None:
        files.append(urdf)
    left, right = stereo_cameras(dataset.calibration)
    for i in episodes:
        files += [dataset.file_path(i, "data"), dataset.file_path(i, left),
                  dataset.file_path(i, right)]
    for f in files:
        h.update(str(f.relative_to(root)).encode())
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return "sha256:" + h.hexdigest()


def sample_references(dataset, layout: MapLayout, model: RobotModel, episodes: list[int],
                      pairs_per_episode: int, max_turn_deg: float | None = None,
                      show_progress: bool = True) -> Path:
    """Write the reference images and ``references.json``; returns its path.
    ``max_turn_deg``: see ``densify_frames`` (None: uniform sampling only, as in the paper)."""
    left, right = stereo_cameras(dataset.calibration)
    cams = {role: model.camera(name) for role, name in zip(STEREO_ROLES, (left, right),
                                                            strict=True)}
    for cam in cams.values():
        h, w = dataset.camera_shapes[cam.name]
        if (w, h) != (cam.width, cam.height):
            raise ValueError(f"{dataset.root}: camera {cam.name!r} records {w}x{h} images but "
                             f"calibration.json says {cam.width}x{cam.height}")
    images, frames = [], []
    for ep in progress(episodes, desc="sampling", unit="demo", enabled=show_progress):
        episode = dataset.episode(ep)
        idx = sample_frames(episode.length, pairs_per_episode)
        if max_turn_deg is not None:
            states = episode.frames[F.STATE]
            odom_from_cam = np.stack([
                transform_from_pose2d(p.astype(float)) @ model.base_from_cam(s, cams["left"].name)
                for p, s in zip(episode.frames[F.ODOM_POSE], states, strict=True)])
            idx = densify_frames(idx, odom_from_cam, max_turn_deg)
        state = episode.frames[F.STATE][idx]
        odom = episode.frames[F.ODOM_POSE][idx]
        stamps = episode.frames["timestamp"][idx]
        for role, cam in cams.items():
            rgb = dataset.images(ep, cam.name, frames=idx)
            for k, t in enumerate(idx):
                name = image_name(role, ep, int(t))
                path = layout.image_path(name)
                if not path.exists():
                    write_image(path, rgb[k])
                base_from_cam = model.base_from_cam(state[k], cam.name)
                images.append({"name": name, "role": role, "camera": cam.name, "episode": ep,
                               "frame": int(t), "timestamp_s": float(stamps[k]),
                               "state": state[k].astype(float).tolist(),
                               "odom_pose": odom[k].astype(float).tolist(),
                               "base_from_cam": base_from_cam.tolist()})
        for k, t in enumerate(idx):
            frames.append({"episode": ep, "frame": int(t), "order": k,
                           "left": image_name("left", ep, int(t)),
                           "right": image_name("right", ep, int(t))})
    # The rig: right camera from left camera, both fixed on head_link (calibration).
    right_from_left = invert(cams["right"].link_from_cam) @ cams["left"].link_from_cam
    refs = {"schema": SCHEMA, "dataset": str(dataset.root), "episodes": list(episodes),
            "pairs_per_episode": pairs_per_episode,
            "cameras": {role: {"name": c.name, "width": c.width, "height": c.height,
                               "model": "PINHOLE", "params": c.params,
                               "parent_link": c.parent_link}
                        for role, c in cams.items()},
            "right_from_left": right_from_left.tolist(),
            "images": images, "frames": frames}
    write_json(layout.references_path, refs)
    return layout.references_path
