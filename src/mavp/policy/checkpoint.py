"""Checkpoints without pickle: tensors in safetensors, everything else in JSON.

A checkpoint is a folder ``RUN/checkpoints/step_XXXXXXX/``::

    model.safetensors      model.state_dict()
    ema.safetensors        the EMA of the weights (DP / FM), same keys as model.safetensors
    optimizer.safetensors  optimizer tensors, keyed "state.<param index>.<name>"
    rng.safetensors        torch RNG states (global, and any named torch.Generator)
    state.json             step, run config, normaliser stats, numpy RNG state, and the
                           optimizer's non-tensor structure (param groups, scalar state)

It is written under a temporary name and renamed, so a killed run leaves either the whole
checkpoint or none of it. A damaged file (truncated weights, a broken state.json) is a
``CheckpointError`` naming it.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

CHECKPOINT_SCHEMA = "mavp.policy_checkpoint/1"
CHECKPOINTS = "checkpoints"
# what every reader of state.json uses
STATE_KEYS = ("step", "config", "normalizer", "rng", "optimizer")


class CheckpointError(ValueError):
    """A checkpoint (or run) file that is missing, damaged or not of this format."""


def _damaged(path: Path, why: str) -> CheckpointError:
    return CheckpointError(f"{path}: {why}; the checkpoint is damaged: restore it, or delete "
                           f"{path.parent} to resume from the one before it")


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    try:
        return load_file(path)
    except FileNotFoundError:
        raise _damaged(path, "file is missing") from None
    except Exception as e:  # safetensors' SafetensorError, OSError, a bad header
        raise _damaged(path, f"not a readable safetensors file ({type(e).__name__}: {e})") from None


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
    save_file({k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()},
              tmp / "model.safetensors")
    opt_tensors, opt_structure = flatten_optimizer(optimizer.state_dict())
    save_file(opt_tensors, tmp / "optimizer.safetensors")
    save_file({k: v.contiguous() for k, v in rng_tensors.items()}, tmp / "rng.safetensors")
    for name, tensors in (extra_weights or {}).items():
        if name in ("model", "optimizer", "rng"):
            raise ValueError(f"extra weights may not be called {name!r}")
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()},
                  tmp / f"{name}.safetensors")
    body = {"schema": CHECKPOINT_SCHEMA, "step": step, **state, "optimizer": opt_structure}
    (tmp / "state.json").write_text(json.dumps(body, indent=1))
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
    missing = [k for k in STATE_KEYS if k not in state]
    if missing:
        raise _damaged(path, f"keys {missing} are missing")
    return state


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
    """Tensors of ``<name>.safetensors`` (e.g. "ema"), or None if the checkpoint has none."""
    path = Path(ckpt) / f"{name}.safetensors"
    return _load_tensors(path) if path.is_file() else None


def load_optimizer(ckpt: Path, optimizer: torch.optim.Optimizer, state: dict) -> None:
    path = Path(ckpt) / "optimizer.safetensors"
    tensors = _load_tensors(path)
    try:
        optimizer.load_state_dict(unflatten_optimizer(tensors, state["optimizer"]))
    except (KeyError, ValueError, TypeError) as e:
        raise _damaged(path, f"does not fit the optimizer ({type(e).__name__}: {e})") from None


def load_rng(ckpt: Path) -> dict[str, torch.Tensor]:
    return _load_tensors(Path(ckpt) / "rng.safetensors")
