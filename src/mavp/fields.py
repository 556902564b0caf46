"""A frozen config dataclass from a plain dict (YAML / JSON), every key and type checked.

    build_config(MapConfig, {"pairs_per_episode": 8}, where="map")

``check_fields`` refuses keys that are not fields (listing the valid ones) and values whose
type does not match the field's annotation (``int``, ``float``, ``str``, ``bool``, ``X | None``,
``tuple[int, ...]``, ``list[str]``, ``dict``, ``Literal``), each as a ``FieldError`` naming
``where.field``; the dataclass's own ``__post_init__`` then checks the values' ranges. An int is
a float, a bool is not an int, a list is a tuple.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any


class FieldError(ValueError):
    """A config key that names no field, or a value of the wrong type."""


def check_fields(cls: type, values: Any, where: str) -> dict[str, Any]:
    """``values`` as a dict after checking it against the fields of dataclass ``cls``."""
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise FieldError(f"{where}: must be a mapping of {cls.__name__} fields to values, "
                         f"got {_show(values)}")
    hints = typing.get_type_hints(cls)
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(str(k) for k in values if k not in known)
    if unknown:
        raise FieldError(f"{where}: unknown {cls.__name__} field(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(known))}")
    for name, value in values.items():
        tp = hints.get(name, Any)
        if not type_ok(value, tp):
            raise FieldError(f"{where}.{name}: expected {type_name(tp)}, got {_show(value)}")
    return dict(values)


def build_config(cls: type, values: Any, where: str):
    """``cls(**values)`` after ``check_fields``; a ValueError of its own checks is re-raised
    as a FieldError prefixed with ``where``."""
    checked = check_fields(cls, values, where)
    try:
        return cls(**checked)
    except FieldError:
        raise
    except (TypeError, ValueError) as e:
        raise FieldError(f"{where}: {e}") from None


def type_ok(value: Any, tp: Any) -> bool:
    """Whether ``value`` (from YAML / JSON) fits annotation ``tp``; unknown types pass."""
    if tp is Any or tp is object:
        return True
    if tp is type(None) or tp is None:
        return value is None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        return any(type_ok(value, a) for a in args)
    if origin is typing.Literal:
        return value in args
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin in (tuple, list) or tp in (tuple, list):
        if not isinstance(value, list | tuple):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(type_ok(v, a) for v, a in zip(value, args, strict=True))
        return not args or all(type_ok(v, args[0]) for v in value)
    if origin in (dict, Mapping) or tp in (dict, Mapping):
        return isinstance(value, Mapping)
    return True


def type_name(tp: Any) -> str:
    if tp is type(None) or tp is None:
        return "null"
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Union or origin is types.UnionType:
        return " or ".join(type_name(a) for a in args)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (tuple, list):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return f"a list of {len(args)} ({', '.join(type_name(a) for a in args)})"
        return f"a list of {type_name(args[0])}" if args else "a list"
    if origin is dict:
        return "a mapping"
    return getattr(tp, "__name__", str(tp))


def _show(value: Any) -> str:
    text = repr(value)
    return f"{text if len(text) <= 60 else text[:57] + '...'} ({type(value).__name__})"


__all__ = ["FieldError", "build_config", "check_fields", "type_name", "type_ok"]
