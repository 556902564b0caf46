"""Real-robot commands: ``mavp dataset import`` and ``mavp calib check``.

Registered on the app by ``register(app, dataset_app)`` (see the end of ``mavp.cli.main``).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
import yaml

from mavp.cli.config import ConfigError, PackOpt, parse_pack_mb


def register(app: typer.Typer, dataset_app: typer.Typer) -> None:
    calib_app = typer.Typer(no_args_is_help=True, help="Check a robot's camera calibration against its kinematics.")
    app.add_typer(calib_app, name="calib")

    @dataset_app.command("import")
    def dataset_import(source: Path = typer.Argument(..., help="ROS bag (.bag, ROS 2 bag folder, .mcap/.db3), a "
                                                               "folder of bags, or a LeRobot v3 dataset"),
                       config: Path = typer.Option(None, "--config", help="robot config ROBOT.yaml "
                                                                          "(see examples/robot/robot.yaml)"),
                       out: Path = typer.Option(None, help="new dataset folder to write"),
                       task: str = typer.Option(None, help="task name of the imported episodes"),
                       skip_refused: bool = typer.Option(False, help="leave out episodes whose streams have "
                                                                     "gaps instead of failing"),
                       as_json: bool = typer.Option(False, "--json", help="print the mavp.import/1 report"),
                       pack_mb: str = PackOpt,
                       print_config: bool = typer.Option(False, "--print-config",
                                                         help="print the resolved robot config and exit")):
        """Convert recorded robot data into a mavp dataset, synchronised to the control rate."""
        if config is None:
            raise ConfigError("--config ROBOT.yaml is required (see examples/robot/robot.yaml)")
        packing = parse_pack_mb(pack_mb)
        from mavp.importers import import_dataset, load_robot_config

        robot = load_robot_config(config)
        if print_config:
            typer.echo(yaml.safe_dump({"command": "dataset import", "source": str(source), "out": str(out),
                                       "task": task, "skip_refused": skip_refused, "pack_mb": pack_mb,
                                       "robot": robot.to_json()},
                                      sort_keys=False), nl=False)
            raise typer.Exit(0)
        if out is None:
            raise ConfigError("--out DATA is required")
        report = import_dataset(source, robot, out, task=task, skip_refused=skip_refused, progress=not as_json,
                               packing=packing)
        if as_json:
            typer.echo(json.dumps(report, indent=2))
            return
        for ep in report["per_episode"]:
            worst = max(ep["streams"].items(), key=lambda kv: kv[1]["max_gap_s"])
            dropped = sum(s["dropped"] for s in ep["streams"].values())
            typer.echo(f"episode {ep['index']}: {ep['frames']} frames from {ep['episode']}; {dropped} dropped "
                       f"messages; largest gap {worst[1]['max_gap_s']:.3f} s in {worst[0]}")
        for r in report["refused"]:
            typer.echo(f"refused: {r['reason']}")
        typer.echo(f"{report['episodes']} episode(s), {report['frames']} frames written to {out}")

    @calib_app.command("check")
    def calib_check_cmd(data: Path = typer.Argument(..., help="dataset (imported or simulated)"),
                        out: Path = typer.Option(None, help="folder for the PNGs and calib_check.json "
                                                            "(default DATA_calib_check)"),
                        episodes: str = typer.Option(None, help="comma-separated episode indices (default all)"),
                        frames: int = typer.Option(4, help="frames drawn per episode"),
                        as_json: bool = typer.Option(False, "--json", help="print the mavp.calib_check/1 report")):
        """Draw the robot model (joint states + calibration + URDF) over the recorded head images."""
        from mavp.eval.segmentation import SimSegmenter
        from mavp.robot.calib_check import calib_check

        chosen = None
        if episodes:
            try:
                chosen = [int(e) for e in episodes.split(",")]
            except ValueError:
                raise ConfigError(f"--episodes {episodes!r}: give comma-separated integers") from None
        out_dir = out or Path(str(data).rstrip("/") + "_calib_check")
        report = calib_check(data, out_dir, episodes=chosen, frames=frames, segmenter=SimSegmenter)
        if as_json:
            typer.echo(json.dumps({k: v for k, v in report.items() if k != "per_image"}, indent=2))
            return
        iou = "" if report["mean_iou"] is None else (f"; IoU with the simulator's robot segmentation mean "
                                                     f"{report['mean_iou']:.3f}, min {report['min_iou']:.3f}")
        typer.echo(f"{report['frames_checked']} images checked{iou}; look at: " + ", ".join(report["images"]))
