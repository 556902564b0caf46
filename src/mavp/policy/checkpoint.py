"""Checkpoints without pickle: tensors in safetensors, everything else in JSON.

A checkpoint is a folder ``RUN/checkpoints/step_XXXXXXX/``::

    model.safetensors      model.state_dict()
    ema.safetensors        the EMA of the weights (DP / FM), same keys as model.safetensors
    optimizer.safetensors  optimizer tensors, keyed "state.<param index>.<name>"
    rng.safetensors        torch RNG states (global, and any named torch.Generator)
    state.json             step, run config, normaliser stats, numpy RNG state, and the
                           optimizer's non-tensor structure (param groups, scalar state)

It is written under a temporary name and renamed, so a killed run leaves either the whole
checkpoint or none of it. ``state.json`` records the sha256 of every tensor file, computed from
the bytes as they are written (``checksums``: file name -> "sha256:..."), and one over its own
content (``state_sha256``: everything but that key); every reader checks them. A damaged or
modified file (truncated weights, a flipped byte, an edited state.json), a tensor file that is
not listed, and a state.json without checksums are each a ``CheckpointError`` naming the file.
A checkpoint written before mavp recorded checksums is refused with the command that records
them for files one trusts (``stamp_checkpoint``, ``mavp policy verify RUN --stamp``).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch
from safetensors.torch import load as load_bytes
from safetensors.torch import save as save_bytes

from mavp.integrity import json_digest, sha256_bytes, sha256_file, write_hashed

CHECKPOINT_SCHEMA = "mavp.policy_checkpoint/1"
CHECKPOINTS = "checkpoints"
# what every reader of state.json uses
STATE_KEYS = ("step", "config", "normalizer", "rng", "optimizer")
CHECKSUMS = "checksums"          # state.json: tensor file name -> sha256 of its bytes
STATE_DIGEST = "state_sha256"    # state.json: sha256 of its own content but this key


class CheckpointError(ValueError):
    """A checkpoint (or run) file that is missing, damaged or not of this format."""


def _damaged(path: Path, why: str) -> CheckpointError:
    return CheckpointError(f"{path}: {why}; the checkpoint is damaged: restore it, or delete "
                           f"{path.parent} to resume from the one before it")


def _stamp_hint(ckpt: Path) -> str:
    run = ckpt.parent.parent
    return (f"it was written before mavp recorded checksums: if you trust its files, record them "
            f"with 'mavp policy verify {run} --stamp', else retrain")


def _expected_digest(path: Path) -> str:
    """The sha256 that the checkpoint's state.json records for tensor file ``path``."""
    checksums = read_state(path.parent)[CHECKSUMS]
    if path.name not in checksums:
        raise _damaged(path, "file is not listed in state.json's checksums")
    return checksums[path.name]


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    expected = _expected_digest(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise _damaged(path, "file is missing") from None
    if sha256_bytes(data) != expected:
        raise _damaged(path, "checksum mismatch with state.json (the file was modified or "
                             "damaged after it was written)")
    try:
        return load_bytes(data)
    except Exception as e:  # safetensors' SafetensorError, a bad header
        raise _damaged(path, f"not a readable safetensors file ({type(e).__name__}: {e})") from None


def _save_tensors(tensors: dict[str, torch.Tensor], path: Path) -> str:
    """Write ``tensors`` as safetensors at ``path``; the sha256 of the bytes written."""
    return write_hashed(path, save_bytes(tensors), fsync=False)


def flatten_optimizer(state_dict: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """optimizer.state_dict() -> (tensors, JSON structure); ``unflatten_optimizer`` inverts."""
    tensors, scalars = {}, {}
    for idx, per_param in state_dict["state"].items():
        for name, value in per_param.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{idx}.{name}"] = value.detach().contiguous().cpu()
            else:
                scalars[f"{idx}.{name}"] = value
    groups = [{k: list(v) if isinstance(v, tuple) else v for k, v in g.items()}
              for g in state_dict["param_groups"]]
    return tensors, {"param_groups": groups, "scalars": scalars}


def unflatten_optimizer(tensors: dict[str, torch.Tensor], structure: dict) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        _, idx, name = key.split(".", 2)
        state.setdefault(int(idx), {})[name] = value
    for key, value in structure["scalars"].items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    groups = [{k: tuple(v) if k == "betas" else v for k, v in g.items()}
              for g in structure["param_groups"]]
    return {"state": state, "param_groups": groups}


def save_checkpoint(run_dir: Path, step: int, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer, state: dict,
                    rng_tensors: dict[str, torch.Tensor], keep: int = 2,
                    extra_weights: dict[str, dict[str, torch.Tensor]] | None = None) -> Path:
    """Write checkpoint ``step`` atomically; keep the newest ``keep`` (0 keeps all).

    ``extra_weights``: more tensor files, name -> tensors, written as ``<name>.safetensors``
    (``{"ema": ema.state_dict()}``)."""
    root = Path(run_dir) / CHECKPOINTS
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"step_{step:07d}"
    tmp = root / f".tmp_step_{step:07d}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    checksums = {"model.safetensors": _save_tensors(
        {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()},
        tmp / "model.safetensors")}
    opt_tensors, opt_structure = flatten_optimizer(optimizer.state_dict())
    checksums["optimizer.safetensors"] = _save_tensors(opt_tensors, tmp / "optimizer.safetensors")
    checksums["rng.safetensors"] = _save_tensors({k: v.contiguous() for k, v in rng_tensors.items()},
                                                 tmp / "rng.safetensors")
    for name, tensors in (extra_weights or {}).items():
        if name in ("model", "optimizer", "rng"):
            raise ValueError(f"extra weights may not be called {name!r}")
        checksums[f"{name}.safetensors"] = _save_tensors(
            {k: v.detach().contiguous().cpu() for k, v in tensors.items()}, tmp / f"{name}.safetensors")
    body = {"schema": CHECKPOINT_SCHEMA, "step": step, **state, "optimizer": opt_structure,
            CHECKSUMS: checksums}
    _write_state(tmp / "state.json", body)
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    if keep > 0:
        for old in list_checkpoints(run_dir)[:-keep]:
            shutil.rmtree(old)
    return final


def list_checkpoints(run_dir: Path) -> list[Path]:
    """Finished checkpoints of a run, oldest first."""
    root = Path(run_dir) / CHECKPOINTS
    if not root.is_dir():
        return []
    return sorted(p for p in root.glob("step_*") if (p / "state.json").is_file())


def latest_checkpoint(run_dir: Path) -> Path | None:
    found = list_checkpoints(run_dir)
    return found[-1] if found else None


def _write_state(path: Path, body: dict) -> None:
    body = json.loads(json.dumps(body))   # the digest is of what a reader will parse
    body[STATE_DIGEST] = json_digest(body, STATE_DIGEST)
    path.write_text(json.dumps(body, indent=1))


def read_state(ckpt: Path) -> dict:
    path = Path(ckpt) / "state.json"
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise _damaged(path, "file is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise _damaged(path, f"not readable JSON ({e})") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA:
        schema = state.get("schema") if isinstance(state, dict) else None
        raise CheckpointError(f"{ckpt}: not a mavp policy checkpoint (schema {schema!r})")
    if CHECKSUMS not in state and STATE_DIGEST not in state:
        raise CheckpointError(f"{path}: records no checksums; {_stamp_hint(Path(ckpt))}")
    missing = [k for k in (*STATE_KEYS, CHECKSUMS, STATE_DIGEST) if k not in state]
    if missing:
        raise _damaged(path, f"keys {missing} are missing")
    if state[STATE_DIGEST] != json_digest(state, STATE_DIGEST):
        raise _damaged(path, f"its content does not match its {STATE_DIGEST} (the file was "
                             "edited or damaged after it was written)")
    return state


def verify_checkpoint(ckpt: Path) -> list[str]:
    """Check state.json and every tensor file of ``ckpt`` against their checksums (raises
    CheckpointError naming the first bad file); the files checked."""
    ckpt = Path(ckpt)
    checksums = read_state(ckpt)[CHECKSUMS]
    unlisted = sorted(p.name for p in ckpt.glob("*.safetensors") if p.name not in checksums)
    if unlisted:
        raise _damaged(ckpt / unlisted[0], "file is not listed in state.json's checksums")
    for name in checksums:
        path = ckpt / name
        if not path.is_file():
            raise _damaged(path, "file is missing (listed in state.json's checksums)")
        if sha256_file(path) != checksums[name]:
            raise _damaged(path, "checksum mismatch with state.json (the file was modified or "
                                 "damaged after it was written)")
    return ["state.json", *checksums]


def stamp_checkpoint(ckpt: Path) -> bool:
    """Record checksums in a checkpoint written before mavp recorded them, trusting its files
    as they are now; False (nothing written) where it has them already."""
    ckpt = Path(ckpt)
    path = ckpt / "state.json"
    try:
        state = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise _damaged(path, f"not readable JSON ({e})") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA:
        raise CheckpointError(f"{ckpt}: not a mavp policy checkpoint")
    if CHECKSUMS in state or STATE_DIGEST in state:
        return False
    state[CHECKSUMS] = {p.name: sha256_file(p) for p in sorted(ckpt.glob("*.safetensors"))}
    tmp = path.with_name(f".state.json.tmp-{os.getpid()}")
    _write_state(tmp, state)
    tmp.replace(path)
    return True


def load_model(ckpt: Path, model: torch.nn.Module) -> None:
    path = Path(ckpt) / "model.safetensors"
    load_into(model, _load_tensors(path), path)


def load_into(model: torch.nn.Module, weights: dict[str, torch.Tensor], path: Path) -> None:
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as e:  # missing / unexpected keys, wrong shapes
        first = str(e).strip().splitlines()[0]
        raise _damaged(path, f"does not fit the run's model ({first})") from None


def load_weights(ckpt: Path, name: str) -> dict[str, torch.Tensor] | None:
    """Tensors of ``<name>.safetensors`` (e.g. "ema"), or None if the checkpoint has none (a
    file its state.json lists is never "none": missing, it is an error)."""
    path = Path(ckpt) / f"{name}.safetensors"
    listed = path.name in read_state(ckpt)[CHECKSUMS]
    return _load_tensors(path) if path.is_file() or listed else None


def load_optimizer(ckpt: Path, optimizer: torch.optim.Optimizer, state: dict) -> None:
    path = Path(ckpt) / "optimizer.safetensors"
    tensors = _load_tensors(path)
    try:
        optimizer.load_state_dict(unflatten_optimizer(tensors, state["optimizer"]))
    except (KeyError, ValueError, TypeError) as e:
        raise _damaged(path, f"does not fit the optimizer ({type(e).__name__}: {e})") from None


def load_rng(ckpt: Path) -> dict[str, torch.Tensor]:
    return _load_tensors(Path(ckpt) / "rng.safetensors")
