"""Content checksums: the sha256 of a file as it is written, of a JSON document, and the one
comparison every reader makes.

A digest is written ``"sha256:<64 hex>"``. Writers hash the bytes they write (``write_hashed``
returns the digest of exactly what went to disk), readers hash the bytes they read
(``read_verified``), so a flipped byte anywhere is a mismatch naming the file, not a wrong
value further on. A JSON document that records checksums of other files carries one over its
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


class ChecksumError(ValueError):
    """A file or document whose content does not match its recorded sha256, or whose
    checksum is missing where one is required. The message names the file."""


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


def check_digest(path: str | Path, actual: str, expected: Any, hint: str) -> None:
    """Raise ChecksumError naming ``path`` unless ``actual`` == ``expected``; ``hint`` says
    what to do (restore, rebuild, re-record)."""
    if not is_digest(expected):
        raise ChecksumError(f"{path}: its recorded checksum is missing or malformed "
                            f"({expected!r}); {hint}")
    if actual != expected:
        raise ChecksumError(f"{path}: checksum mismatch (sha256 {actual[len(PREFIX):][:12]}..., "
                            f"{expected[len(PREFIX):][:12]}... was recorded when it was written): "
                            f"the file was modified or damaged; {hint}")


def read_verified(path: str | Path, expected: Any, hint: str) -> bytes:
    """The bytes of ``path``, after checking them against ``expected`` (a digest)."""
    data = Path(path).read_bytes()
    check_digest(path, sha256_bytes(data), expected, hint)
    return data


def verify_file(path: str | Path, expected: Any, hint: str) -> None:
    """Hash ``path`` in blocks and check it against ``expected``; a missing file is a
    ChecksumError too."""
    p = Path(path)
    if not p.is_file():
        raise ChecksumError(f"{p}: missing (its checksum is recorded); {hint}")
    check_digest(p, sha256_file(p), expected, hint)


__all__ = ["PREFIX", "ChecksumError", "check_digest", "is_digest", "json_digest", "read_verified",
           "sha256_bytes", "sha256_file", "verify_file", "write_hashed"]
