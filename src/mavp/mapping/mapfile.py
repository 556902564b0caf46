"""The map folder's ``meta.json`` (docs/contract.md, "Map folder") and ``load_map``.

``load_map`` checks the format and version, then the sha256 of every file named in
``checksums``; any problem raises ``MapError`` whose message names the file and says what to
do, so that a command-line front end can print it without a traceback.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mavp.mapping.layout import MapLayout, sha256_file, write_json

FORMAT = "mavp-map"
FORMAT_VERSION = 1
# Files whose integrity load_map verifies (relative to the map folder); sparse/*.bin added.
CHECKED_FILES = ("references.json", "features.npz", "global_descriptors.npz", "pairs.txt")


class MapError(ValueError):
    """A map folder that cannot be used: missing, of another format or version, damaged."""


def mavp_version() -> str:
    try:
        from importlib.metadata import version

        return version("mavp")
    except Exception:  # not installed as a distribution (source checkout)
        return "0.1.0"


def checked_files(layout: MapLayout) -> list[Path]:
    files = [layout.root / f for f in CHECKED_FILES]
    files += sorted(layout.sparse_dir.glob("*.bin"))
    return [f for f in files if f.exists()]


def write_meta(layout: MapLayout, meta: dict[str, Any]) -> Path:
    """Add the checksums of the map's files and write meta.json atomically."""
    meta = dict(meta)
    meta["checksums"] = {str(f.relative_to(layout.root)): sha256_file(f)
                         for f in checked_files(layout)}
    write_json(layout.meta_path, _jsonable(meta))
    return layout.meta_path


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


@dataclass
class Map:
    """A loaded map folder. Poses are 4x4 float64 named by their frames (map_from_cam);
    points (N, 3) metres in the map frame."""

    path: Path
    meta: dict[str, Any]
    layout: MapLayout = field(repr=False)

    @property
    def map_from_colmap(self) -> np.ndarray:
        return np.asarray(self.meta["map_from_colmap"], float)

    @property
    def quality(self) -> dict[str, Any]:
        return self.meta["quality"]

    @property
    def complete(self) -> bool:
        return bool(self.meta["quality"]["complete"])

    @cached_property
    def references(self) -> dict[str, Any]:
        return self.layout.read_references()

    @cached_property
    def reconstruction(self):
        """The COLMAP model (pycolmap.Reconstruction, COLMAP's own frame)."""
        from mavp.mapping.reconstruction import read_reconstruction

        rec = read_reconstruction(self.layout.sparse_dir)
        if rec is None:
            raise MapError(f"{self.layout.sparse_dir}: the map has no reconstruction")
        return rec

    @cached_property
    def _colmap_from_cam(self) -> dict[str, np.ndarray]:
        from mavp.mapping.reconstruction import colmap_from_cams

        return colmap_from_cams(self.reconstruction)

    def map_from_cam(self, image_name: str) -> np.ndarray | None:
        """Pose of a registered reference camera in the map frame, or None."""
        T = self._colmap_from_cam.get(image_name)
        return None if T is None else self.map_from_colmap @ T

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """3-D points: positions (N, 3) metres in the map frame and colours (N, 3) uint8."""
        rec = self.reconstruction
        ids = list(rec.points3D.keys())
        xyz = np.array([rec.points3D[i].xyz for i in ids]).reshape(-1, 3)
        rgb = np.array([rec.points3D[i].color for i in ids], np.uint8).reshape(-1, 3)
        T = self.map_from_colmap
        return xyz @ T[:3, :3].T + T[:3, 3], rgb

    def features(self):
        from mavp.mapping.features import load_features

        return load_features(self.layout.features_path)

    def global_descriptors(self):
        from mavp.mapping.retrieval import GlobalDescriptors

        return GlobalDescriptors.load(self.layout.global_descriptors_path)


def load_map(path: str | Path, verify: bool = True) -> Map:
    """Open a map folder; with ``verify``, check every file's sha256 against meta.json."""
    layout = MapLayout(path)
    meta_path = layout.meta_path
    if not layout.root.is_dir():
        raise MapError(f"{layout.root}: no such map folder (build one with build_map / "
                       "'mavp map build')")
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise MapError(f"{meta_path}: missing; the map build did not finish (rerun it, "
                       "finished stages are skipped)") from None
    except json.JSONDecodeError as e:
        raise MapError(f"{meta_path}: not valid JSON ({e}); rebuild the map") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise MapError(f"{meta_path}: not a mavp map (format {meta.get('format')!r} where "
                       f"{FORMAT!r} was expected)" if isinstance(meta, dict)
                       else f"{meta_path}: not a JSON object")
    if meta.get("format_version") != FORMAT_VERSION:
        raise MapError(f"{meta_path}: map format version {meta.get('format_version')!r}, this "
                       f"mavp reads version {FORMAT_VERSION}; rebuild the map with this mavp")
    if verify:
        for rel, expected in (meta.get("checksums") or {}).items():
            f = layout.root / rel
            if not f.is_file():
                raise MapError(f"{f}: missing (listed in meta.json checksums); the map is "
                               "incomplete, rebuild it")
            if sha256_file(f) != expected:
                raise MapError(f"{f}: checksum mismatch, the file was modified or damaged "
                               "since the map was built; rebuild the map")
    return Map(layout.root, meta, layout)
