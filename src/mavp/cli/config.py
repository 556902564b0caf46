"""``--config FILE`` and ``--print-config`` for every command.

A command's resolved configuration is its defaults, updated by the config file (YAML or
JSON, keys as the option names with dashes or underscores), updated by the options given
on the command line. ``--print-config`` prints the resolved configuration as YAML and exits;
otherwise it is saved beside what the command writes.

Every value from the file is checked before any work starts, one line naming the file and the
option: its type is that of the option's default (``types`` gives it where the default is None),
a section (a default of ``{}``, e.g. ``map:``) must be a mapping, and ``section`` checks its keys
and types against the config dataclass it builds (``mavp.fields``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
import yaml


class ConfigError(ValueError):
    pass


PackOpt = typer.Option(None, "--pack-mb", help="pack episodes into shared files as LeRobot does: DATA_MB,VIDEO_MB "
                                               "(or one MB for both) per data and per video file; default one "
                                               "episode per file")


def parse_pack_mb(value: str | None):
    """``--pack-mb``: "DATA_MB,VIDEO_MB" or one "MB" for both -> mavp.data.Packing; None -> None
    (a new dataset: one episode per file; a resumed one: the packing it has)."""
    if value is None:
        return None
    from mavp.data import Packing

    parts = [p.strip() for p in str(value).split(",")]
    try:
        sizes = [float(p) for p in parts]
        if len(sizes) not in (1, 2):
            raise ValueError
        return Packing(sizes[0], sizes[-1])
    except ValueError:
        raise ConfigError(f"--pack-mb: expected DATA_MB,VIDEO_MB or one MB for both, positive numbers, "
                          f"got {value!r}") from None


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
            print_config: bool, types: dict[str, type] | None = None) -> dict[str, Any]:
    """defaults <- config file <- options given (not None). ``types``: the type of options whose
    default is None (others take their default's)."""
    from_file = load_config_file(config_file)
    unknown = sorted(set(from_file) - set(defaults))
    if unknown:
        raise ConfigError(f"{config_file}: unknown option(s) for '{command}': {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(defaults))}")
    from_file = {k: _file_value(config_file, k, v, (types or {}).get(k, _kind(defaults[k])))
                 for k, v in from_file.items()}
    resolved = dict(defaults)
    resolved.update(from_file)
    resolved.update({k: v for k, v in given.items() if v is not None})
    if print_config:
        typer.echo(yaml.safe_dump({"command": command, **_plain(resolved)}, sort_keys=False), nl=False)
        raise typer.Exit(0)
    return resolved


def _kind(default: Any) -> type | None:
    return None if default is None else type(default)


def _file_value(config_file, key: str, value: Any, kind: type | None) -> Any:
    """``value`` of option ``key`` from the config file, checked (and converted) to ``kind``."""
    if value is None or kind is None:
        return value

    def bad(expected: str):
        return ConfigError(f"{config_file}: option {key}: expected {expected}, got {value!r}")

    if kind is dict:
        if not isinstance(value, dict):
            raise bad("a mapping (a section of settings)")
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise bad("an integer")
        try:
            return int(value)
        except ValueError:
            raise bad("an integer") from None
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise bad("a number")
        try:
            return float(value)
        except ValueError:
            raise bad("a number") from None
    if kind is str:
        if not isinstance(value, str | int | float) or isinstance(value, bool):
            raise bad("a string")
        return str(value)
    return value


def section(cfg: dict[str, Any], key: str, cls: type, config_file: str | Path | None = None,
            extra: dict[str, Any] | None = None):
    """The ``cls`` config object of section ``key`` of a resolved configuration (``map:``,
    ``localiser:``, ...), ``extra`` fields added; a bad key, type or value is a ConfigError
    naming the file and ``key.field``."""
    from mavp.fields import FieldError, build_config

    values = cfg.get(key) or {}
    if not isinstance(values, dict):
        raise ConfigError(f"{config_file or 'config'}: option {key}: expected a mapping of "
                          f"{cls.__name__} fields, got {values!r}")
    try:
        return build_config(cls, {**values, **(extra or {})}, key)
    except FieldError as e:
        raise ConfigError(f"{config_file}: {e}" if config_file else str(e)) from None


def save_config(path: str | Path, command: str, resolved: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps({"command": command, **_plain(resolved)}, indent=2))


def _plain(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))
