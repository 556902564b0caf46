"""``mavp serve RUN``: the runtime loop behind a websocket, for a robot process to drive.

Registered on the top-level app by ``mavp.cli.main``; the protocol is in ``docs/guide/serving.md``.
"""

from __future__ import annotations

import json
import logging
import secrets
from pathlib import Path

import typer
import yaml

from mavp.cli.config import ConfigError, resolve, save_config


def serve_defaults() -> dict:
    """The defaults of ``mavp serve``: ``ServeConfig``'s and ``TransportConfig``'s, under the
    command's option names."""
    from mavp.serve.assemble import ServeConfig
    from mavp.serve.server import TransportConfig

    s, t = ServeConfig(), TransportConfig()
    return {"run": None, "map": s.map, "host": t.host, "port": t.port, "token": t.token, "allow_remote": t.allow_remote,
            "dry_run": s.dry_run, "pose_source": s.pose_source, "odometry": s.odometry, "localisation": s.localisation,
            "localise_every": s.localise_every, "controller": s.controller, "replan_every": s.replan_every,
            "temporal_ensemble": s.temporal_ensemble, "ensemble_newest": ",".join(s.ensemble_newest) or None,
            "control_hz": s.control_hz,
            "observation_timeout": s.observation_timeout_s, "future_tolerance": s.future_tolerance_s, "seed": s.seed,
            "check_image_sizes": s.image_sizes, "max_speed": s.max_speed_xy, "max_yaw_rate": s.max_yaw_rate,
            "idle_timeout": t.idle_timeout_s, "open_timeout": t.open_timeout_s, "handshake_rate": t.handshake_rate}


def serve_cmd(run: Path = typer.Argument(..., help="training run folder"),
              map: Path = typer.Option(None, "--map", help="map folder (default: the run's)"),
              host: str = typer.Option(None, help="address to bind (default 127.0.0.1: this machine only)"),
              port: int = typer.Option(None, help="TCP port (default 8765; 0: any free port)"),
              token: str = typer.Option(None, envvar="MAVP_SERVE_TOKEN", show_envvar=True,
                                        help="require 'Authorization: Bearer TOKEN' from clients "
                                             "(prefer the environment variable: a command line is visible to ps)"),
              allow_remote: bool = typer.Option(None, "--allow-remote",
                                                help="allow a --host that is not loopback (use with --token)"),
              dry_run: bool = typer.Option(None, "--dry-run",
                                           help="run the loop but command zero base velocity and hold the observed "
                                                "joints; the reply's would_command holds the real command"),
              pose_source: str = typer.Option(None, help="auto | map | odometry | ground-truth (simulation only)"),
              odometry: str = typer.Option(None, help="wheel (the observation's odom_pose) | vo (stereo VO of the "
                                                      "head pair, on the server)"),
              localisation: str = typer.Option(None, help="ongoing | initial"),
              localise_every: int = typer.Option(None, help="control steps between map queries"),
              controller: str = typer.Option(None, help="ff | ff+fb"),
              replan_every: int = typer.Option(None, help="control steps executed per chunk (default ACT 10, "
                                                          "DP/FM their action steps)"),
              temporal_ensemble: bool = typer.Option(None, "--temporal-ensemble", help="query every step, ACT "
                                                                                        "ensembling"),
              ensemble_newest: str = typer.Option(None, help="with --temporal-ensemble: action parts (e.g. base) "
                                                             "taken from the newest chunk, not averaged"),
              control_hz: float = typer.Option(None, help="control rate (default: the run's dataset fps)"),
              observation_timeout: float = typer.Option(None, help="seconds without an observation before the "
                                                                   "base is stopped and the runner reset"),
              future_tolerance: float = typer.Option(None, help="seconds the robot clock may run ahead"),
              max_speed: float = typer.Option(None, help="cap on the commanded base speed, m/s (default 0.5; start "
                                                         "lower on a robot)"),
              max_yaw_rate: float = typer.Option(None, help="cap on the commanded yaw rate, rad/s (default 1.0)"),
              idle_timeout: float = typer.Option(None, help="seconds without any message before a session is "
                                                            "closed, freeing the server for the next robot (5)"),
              open_timeout: float = typer.Option(None, help="seconds a connection has to finish its handshake (3)"),
              handshake_rate: float = typer.Option(None, help="connections let through per second after a burst of "
                                                              "10; 0: no limit (20)"),
              seed: int = typer.Option(None, help="seed of the policy's sampler (DP / FM)"),
              check_image_sizes: bool = typer.Option(None, "--check-image-sizes/--any-image-size",
                                                     help="images must have the sizes of the run's dataset"),
              config: Path = typer.Option(None, "--config", help="YAML/JSON file with option values"),
              print_config: bool = typer.Option(False, "--print-config", help="print the resolved configuration and "
                                                                              "exit")):
    """Serve a trained policy to a robot: observations in, base-velocity and arm commands out."""
    cfg = resolve("serve", serve_defaults(),
                  dict(run=str(run), map=map, host=host, port=port, token=token, allow_remote=allow_remote,
                       dry_run=dry_run, pose_source=pose_source, odometry=odometry, localisation=localisation,
                       localise_every=localise_every, controller=controller, replan_every=replan_every,
                       temporal_ensemble=temporal_ensemble, ensemble_newest=ensemble_newest, control_hz=control_hz,
                       observation_timeout=observation_timeout, future_tolerance=future_tolerance, seed=seed,
                       check_image_sizes=check_image_sizes, max_speed=max_speed, max_yaw_rate=max_yaw_rate,
                       idle_timeout=idle_timeout, open_timeout=open_timeout, handshake_rate=handshake_rate),
                  config, False)
    shown = {**cfg, "token": "***" if cfg["token"] is not None else None}  # the token is never printed or saved
    if print_config:
        typer.echo(yaml.safe_dump({"command": "serve", **json.loads(json.dumps(shown, default=str))},
                                  sort_keys=False), nl=False)
        raise typer.Exit(0)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s mavp serve: %(message)s")
    logging.getLogger("mavp.serve.websockets").setLevel(logging.WARNING)  # not every handshake
    from mavp.serve.assemble import ServeConfig, build_served_policy
    from mavp.serve.server import PolicyServer, TransportConfig, is_loopback

    if not Path(cfg["run"]).is_dir():
        raise ConfigError(f"{cfg['run']} is not a folder (a training run)")
    transport = TransportConfig(host=cfg["host"], port=int(cfg["port"]), token=cfg["token"],
                                allow_remote=bool(cfg["allow_remote"]), idle_timeout_s=float(cfg["idle_timeout"]),
                                open_timeout_s=float(cfg["open_timeout"]),
                                handshake_rate=float(cfg["handshake_rate"]))
    scfg = ServeConfig(pose_source=cfg["pose_source"], odometry=cfg["odometry"],
                       map=None if cfg["map"] is None else str(cfg["map"]),
                       localisation=cfg["localisation"], localise_every=int(cfg["localise_every"]),
                       controller=cfg["controller"],
                       replan_every=None if cfg["replan_every"] is None else int(cfg["replan_every"]),
                       temporal_ensemble=bool(cfg["temporal_ensemble"]), ensemble_newest=cfg["ensemble_newest"] or (),
                       control_hz=None if cfg["control_hz"] is None else float(cfg["control_hz"]),
                       seed=int(cfg["seed"]), dry_run=bool(cfg["dry_run"]),
                       observation_timeout_s=float(cfg["observation_timeout"]),
                       future_tolerance_s=float(cfg["future_tolerance"]), image_sizes=bool(cfg["check_image_sizes"]),
                       max_speed_xy=float(cfg["max_speed"]), max_yaw_rate=float(cfg["max_yaw_rate"]))
    served = build_served_policy(cfg["run"], scfg)
    server = PolicyServer(served, transport)
    save_config(Path(cfg["run"]) / "serve_config.json", "serve", shown)
    if not is_loopback(transport.host):  # TransportConfig refused it without a token
        typer.echo(f"mavp serve: WARNING: serving on {transport.host}, beyond this machine; the token authenticates "
                   "but the connection is not encrypted: anyone on the path can read the token and the commands "
                   "(use a VPN or an SSH tunnel)", err=True)
    if scfg.pose_source == "ground-truth":
        typer.echo("mavp serve: WARNING: --pose-source ground-truth takes the base pose from the client "
                   "(simulation only; a robot has no ground truth)", err=True)
    m = served.metadata
    typer.echo(f"mavp serve: {m['policy']} {m['variant']} from {cfg['run']}, pose source {m['pose_source']}, "
               f"{m['control_hz']:g} Hz, cameras {list(m['observation']['cameras'])}"
               + (", DRY RUN (zero base velocity)" if scfg.dry_run else "")
               + f"; listening on {server.uri}" + (" (token required)" if transport.token else ""), err=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        typer.echo("mavp serve: stopped", err=True)
    finally:
        server.shutdown()


def new_token() -> str:
    """A random token for --token (``python -c 'from mavp.cli.serve import new_token; print(new_token())'``)."""
    return secrets.token_urlsafe(24)


def register(app: typer.Typer) -> None:
    app.command("serve")(serve_cmd)
