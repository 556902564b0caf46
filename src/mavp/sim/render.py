"""``mavp sim render``: a video or an image strip of one scripted demonstration, so a person can
see the task being done (head stereo left, both wrist cameras, and a third-person view)."""

from __future__ import annotations

from pathlib import Path

import cv2
import mujoco
import numpy as np

from mavp.data import features as F


def _third_person(env, renderer: mujoco.Renderer) -> np.ndarray:
    cam = mujoco.MjvCamera()
    pose = env.base_pose()
    cam.lookat[:] = [pose[0] + 0.3, pose[1] + 0.4, 0.7]
    cam.distance = 3.2
    cam.azimuth = -135.0
    cam.elevation = -35.0
    renderer.update_scene(env.data, camera=cam)
    return renderer.render()


def compose_tile(env, obs, third: mujoco.Renderer, label: str) -> np.ndarray:
    """One video frame: a third-person view, the head-left image and both wrist images, with
    ``label``, the time and the task's step progress written on it. (240, 640, 3) uint8."""
    im = obs.images
    wl = cv2.resize(im[F.WRIST_LEFT], (160, 120), interpolation=cv2.INTER_AREA)
    wr = cv2.resize(im[F.WRIST_RIGHT], (160, 120), interpolation=cv2.INTER_AREA)
    head = cv2.resize(im[F.HEAD_LEFT], (320, 240), interpolation=cv2.INTER_AREA)
    right = np.concatenate([wl, wr], axis=0)
    tile = np.concatenate([_third_person(env, third), head, cv2.resize(right, (160, 240))], axis=1)
    steps = "".join("x" if d else "." for d in env.steps_done)
    cv2.putText(tile, f"{label}  t={obs.time:5.1f}s  steps {steps}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX,
                0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def write_mp4(tiles: list[np.ndarray], out: str | Path, fps: float) -> Path:
    """H.264 (yuv420p, crf 23) of equally sized RGB frames."""
    import av

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(out), "w") as container:
        stream = container.add_stream("libx264", rate=int(round(fps)))
        h, w = tiles[0].shape[:2]
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.options = {"crf": "23"}
        for t in tiles:
            for packet in stream.encode(av.VideoFrame.from_ndarray(t, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return out


def render_demonstration(task: str, out: str | Path, seed: int = 0, params: dict | None = None,
                         frames_in_strip: int = 6) -> dict:
    """Writes ``out`` (.mp4: every frame; .png: ``frames_in_strip`` evenly spaced frames)."""
    from mavp.sim.demonstrator import run_demonstration
    from mavp.sim.env import SimEnv

    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".png"):
        raise ValueError(f"--out must end in .mp4 or .png, got {out.name}")
    env = SimEnv(task, params=params, render=True)
    third = mujoco.Renderer(env.model, height=240, width=320)
    tiles: list[np.ndarray] = []

    def record(obs, cmd):
        tiles.append(compose_tile(env, obs, third, task))

    success, n = run_demonstration(env, seed, record=record)
    third.close()
    env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".png":
        idx = np.linspace(0, len(tiles) - 1, frames_in_strip).astype(int)
        strip = np.concatenate([tiles[i] for i in idx], axis=0)
        cv2.imwrite(str(out), strip[:, :, ::-1])
    else:
        write_mp4(tiles, out, env.control_hz)
    return {"task": task, "seed": seed, "success": bool(success), "frames": n, "out": str(out)}
