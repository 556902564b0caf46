"""Load the versioned simulator parameter file and hash it."""

from __future__ import annotations

import copy
import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

DEFAULT_PARAMS_FILE = "sim_params.yaml"


class SimParamsError(ValueError):
    pass


def _merge(base: dict, override: dict, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for key, value in override.items():
        where = f"{path}.{key}" if path else key
        if key not in out:
            raise SimParamsError(f"unknown simulator parameter {where!r}; see sim_params.yaml for the names")
        if isinstance(out[key], dict):
            if not isinstance(value, dict):
                raise SimParamsError(f"simulator parameter {where!r} must be a mapping")
            out[key] = _merge(out[key], value, where)
        else:
            out[key] = value
    return out


def load_sim_params(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> dict:
    """The default parameters (the packaged ``sim_params.yaml``), optionally replaced by the file
    at ``path``, then updated by nested ``overrides`` (unknown keys are an error)."""
    if path is None:
        text = resources.files("mavp.sim").joinpath(DEFAULT_PARAMS_FILE).read_text()
    else:
        text = Path(path).read_text()
    try:
        params = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SimParamsError(f"cannot parse simulator parameters {path or DEFAULT_PARAMS_FILE}: {exc}") from None
    if not isinstance(params, dict) or "version" not in params:
        raise SimParamsError(f"{path or DEFAULT_PARAMS_FILE} is not a mavp simulator parameter file (no 'version')")
    if overrides:
        params = _merge(params, overrides)
    return params


def params_hash(params: dict) -> str:
    """sha256 of the canonical JSON of the resolved parameters."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":")).encode()
    return "sha256:" + hashlib.sha256(blob).hexdigest()


def without_base_error(params: dict) -> dict:
    """The same simulator with the base error model switched off (a perfect base), for the
    early gate's control experiment."""
    p = copy.deepcopy(params)
    b = p["base"]
    for key in ("gain_sigma", "bias_xy_sigma", "bias_yaw_sigma", "noise_xy_sigma", "noise_yaw_sigma",
                "slip_prob"):
        b[key] = 0.0
    b["latency_steps"] = 0
    return p
