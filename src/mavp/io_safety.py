"""Where a command may write: its output folder must be new, empty, or its own earlier output.

No mavp command deletes or rewrites files it did not write. Before any work starts, every
writing command passes its output folder to ``claim_output_dir`` with a test that recognises
its own output by the files it writes for that purpose (its markers: a map's ``meta.json`` of
format ``mavp-map`` or its stage markers, a training run's ``config.json``, a dataset's
``meta/info.json`` and ``meta/mavp/``, ...). A folder that exists, holds anything, and fails
that test is refused with an ``OutputError`` naming it; so is a path that cannot be written
(a read-only folder, a file where a folder should be). Resuming or redoing one's own output is
unaffected.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


class OutputError(ValueError):
    """An output path that a command must not, or cannot, write into."""


def check_writable(path: str | Path) -> Path:
    """``path`` (a folder, existing or to be made) can be created and written; else OutputError."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{p}: is a file, not a folder; choose a folder for the output")
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(f"{p}: cannot be made, {probe} is a file, not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".mavp-write-test-", dir=probe)
    except OSError as e:
        where = "" if probe == p else f" ({probe} is not writable)"
        raise OutputError(f"{p}: cannot write here{where}: {e.strerror or e}") from None
    os.close(fd)
    os.unlink(name)
    return p


def is_empty_dir(path: str | Path) -> bool:
    """Whether ``path`` does not exist or is a folder with nothing in it."""
    p = Path(path)
    return not p.exists() or (p.is_dir() and not any(p.iterdir()))


def claim_output_dir(path: str | Path, owns: Callable[[Path], bool], what: str,
                     hint: str = "choose a new or empty folder") -> Path:
    """Check, before any work, that ``path`` may be written: writable, and new, empty or
    ``owns(path)`` (the command's own earlier output). ``what`` describes that output and
    its markers for the refusal, e.g. "a map (meta.json of format 'mavp-map')"."""
    p = check_writable(path)
    if not is_empty_dir(p) and not owns(p):
        raise OutputError(f"{p}: folder is not empty and holds no {what}; refusing to write into it "
                          f"(mavp never replaces files it did not write): {hint}")
    return p


def require_new_dir(path: str | Path, why: str) -> Path:
    """Check, before any work, that ``path`` is writable and new or empty (for a command that
    makes a whole new folder and never resumes one); ``why`` ends the refusal."""
    p = check_writable(path)
    if not is_empty_dir(p):
        raise OutputError(f"{p}: folder is not empty; {why}")
    return p


def json_field(path: str | Path, key: str) -> Any:
    """``key`` of the JSON object in file ``path``; None where the file is missing or not such
    an object (a marker test, never an error)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return doc.get(key) if isinstance(doc, dict) else None


def has_any(root: Path, names: tuple[str, ...]) -> bool:
    """Whether any of ``names`` (paths relative to ``root``) exists."""
    return any((root / n).exists() for n in names)


__all__ = ["OutputError", "check_writable", "claim_output_dir", "has_any", "is_empty_dir", "json_field",
           "require_new_dir"]
