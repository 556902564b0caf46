"""``show_map``: pictures of a map for a person to check.

  - ``topdown.png``: the map's points seen from above (map frame, metres) with every reference
    camera's position and heading, one colour per demonstration;
  - ``masks.png``: a strip of reference images with the robot mask A (red) and the dynamic
    mask D (blue) drawn over them, and the features that were kept (green dots);
  - ``map.rrd``: a rerun recording of points and cameras, when ``rerun-sdk`` is installed
    (``pip install 'mavp[viz]'``).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mavp.mapping.layout import read_image, read_mask
from mavp.mapping.mapfile import Map, load_map

SHOW_FILES = ("topdown.png", "masks.png", "map.rrd")


def show_map(map_: Map | str | Path, out_dir: str | Path, mask_images: int = 8,
             rerun: bool = True) -> list[Path]:
    """Write the pictures into ``out_dir`` (new, empty, or an earlier ``show_map``'s folder:
    ``SHOW_FILES``); returns the files written."""
    from mavp.io_safety import claim_output_dir, has_any

    claim_output_dir(out_dir, lambda p: has_any(p, SHOW_FILES), f"map pictures ({', '.join(SHOW_FILES)})")
    m = map_ if isinstance(map_, Map) else load_map(map_)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [_topdown(m, out / "topdown.png"), _mask_strip(m, out / "masks.png", mask_images)]
    if rerun:
        rrd = _rerun(m, out / "map.rrd")
        if rrd is not None:
            files.append(rrd)
    return files


def _camera_poses(m: Map) -> dict[int, list[np.ndarray]]:
    by_ep: dict[int, list[np.ndarray]] = {}
    for r in m.references["images"]:
        if r["role"] != "left":
            continue
        T = m.map_from_cam(r["name"])
        if T is not None:
            by_ep.setdefault(r["episode"], []).append(T)
    return by_ep


def _topdown(m: Map, path: Path) -> Path:
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    xyz, rgb = m.points()
    fig = Figure(figsize=(8, 8), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    if len(xyz):
        ax.scatter(xyz[:, 0], xyz[:, 1], s=1.0, c=rgb / 255.0, linewidths=0)
    by_ep = _camera_poses(m)
    colours = [colormaps["tab20"](i % 20) for i in range(len(by_ep))]
    for colour, (ep, poses) in zip(colours, sorted(by_ep.items()), strict=True):
        P = np.stack(poses)
        c = P[:, :3, 3]
        fwd = P[:, :3, 2]  # camera z (viewing direction)
        ax.plot(c[:, 0], c[:, 1], "-o", ms=3, lw=1, color=colour, label=f"demo {ep}")
        ax.quiver(c[:, 0], c[:, 1], fwd[:, 0], fwd[:, 1], color=colour, angles="xy",
                  scale_units="xy", scale=8.0, width=0.003)
    q = m.quality
    ax.set_title(f"{m.path.name}: {m.meta['variant']}, "
                 f"{'complete' if q['complete'] else 'INCOMPLETE'}, "
                 f"{q['registered_images']}/{q['selected_images']} images, {q['points']} points")
    ax.set_xlabel("map x (m)")
    ax.set_ylabel("map y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    if by_ep and len(by_ep) <= 20:
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, bbox_inches="tight")
    return path


def _mask_strip(m: Map, path: Path, count: int) -> Path:
    refs = [r for r in m.references["images"] if r["role"] == "left"]
    if not refs:
        raise ValueError(f"{m.path}: the map has no reference images")
    picks = [refs[i] for i in np.unique(np.linspace(0, len(refs) - 1, count).astype(int))]
    feats = m.features()
    tiles = []
    for r in picks:
        img = read_image(m.layout.image_path(r["name"])).astype(np.float32)
        for mask_path, colour in ((m.layout.arm_mask_path(r["name"]), (255, 40, 40)),
                                  (m.layout.dynamic_mask_path(r["name"]), (40, 90, 255))):
            if mask_path.exists():
                mk = read_mask(mask_path)
                img[mk] = 0.5 * img[mk] + 0.5 * np.array(colour, np.float32)
        tile = np.clip(img, 0, 255).astype(np.uint8)
        f = feats.get(r["name"])
        if f is not None:
            for x, y in f.keypoints - 0.5:
                cv2.circle(tile, (int(round(x)), int(round(y))), 1, (40, 220, 40), -1)
        cv2.putText(tile, f"demo {r['episode']} frame {r['frame']}", (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    cols = 4
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i:i + cols], 1) for i in range(0, len(tiles), cols)]
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(rows, 0), cv2.COLOR_RGB2BGR))
    return path


def _rerun(m: Map, path: Path) -> Path | None:
    try:
        import rerun as rr
    except ImportError:
        return None
    rec = rr.RecordingStream("mavp_map") if hasattr(rr, "RecordingStream") else None
    log = rec.log if rec is not None else rr.log
    if rec is not None:
        rec.save(str(path))
    else:
        rr.init("mavp_map")
        rr.save(str(path))
    xyz, rgb = m.points()
    log("map/points", rr.Points3D(xyz, colors=rgb))
    for r in m.references["images"]:
        T = m.map_from_cam(r["name"])
        if T is None:
            continue
        cam = m.references["cameras"][r["role"]]
        fx, fy, cx, cy = cam["params"]
        entity = f"map/demo_{r['episode']}/{r['name'].replace('/', '_').removesuffix('.png')}"
        log(entity, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        log(entity, rr.Pinhole(image_from_camera=[[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
                               width=cam["width"], height=cam["height"]))
    if rec is not None and hasattr(rec, "flush"):
        rec.flush()
    return path
