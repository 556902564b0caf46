"""Content checksums: the sha256 of a file as it is written, and of a JSON document.

A digest is written ``"sha256:<64 hex>"``. Writers hash the bytes they write (``write_hashed``
returns the digest of exactly what went to disk) and readers hash what they read, so a flipped
byte anywhere is a mismatch naming the file, not a wrong value further on (datasets:
``mavp.data.checksums``; maps: ``mavp.mapping.mapfile``; checkpoints:
``mavp.policy.checkpoint``). A JSON document that records checksums of other files carries one over its
own content too (``json_digest``: canonical JSON of everything but that key), so that an edit
of the document itself is found as well. Where a checksum is expected and absent, that is an
error, never a reason to skip the check.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

PREFIX = "sha256:"
_BLOCK = 1 << 20


def sha256_bytes(data: bytes | memoryview) -> str:
    return PREFIX + hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_BLOCK), b""):
            h.update(block)
    return PREFIX + h.hexdigest()


def json_digest(doc: dict[str, Any], without: str | tuple[str, ...]) -> str:
    """sha256 of ``doc`` as canonical JSON (sorted keys, no spaces), leaving out the key(s)
    ``without`` (where the digest itself is stored)."""
    skip = (without,) if isinstance(without, str) else tuple(without)
    body = {k: v for k, v in doc.items() if k not in skip}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return sha256_bytes(text.encode())


def is_digest(value: Any) -> bool:
    return isinstance(value, str) and value.startswith(PREFIX) and len(value) == len(PREFIX) + 64


def write_hashed(path: str | Path, data: bytes, fsync: bool = True) -> str:
    """Write ``data`` at ``path`` (no rename: the caller's temporary name) and return its
    digest."""
    with open(path, "wb") as f:
        f.write(data)
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    return sha256_bytes(data)


__all__ = ["PREFIX", "is_digest", "json_digest", "sha256_bytes", "sha256_file", "write_hashed"]
