"""The map folder's ``meta.json`` (docs/contract.md, "Map folder") and ``load_map``.

``load_map`` checks the format and version, then ``content_sha256`` (the sha256 of meta.json's
own content: the transforms, the quality report, everything but ``checksums`` and itself), then
the sha256 of every file named in ``checksums``, and that every file it checks is named there.
A missing ``checksums`` or ``content_sha256`` is an error, never a reason to skip the check.
Any problem raises ``MapError`` whose message names the file and says what to do, so that a
command-line front end can print it without a traceback.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mavp.integrity import json_digest
from mavp.mapping.layout import MapLayout, sha256_file, write_json

FORMAT = "mavp-map"
FORMAT_VERSION = 1
# Files whose integrity load_map verifies (relative to the map folder); sparse/*.bin added.
CHECKED_FILES = ("references.json", "features.npz", "global_descriptors.npz", "pairs.txt")
CHECKSUMS = "checksums"              # file (relative to the map folder) -> sha256
CONTENT_DIGEST = "content_sha256"    # sha256 of meta.json but these two keys


def content_digest(meta: dict[str, Any]) -> str:
    """The sha256 over meta.json's content except its checksums (``CONTENT_DIGEST``)."""
    return json_digest(meta, (CHECKSUMS, CONTENT_DIGEST))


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
    meta = _jsonable(dict(meta))
    meta.pop(CONTENT_DIGEST, None)
    meta[CHECKSUMS] = {str(f.relative_to(layout.root)): sha256_file(f)
                       for f in checked_files(layout)}
    meta[CONTENT_DIGEST] = content_digest(json.loads(json.dumps(meta)))
    write_json(layout.meta_path, meta)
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
        verify_meta(layout, meta)
    return Map(layout.root, meta, layout)


def stamp_meta(layout: MapLayout) -> bool:
    """Add ``content_sha256`` to the meta.json of a map built before mavp recorded it, trusting
    its content as it is now (its files must still match their checksums); False (nothing
    written) where it has one."""
    meta = load_map(layout.root, verify=False).meta
    if CONTENT_DIGEST in meta:
        return False
    if not isinstance(meta.get(CHECKSUMS), dict):
        raise MapError(f"{layout.meta_path}: has no checksums of its files; rebuild the map")
    meta[CONTENT_DIGEST] = content_digest(meta)
    verify_meta(layout, meta)
    write_json(layout.meta_path, meta)
    return True


def verify_meta(layout: MapLayout, meta: dict[str, Any]) -> list[str]:
    """Check meta.json's content digest and every file's sha256 (MapError naming the first
    problem); the files checked, relative to the map folder."""
    meta_path = layout.meta_path
    rebuild = (f"if you trust it as it is, record them with 'mavp map verify {layout.root} --stamp', "
               f"or rerun 'mavp map build DATA --out {layout.root}' (finished stages are skipped "
               "and meta.json is rewritten with its checksums)")
    missing = [k for k, kind in ((CHECKSUMS, dict), (CONTENT_DIGEST, str))
               if not isinstance(meta.get(k), kind)]
    if missing:
        raise MapError(f"{meta_path}: key(s) {missing} missing, so the map cannot be verified "
                       f"(damaged, edited, or written before mavp recorded them); {rebuild}")
    if meta[CONTENT_DIGEST] != content_digest(meta):
        raise MapError(f"{meta_path}: checksum mismatch of its content (transforms, quality, "
                       "build settings), it was edited or damaged since the map was built; "
                       "rebuild the map")
    checksums = meta[CHECKSUMS]
    for rel, expected in checksums.items():
        f = layout.root / rel
        if not f.is_file():
            raise MapError(f"{f}: missing (listed in meta.json checksums); the map is "
                           "incomplete, rebuild it")
        if sha256_file(f) != expected:
            raise MapError(f"{f}: checksum mismatch, the file was modified or damaged "
                           "since the map was built; rebuild the map")
    for f in checked_files(layout):
        if str(f.relative_to(layout.root)) not in checksums:
            raise MapError(f"{f}: has no checksum in meta.json (every map file has one); "
                           f"the map was edited, {rebuild}")
    return sorted(checksums)
