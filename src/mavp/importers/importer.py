"""``mavp dataset import``: recorded robot data (ROS bags, LeRobot v3) into a mavp dataset.

The dataset is written into a hidden folder beside OUT and renamed to OUT only when every
episode has been imported, so a failed import leaves nothing behind. Its
``meta/mavp/calibration.json`` has the simulator's keys (from the calibration file, after
undistortion), ``meta/mavp/robot.urdf`` is the calibration's URDF, and
``meta/mavp/import.json`` (schema ``mavp.import/1``) holds the per-stream synchronisation
report of every episode; the robot config and calibration files are copied beside them.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mavp.data import features as F
from mavp.data.errors import DatasetError
from mavp.data.meta import Packing
from mavp.data.writer import DatasetWriter
from mavp.importers.config import RobotConfig, load_robot_config
from mavp.importers.episode import RawEpisode, synchronise
from mavp.importers.sync import SyncError
from mavp.robot.calibration import CalibrationError, Rectifier, load_calibration

SCHEMA = "mavp.import/1"


def source_kind(source: Path) -> str:
    """"lerobot" for a LeRobot v3 dataset folder, else "rosbag"."""
    return "lerobot" if (source / "meta" / "info.json").is_file() else "rosbag"


def import_dataset(source: str | Path, config: str | Path | RobotConfig, out: str | Path,
                   task: str | None = None, skip_refused: bool = False, progress: bool = True,
                   packing: Packing | None = None) -> dict[str, Any]:
    """Import every episode of SOURCE into the new dataset OUT; returns the import report.

    ``task``: the task name of every episode (default: the config's, then the source's own,
    then "unknown"); ``skip_refused``: leave out episodes refused by synchronisation (listed
    under "refused") instead of failing the import; ``packing``: how episodes share files
    (default one episode per file)."""
    from tqdm import tqdm

    source, out = Path(source), Path(out)
    cfg = config if isinstance(config, RobotConfig) else load_robot_config(config)
    try:
        calibration = load_calibration(cfg.calibration_path)
    except CalibrationError as e:
        raise DatasetError(str(e)) from None
    missing = [c for c in cfg.cameras if c not in calibration.cameras]
    if missing:
        raise DatasetError(f"{cfg.path}: cameras {missing} have no entry in {calibration.path}")
    if {calibration.stereo_left, calibration.stereo_right} != {F.HEAD_LEFT, F.HEAD_RIGHT}:
        raise DatasetError(f"{calibration.path}: stereo must pair {F.HEAD_LEFT} and {F.HEAD_RIGHT}")
    if not source.exists():
        raise DatasetError(f"{source}: no such file or folder")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DatasetError(f"{out}: exists and is not empty; choose a new folder")
    from mavp.io_safety import check_writable

    check_writable(out)
    if out.exists():
        check_writable(out.parent)  # the import is written beside OUT, then renamed
    kind = source_kind(source)
    episodes = _episodes(kind, source, cfg)
    rectifier = Rectifier(calibration)
    cameras = {c: (rectifier.cameras[c].height, rectifier.cameras[c].width) for c in cfg.cameras}
    calib_json = calibration.dataset_dict({c: rectifier.cameras[c] for c in cfg.cameras}, cfg.control_hz)
    tmp = out.parent / f".{out.name}.importing-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    report: dict[str, Any] = {"schema": SCHEMA, "source": str(source), "source_format": kind, "out": str(out),
                              "config": cfg.to_json(), "episodes": 0, "frames": 0, "per_episode": [], "refused": []}
    try:
        with DatasetWriter(tmp, fps=cfg.control_hz, cameras=cameras, vector_features=F.VECTOR_FEATURES,
                           mavp_meta={"calibration": calib_json}, robot_type=cfg.robot_type, packing=packing,
                           mavp_files={"robot.urdf": calibration.urdf_path, "robot.yaml": cfg.path,
                                       "calibration.yaml": calibration.path}) as writer:
            bar = tqdm(desc=f"import {source.name}", unit="ep", disable=not progress)
            for raw in episodes:
                try:
                    arrays, ep_report = synchronise(raw, cfg, rectifier)
                except SyncError as e:
                    if not skip_refused:
                        raise
                    report["refused"].append({"episode": raw.name, "reason": str(e)})
                    bar.update(1)
                    continue
                name = task or cfg.task or raw.task or "unknown"
                index = writer.add_episode(**arrays, task=name, success=cfg.success,
                                           extra={"import": ep_report})
                ep_report["index"] = index
                report["per_episode"].append(ep_report)
                report["episodes"] += 1
                report["frames"] += ep_report["frames"]
                bar.update(1)
                bar.set_postfix(frames=report["frames"])
                writer.set_mavp_meta("import", report)
            bar.close()
            if report["episodes"] == 0:
                raise DatasetError(f"{source}: no episode was imported"
                                   + (f" ({len(report['refused'])} refused)" if report["refused"] else ""))
            writer.set_mavp_meta("import", report)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report


def _episodes(kind: str, source: Path, cfg: RobotConfig) -> Iterator[RawEpisode]:
    if kind == "lerobot":
        from mavp.importers.lerobot import LeRobotSource

        lr = LeRobotSource(source, cfg)  # validated before anything is written
        return lr.episodes()
    from mavp.importers.rosbag import find_bags, read_bag

    bags = find_bags(source)
    if not bags:
        raise DatasetError(f"{source}: neither a LeRobot dataset (no meta/info.json) nor a ROS bag (a .bag, .mcap "
                           "or .db3 file, a folder with metadata.yaml, or a folder of them)")
    return (read_bag(bag, cfg) for bag in bags)
