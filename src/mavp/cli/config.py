"""``--config FILE`` and ``--print-config`` for every command.

A command's resolved configuration is its defaults, updated by the config file (YAML or
JSON, keys as the option names with dashes or underscores), updated by the options given
on the command line. ``--print-config`` prints the resolved configuration as YAML and exits;
otherwise it is saved beside what the command writes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
import yaml


class ConfigError(ValueError):
    pass


def load_config_file(path: str | Path | None) -> dict[str, Any]:
    if path is None:
        return {}
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"cannot parse config file {p}: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a mapping of option names to values")
    return {str(k).replace("-", "_"): v for k, v in data.items()}


def resolve(command: str, defaults: dict[str, Any], given: dict[str, Any], config_file: str | Path | None,
            print_config: bool) -> dict[str, Any]:
    """defaults <- config file <- options given (not None)."""
    from_file = load_config_file(config_file)
    unknown = sorted(set(from_file) - set(defaults))
    if unknown:
        raise ConfigError(f"{config_file}: unknown option(s) for '{command}': {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(defaults))}")
    resolved = dict(defaults)
    resolved.update(from_file)
    resolved.update({k: v for k, v in given.items() if v is not None})
    if print_config:
        typer.echo(yaml.safe_dump({"command": command, **_plain(resolved)}, sort_keys=False), nl=False)
        raise typer.Exit(0)
    return resolved


def save_config(path: str | Path, command: str, resolved: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps({"command": command, **_plain(resolved)}, indent=2))


def _plain(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))
