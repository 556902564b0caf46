"""The robot config (``ROBOT.yaml``): which recorded streams hold what, for ``mavp dataset import``.

Every signal names exactly one source: ``topic:`` (a ROS bag) or ``feature:`` (a LeRobot
dataset), with ``names:`` picking its components (JointState joint names, a LeRobot feature's
component names, or integer indices) and, where a signal maps onto 0 (open) .. 1 (closed),
``open:`` / ``closed:`` giving the raw values of each component at either end. See
``examples/robot/robot.yaml``, where every field is documented.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mavp.data import features as F
from mavp.data.errors import DatasetError

SCHEMA = "mavp.robot/1"
# signal -> number of components it must have (None: fixed by the message type)
STATE_SIGNALS = {"left_arm": 7, "right_arm": 7, "gripper": 2, "torso": 2}
ACTION_SIGNALS = {"arm": 14, "gripper": 2, "torso": 2}


class RobotConfigError(DatasetError, ValueError):
    """The robot config is missing, unreadable or inconsistent; the message names the file and field."""


@dataclass(frozen=True)
class Signal:
    """One recorded signal. ``kind``: "topic" or "feature"; ``names``: components (str or
    int), empty for a message type with fixed components (Odometry, Twist); ``open`` /
    ``closed``: raw values mapped to 0 and 1 (None: values kept as they are); ``max_gap_s``:
    this signal's own gap threshold (None: the config's)."""

    key: str  # where it sits in the config, e.g. "state.left_arm"
    kind: str
    source: str
    names: tuple[str | int, ...] = ()
    open: tuple[float, ...] | None = None
    closed: tuple[float, ...] | None = None
    max_gap_s: float | None = None

    def describe(self) -> str:
        return f"{self.key} ({self.kind} {self.source})"


@dataclass(frozen=True)
class RobotConfig:
    path: Path
    calibration_path: Path
    control_hz: float
    max_gap_s: float
    robot_type: str
    task: str | None
    success: bool
    clock: str  # "header" | "receive": which bag time stamps a message
    cameras: dict[str, Signal]
    state: dict[str, Signal]
    odometry: Signal
    base_velocity: Signal
    action: dict[str, Signal] = field(default_factory=dict)

    def signals(self) -> list[Signal]:
        return [*self.cameras.values(), *self.state.values(), self.odometry, self.base_velocity,
                *self.action.values()]

    def gap_threshold(self, signal: Signal) -> float:
        return self.max_gap_s if signal.max_gap_s is None else signal.max_gap_s

    def to_json(self) -> dict[str, Any]:
        def sig(s: Signal) -> dict[str, Any]:
            d: dict[str, Any] = {s.kind: s.source}
            if s.names:
                d["names"] = list(s.names)
            if s.open is not None:
                d["open"], d["closed"] = list(s.open), list(s.closed or ())
            if s.max_gap_s is not None:
                d["max_gap_s"] = s.max_gap_s
            return d

        return {"schema": SCHEMA, "path": str(self.path), "calibration": str(self.calibration_path),
                "control_hz": self.control_hz, "max_gap_s": self.max_gap_s, "robot_type": self.robot_type,
                "task": self.task, "success": self.success, "clock": self.clock,
                "cameras": {k: sig(s) for k, s in self.cameras.items()},
                "state": {k: sig(s) for k, s in self.state.items()}, "odometry": sig(self.odometry),
                "base_velocity": sig(self.base_velocity), "action": {k: sig(s) for k, s in self.action.items()}}


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate ``ROBOT.yaml``; RobotConfigError names the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise RobotConfigError(f"{path}: robot config file does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise RobotConfigError(f"{path}: not valid YAML ({e})") from None

    def error(key: str, message: str) -> RobotConfigError:
        return RobotConfigError(f"{path}: {key} {message}")

    if not isinstance(data, dict):
        raise RobotConfigError(f"{path}: must hold a mapping (see examples/robot/robot.yaml)")
    if data.get("schema", SCHEMA) != SCHEMA:
        raise error("schema", f"is {data.get('schema')!r}; this mavp reads {SCHEMA!r}")
    calib = data.get("calibration")
    if not isinstance(calib, str) or not calib:
        raise error("calibration", "must name the calibration file (relative to this file)")
    calibration_path = (path.parent / calib).resolve()
    if not calibration_path.is_file():
        raise error("calibration", f"{calibration_path} does not exist")
    hz = _number(data, "control_hz", None, error)
    gap = _number(data, "max_gap_s", 0.5, error)
    if gap < 1.0 / hz:
        raise error("max_gap_s", f"({gap} s) is shorter than one control period ({1 / hz:.3f} s)")
    clock = data.get("clock", "header")
    if clock not in ("header", "receive"):
        raise error("clock", f"is {clock!r}; use 'header' (message stamps) or 'receive' (bag record times)")
    task = data.get("task")
    if task is not None and (not isinstance(task, str) or not task.strip()):
        raise error("task", f"must be a task name, got {task!r}")
    success = data.get("success", True)
    if not isinstance(success, bool):
        raise error("success", f"must be true or false, got {success!r}")

    cams = data.get("cameras")
    if not isinstance(cams, dict) or not cams:
        raise error("cameras", "must map camera names (head_left, head_right, ...) to their sources")
    unknown = [c for c in cams if c not in F.CAMERAS]
    if unknown:
        raise error("cameras", f"names {unknown}; mavp cameras are {list(F.CAMERAS)}")
    for needed in (F.HEAD_LEFT, F.HEAD_RIGHT):
        if needed not in cams:
            raise error("cameras", f"has no {needed!r} (mapping and localisation need the head stereo pair)")
    cameras = {c: _signal(f"cameras.{c}", s, error, dim=None) for c, s in cams.items()}

    state_raw = data.get("state")
    if not isinstance(state_raw, dict):
        raise error("state", f"must map {list(STATE_SIGNALS)} to their sources")
    state = {}
    for name, dim in STATE_SIGNALS.items():
        if name not in state_raw:
            raise error(f"state.{name}", "is missing")
        state[name] = _signal(f"state.{name}", state_raw[name], error, dim=dim)
    extra = sorted(set(state_raw) - set(STATE_SIGNALS))
    if extra:
        raise error("state", f"has unknown entries {extra}; use {list(STATE_SIGNALS)}")
    if "odometry" not in data or "base_velocity" not in data:
        raise error("odometry / base_velocity", "are both required")
    odometry = _signal("odometry", data["odometry"], error, dim=3, names_optional=True)
    base_velocity = _signal("base_velocity", data["base_velocity"], error, dim=3, names_optional=True)
    action_raw = data.get("action") or {}
    if not isinstance(action_raw, dict):
        raise error("action", "must be a mapping")
    extra = sorted(set(action_raw) - set(ACTION_SIGNALS))
    if extra:
        raise error("action", f"has unknown entries {extra}; use {list(ACTION_SIGNALS)}")
    action = {name: _signal(f"action.{name}", s, error, dim=ACTION_SIGNALS[name]) for name, s in action_raw.items()}
    known = {"schema", "calibration", "control_hz", "max_gap_s", "clock", "task", "success", "robot_type",
             "cameras", "state", "odometry", "base_velocity", "action"}
    extra = sorted(set(data) - known)
    if extra:
        raise error("", f"has unknown fields {extra}")
    return RobotConfig(path=path, calibration_path=calibration_path, control_hz=hz, max_gap_s=gap,
                       robot_type=str(data.get("robot_type", "real_robot")), task=task, success=success,
                       clock=clock, cameras=cameras, state=state, odometry=odometry, base_velocity=base_velocity,
                       action=action)


def _number(data: dict, key: str, default: float | None, error) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise error(key, f"must be a positive number, got {value!r}")
    return float(value)


def _signal(key: str, raw: Any, error, dim: int | None, names_optional: bool = False) -> Signal:
    if not isinstance(raw, dict):
        raise error(key, "must be a mapping with topic: or feature:")
    given = [k for k in ("topic", "feature") if k in raw]
    if len(given) != 1:
        raise error(key, "must name exactly one source: topic: (ROS bag) or feature: (LeRobot dataset)")
    kind = given[0]
    source = raw[kind]
    if not isinstance(source, str) or not source:
        raise error(f"{key}.{kind}", f"must be a non-empty string, got {source!r}")
    names = raw.get("names")
    if names is None:
        if dim is not None and not names_optional:
            raise error(f"{key}.names", f"is required: the {dim} component names (or indices) in the source")
        names = []
    if not isinstance(names, list) or not all(isinstance(n, str | int) and not isinstance(n, bool) for n in names):
        raise error(f"{key}.names", f"must be a list of component names or indices, got {names!r}")
    if dim is not None and names and len(names) != dim:
        raise error(f"{key}.names", f"lists {len(names)} components; {key} has {dim}")
    open_, closed = raw.get("open"), raw.get("closed")
    if (open_ is None) != (closed is None):
        raise error(key, "needs both open: and closed: (raw values at 0 and 1), or neither")
    if open_ is not None:
        n = len(names) or dim or 1
        for k, v in (("open", open_), ("closed", closed)):
            if not isinstance(v, list) or len(v) != n or not all(isinstance(x, int | float) for x in v):
                raise error(f"{key}.{k}", f"must list {n} numbers, got {v!r}")
        if any(a == b for a, b in zip(open_, closed, strict=True)):
            raise error(key, "open and closed must differ for every component")
        open_, closed = tuple(map(float, open_)), tuple(map(float, closed))
    gap = raw.get("max_gap_s")
    if gap is not None and (isinstance(gap, bool) or not isinstance(gap, int | float) or gap <= 0):
        raise error(f"{key}.max_gap_s", f"must be a positive number, got {gap!r}")
    unknown = sorted(set(raw) - {"topic", "feature", "names", "open", "closed", "max_gap_s"})
    if unknown:
        raise error(key, f"has unknown fields {unknown}")
    return Signal(key=key, kind=kind, source=source, names=tuple(names), open=open_, closed=closed,
                  max_gap_s=None if gap is None else float(gap))
