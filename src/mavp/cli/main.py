"""The ``mavp`` command. Every command takes ``--config FILE`` and ``--print-config``.

A bad option, config value or output path is one line, ``mavp: error: ...``, naming it, before
any work starts (exit 2); so is any other error, without a traceback unless ``--debug``
(anywhere on the command line, or MAVP_DEBUG=1). Ctrl-C keeps the finished work (exit 130).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import typer

from mavp.cli.config import ConfigError, PackOpt, parse_pack_mb, resolve, save_config, section

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="MAVP: map-aware visuomotor policies for mobile manipulation.")
sim_app = typer.Typer(no_args_is_help=True, help="The MuJoCo simulation: record demonstrations, render tasks.")
dataset_app = typer.Typer(no_args_is_help=True, help="Inspect and verify episode datasets.")
bench_app = typer.Typer(no_args_is_help=True, help="The paper's experiments.")
map_app = typer.Typer(no_args_is_help=True, help="Build and inspect shared static maps (Sec. III-A).")
policy_app = typer.Typer(no_args_is_help=True, help="Policy tools: pretrain a frozen image encoder, verify a run's "
                                                   "checksums.")
app.add_typer(map_app, name="map")
app.add_typer(policy_app, name="policy")
app.add_typer(sim_app, name="sim")
app.add_typer(dataset_app, name="dataset")
app.add_typer(bench_app, name="bench")

ConfigOpt = typer.Option(None, "--config", help="YAML/JSON file with option values")
PrintOpt = typer.Option(False, "--print-config", help="print the resolved configuration and exit")
SkipUnreadableOpt = typer.Option(None, "--skip-unreadable",
                                 help="leave out episodes whose files are missing or damaged (listed on stderr) "
                                      "instead of refusing")


@app.callback()
def _global_options(debug: bool = typer.Option(False, "--debug", help="show the traceback of an error (also "
                                                                      "accepted after the command)")):
    """MAVP: map-aware visuomotor policies for mobile manipulation."""


def _emit(result: dict, as_json: bool, human: str | None = None) -> None:
    if as_json:
        typer.echo(json.dumps(result, indent=2))
    else:
        typer.echo(human if human is not None else json.dumps(result, indent=2))


def _save_dataset_config(root, name: str, command: str, cfg: dict) -> None:
    """The command's resolved options as DATA/meta/mavp/NAME, its checksum recorded with the dataset's."""
    from mavp.data.checksums import record_file

    path = Path(root) / "meta" / "mavp" / name
    save_config(path, command, cfg)
    record_file(root, path)


# ------------------------------------------------------------------------------ sim
@sim_app.command("record")
def sim_record(task: str = typer.Option(None, help="task name"),
               episodes: int = typer.Option(None, help="number of demonstrations"),
               out: Path = typer.Option(None, help="dataset folder to write"),
               seed: int = typer.Option(None, help="episode k uses seed SEED + k"),
               workers: int = typer.Option(None, help="simulation processes (default: 2)"),
               resume: bool = typer.Option(None, help="continue an interrupted recording in OUT"),
               base_error: bool = typer.Option(None, help="--no-base-error: a perfect base (control experiment)"),
               sim_params: Path = typer.Option(None, help="simulator parameter file (default: packaged)"),
               pack_mb: str = PackOpt,
               config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Record scripted demonstrations of TASK into a LeRobot v3 dataset."""
    cfg = resolve("sim record", {"task": "disassemble_and_deliver", "episodes": 20, "out": None, "seed": 0,
                                 "workers": 0, "resume": False, "base_error": True, "sim_params": None,
                                 "pack_mb": None},
                  dict(task=task, episodes=episodes, out=out, seed=seed, workers=workers, resume=resume,
                       base_error=base_error, sim_params=sim_params, pack_mb=pack_mb), config, print_config,
                  types={"pack_mb": str})
    if cfg["out"] is None:
        raise ConfigError("--out DATA is required")
    if int(cfg["episodes"]) < 1:
        raise ConfigError(f"--episodes must be >= 1, got {cfg['episodes']}")
    if int(cfg["workers"]) < 0:
        raise ConfigError(f"--workers must be >= 0 (0: the default, 2), got {cfg['workers']}")
    packing = parse_pack_mb(cfg["pack_mb"])
    from mavp.sim.params import load_sim_params, without_base_error
    from mavp.sim.record import record_dataset

    params = load_sim_params(cfg["sim_params"])
    if not cfg["base_error"]:
        params = without_base_error(params)
    record_dataset(cfg["task"], int(cfg["episodes"]), cfg["out"], seed=int(cfg["seed"]), params=params,
                   workers=int(cfg["workers"]) or None, resume=bool(cfg["resume"]), packing=packing)
    _save_dataset_config(cfg["out"], "record_config.json", "sim record", cfg)
    from mavp.data import dataset_info, format_dataset_info

    typer.echo(format_dataset_info(dataset_info(cfg["out"])))


@sim_app.command("render")
def sim_render(task: str = typer.Option(None), out: Path = typer.Option(None, help="FILE.mp4 or FILE.png"),
               seed: int = typer.Option(None), config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Render one scripted demonstration of TASK as a video or an image strip."""
    cfg = resolve("sim render", {"task": "disassemble_and_deliver", "out": None, "seed": 0},
                  dict(task=task, out=out, seed=seed), config, print_config)
    if cfg["out"] is None:
        raise ConfigError("--out FILE.mp4|FILE.png is required")
    from mavp.io_safety import check_writable

    if Path(cfg["out"]).is_dir():
        raise ConfigError(f"--out {cfg['out']}: is a folder; give a file name FILE.mp4 or FILE.png")
    check_writable(Path(cfg["out"]).parent)
    from mavp.sim.render import render_demonstration

    typer.echo(json.dumps(render_demonstration(cfg["task"], cfg["out"], seed=int(cfg["seed"]))))


@sim_app.command("tasks")
def sim_tasks():
    """List the simulated tasks and their steps."""
    from mavp.sim.tasks import available_tasks, get_task

    for name in available_tasks():
        t = get_task(name)
        typer.echo(f"{name}: {t.description}")
        for s in t.steps:
            tau = f"tau {100 * s.tolerance_m:.1f} cm, {s.tolerance_deg:.0f} deg"
            typer.echo(f"    {s.name:14s} {s.description}  ({tau})")


# ------------------------------------------------------------------------------ dataset
@dataset_app.command("info")
def dataset_info_cmd(data: Path = typer.Argument(..., help="dataset folder"),
                     as_json: bool = typer.Option(False, "--json", help="print mavp.dataset_info/1 JSON"),
                     config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Summarise a dataset (also one that is still being recorded)."""
    resolve("dataset info", {"data": None, "json": False}, dict(data=str(data), json=as_json), config, print_config)
    from mavp.data import dataset_info, format_dataset_info

    info = dataset_info(data)
    _emit(info, as_json, format_dataset_info(info))


# ------------------------------------------------------------------------------ map
@map_app.command("build")
def map_build(data: Path = typer.Argument(..., help="recorded dataset"),
              out: Path = typer.Option(None, help="map folder to write"),
              variant: str = typer.Option(None, help="full | no-arm-mask | temporal-only | no-temporal | nn-matching"),
              skip_unreadable: bool = SkipUnreadableOpt,
              config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Build the shared static map of a task's scene from its demonstrations. Map settings go
    under `map:` in --config (the fields of mavp.mapping.MapConfig)."""
    cfg = resolve("map build", {"data": None, "out": None, "variant": "full", "skip_unreadable": False, "map": {}},
                  dict(data=str(data), out=out, variant=variant, skip_unreadable=skip_unreadable), config,
                  print_config)
    if cfg["out"] is None:
        raise ConfigError("--out MAP is required")
    import mavp.mapping as mapping

    map_cfg = section(cfg, "map", mapping.MapConfig, config)
    mapping.get_variant(cfg["variant"])
    path = mapping.build_map(cfg["data"], cfg["out"], variant=cfg["variant"], config=map_cfg,
                             skip_unreadable=bool(cfg["skip_unreadable"]))
    save_config(Path(path) / "build_command.json", "map build", cfg)
    q = mapping.load_map(path).meta["quality"]
    typer.echo(f"map written to {path}: complete={q['complete']}, {q['registered_images']}/{q['selected_images']} "
               f"images registered, {q['points']} points ({q.get('moving_landmarks_removed', 0)} on moving things "
               f"removed), reprojection {q['mean_reprojection_error_px']:.2f} px")
    failed = [name for name, check in q["checks"].items() if not check["passed"]]
    if failed:
        typer.echo("failed checks: " + ", ".join(
            f"{n} ({q['checks'][n]['value']:.3g} against {q['checks'][n]['threshold']:.3g})" for n in failed))


@map_app.command("show")
def map_show(map_dir: Path = typer.Argument(..., help="map folder"),
             out: Path = typer.Option(None, help="output folder"),
             config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Top-down plot of points and reference cameras, a mask overlay strip, a rerun recording."""
    cfg = resolve("map show", {"map_dir": None, "out": None}, dict(map_dir=str(map_dir), out=out), config, print_config)
    import mavp.mapping as mapping

    files = mapping.show_map(cfg["map_dir"], cfg["out"] or Path(cfg["map_dir"]) / "show")
    for f in files:
        typer.echo(str(f))


@map_app.command("evaluate")
def map_evaluate(map_dir: Path = typer.Argument(..., help="map folder"),
                 query_data: Path = typer.Argument(..., help="dataset with held-out episodes (not used by the map)"),
                 queries: int = typer.Option(None, help="stereo pairs to sample (default 100)"),
                 seed: int = typer.Option(None, help="sampling seed (default 0)"),
                 out: Path = typer.Option(None, help="folder for map_eval.json"),
                 wrong_scene: Path = typer.Option(None, help="dataset of another scene: its queries must be rejected"),
                 threads: int = typer.Option(None, help="OpenCV threads (default 1: the runtime's one core)"),
                 moving_masks: str = typer.Option(None, help="mask moving regions at query time from earlier "
                                                  "frames: off | stereo-flow | auto (default: the localiser "
                                                  "config's; auto: on for a map that removed many moving "
                                                  "landmarks)"),
                 as_json: bool = typer.Option(False, "--json", help="print mavp.map_eval/1 JSON"),
                 config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Localise held-out stereo queries in a map (Table IV: consistent and deployable pairs; on
    simulated data, errors against ground truth). Localiser settings go under `localiser:` in
    --config (the fields of mavp.localisation.LocaliserConfig)."""
    cfg = resolve("map evaluate", {"map_dir": None, "query_data": None, "queries": 100, "seed": 0, "out": None,
                                   "wrong_scene": None, "threads": 1, "json": False, "moving_masks": None,
                                   "localiser": {}},
                  dict(map_dir=str(map_dir), query_data=str(query_data), queries=queries, seed=seed, out=out,
                       wrong_scene=wrong_scene, threads=threads, json=as_json, moving_masks=moving_masks), config,
                  print_config)
    from mavp.localisation import LocaliserConfig, evaluate_localisation

    localiser = section(cfg, "localiser", LocaliserConfig, config,
                        extra={} if cfg["moving_masks"] is None else {"moving_masks": cfg["moving_masks"]})
    if int(cfg["queries"]) < 1:
        raise ConfigError(f"--queries must be >= 1, got {cfg['queries']}")
    if cfg["out"] is not None:
        from mavp.io_safety import claim_output_dir, has_any

        claim_output_dir(cfg["out"], lambda p: has_any(p, ("map_eval.json", "map_evaluate_config.json")),
                         "map evaluation (map_eval.json, map_evaluate_config.json)")
    import cv2

    cv2.setNumThreads(int(cfg["threads"]))
    result = evaluate_localisation(cfg["map_dir"], cfg["query_data"], int(cfg["queries"]), int(cfg["seed"]),
                                   localiser, wrong_scene=cfg["wrong_scene"], progress=not cfg["json"])
    if cfg["out"] is not None:
        out_dir = Path(cfg["out"])
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "map_eval.json").write_text(json.dumps(result, indent=2))
        save_config(out_dir / "map_evaluate_config.json", "map evaluate", cfg)
    summary = {k: v for k, v in result.items() if k != "per_query"}

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    human = (f"{result['queries']} queries: left {result['localised_left']}, right {result['localised_right']}, "
             f"consistent {result['consistent_pairs']} ({100 * result['consistent_fraction']:.1f}%), deployable "
             f"{result['deployable_pairs']} (map complete: {result['map_complete']})\n"
             f"error median {f(result['median_position_error_cm'], '.2f')} cm / "
             f"{f(result['median_yaw_error_deg'], '.3f')} deg, p95 {f(result['p95_position_error_cm'], '.2f')} cm / "
             f"{f(result['p95_yaw_error_deg'], '.3f')} deg; latency p50 "
             f"{f(result['latency_ms_per_stereo_query']['p50'], '.0f')} ms per stereo query")
    if "wrong_scene" in result:
        w = result["wrong_scene"]
        human += f"\nwrong scene: {w['accepted']}/{w['queries']} accepted ({100 * w['accepted_fraction']:.1f}%)"
    _emit(summary if as_json else result, as_json, human)


# ------------------------------------------------------------------------------ relabel
@app.command("relabel")
def relabel(data: Path = typer.Argument(..., help="recorded dataset"),
            out: Path = typer.Option(None, help="relabelled dataset folder"),
            map: Path = typer.Option(None, "--map", help="map folder (map localisation)"),
            ground_truth: bool = typer.Option(None, help="SIMULATION ONLY: use the true base pose as map pose"),
            every: int = typer.Option(None, help="localise one frame in EVERY (default 1)"),
            threads: int = typer.Option(None, help="OpenCV threads (default 1)"),
            workers: int = typer.Option(None, help="processes, one episode each at a time (default 1)"),
            diagnostics: Path = typer.Option(None, help="folder for the label-variation diagnostic (Fig. 5)"),
            skip_unreadable: bool = SkipUnreadableOpt,
            config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Give every demonstration frame its map-frame base pose: localise in MAP, align odometry
    (Eq. 2, smoothed), base pose by Eq. 3; estimate the localisation noise Sigma. Settings go
    under `localiser:` and `alignment:` in --config."""
    cfg = resolve("relabel", {"data": None, "out": None, "map": None, "ground_truth": False, "every": 1,
                              "threads": 1, "workers": 1, "diagnostics": None, "skip_unreadable": False,
                              "localiser": {}, "alignment": {}},
                  dict(data=str(data), out=out, map=map, ground_truth=ground_truth, every=every, threads=threads,
                       workers=workers, diagnostics=diagnostics, skip_unreadable=skip_unreadable),
                  config, print_config)
    if cfg["out"] is None:
        raise ConfigError("--out DATA_MAP is required")
    if cfg["map"] is not None and cfg["ground_truth"]:
        raise ConfigError("pass either --map MAP or --ground-truth, not both")
    if cfg["map"] is None and not cfg["ground_truth"]:
        raise ConfigError("pass --map MAP or, on simulated data, --ground-truth")
    from mavp.localisation import AlignmentConfig, LocaliserConfig
    from mavp.localisation.relabel import RelabelConfig

    if int(cfg["every"]) < 1 or int(cfg["workers"]) < 1:
        raise ConfigError(f"--every and --workers must be >= 1, got {cfg['every']} and {cfg['workers']}")
    rc = RelabelConfig(every_n_frames=int(cfg["every"]), localiser=section(cfg, "localiser", LocaliserConfig, config),
                       alignment=section(cfg, "alignment", AlignmentConfig, config))
    skip = bool(cfg["skip_unreadable"])
    if cfg["ground_truth"]:
        from mavp.localisation.relabel import relabel_ground_truth

        path = relabel_ground_truth(cfg["data"], cfg["out"], skip_unreadable=skip)
        _save_dataset_config(path, "relabel_config.json", "relabel", cfg)
        typer.echo(f"relabelled dataset written to {path} (map pose = simulator ground truth)")
        return
    import cv2

    cv2.setNumThreads(int(cfg["threads"]))
    from mavp.localisation.relabel import relabel_with_map

    path = relabel_with_map(cfg["data"], cfg["map"], cfg["out"], rc, progress=True, workers=int(cfg["workers"]),
                            skip_unreadable=skip)
    _save_dataset_config(path, "relabel_config.json", "relabel", cfg)
    from mavp.data import Dataset

    ds = Dataset(path)
    noise = ds.mavp_meta("localisation_noise")
    report = ds.mavp_meta("relabel_report") or {}
    acc = sum(e["localisations_accepted"] for e in report.get("episodes", []))
    tried = sum(e["localisations_tried"] for e in report.get("episodes", []))
    sig = ("no estimate" if not noise else f"sigma x {100 * noise['sigma_x_m']:.2f} cm, y "
           f"{100 * noise['sigma_y_m']:.2f} cm, yaw {math.degrees(noise['sigma_yaw_rad']):.3f} deg "
           f"({noise['samples']} samples)")
    typer.echo(f"relabelled dataset written to {path}: {acc}/{tried} localisations accepted; localisation noise {sig}")
    if cfg["diagnostics"] is not None:
        from mavp.localisation.label_variation import label_variation

        lv = label_variation(path, out_dir=cfg["diagnostics"])
        typer.echo(f"label variation ({lv['pairs']} nearby pairs): median gap raw odometry "
                   f"{lv['median_gap_raw_odometry_cm']} cm, aligned odometry "
                   f"{lv['median_gap_aligned_odometry_cm']} cm, "
                   f"map {lv['median_gap_map_cm']} cm; written to {cfg['diagnostics']}")


# ------------------------------------------------------------------------------ train
@app.command("train")
def train(data: Path = typer.Argument(..., help="relabelled dataset"),
          policy: str = typer.Option(None, help="act | dp | fm"),
          variant: str = typer.Option(None, help="one of the six variants"),
          out: Path = typer.Option(None, help="run folder"), preset: str = typer.Option(None, help="cpu | paper"),
          steps: int = typer.Option(None), seed: int = typer.Option(None),
          skip_unreadable: bool = SkipUnreadableOpt,
          encoder: Path = typer.Option(None, help="frozen encoder file (`mavp policy pretrain`, or your "
                                                  "own weights): train on its cached features"),
          config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Train (or resume) a policy on a relabelled dataset. Hyper-parameters go under `overrides:`
    in --config ({lr: 3.0e-4, act.d_model: 64, ...})."""
    cfg = resolve("train", {"data": None, "policy": "act", "variant": "map-pose-aug", "out": None, "preset": "cpu",
                            "steps": None, "seed": 0, "skip_unreadable": False, "overrides": {}, "encoder": None},
                  dict(data=str(data), policy=policy, variant=variant, out=out, preset=preset, steps=steps, seed=seed,
                       skip_unreadable=skip_unreadable, encoder=str(encoder) if encoder is not None else None),
                  config, print_config, types={"steps": int, "encoder": str})
    if cfg["out"] is None:
        raise ConfigError("--out RUN is required")
    if cfg["steps"] is not None and int(cfg["steps"]) < 1:
        raise ConfigError(f"--steps must be >= 1, got {cfg['steps']}")
    from mavp.policy.presets import resolve as resolve_hyper
    from mavp.policy.train import train_policy
    from mavp.policy.variants import get_variant

    overrides = dict(cfg["overrides"] or {})
    if cfg["encoder"] is not None:
        overrides["encoder.frozen"] = str(cfg["encoder"])
    try:  # every override named and typed, before any work
        resolve_hyper(cfg["policy"], cfg["preset"], cfg["steps"], overrides)
        get_variant(cfg["variant"])
    except ValueError as e:
        raise ConfigError(f"{config}: overrides: {e}" if config and cfg["overrides"] else str(e)) from None
    run = train_policy(cfg["data"], cfg["out"], policy=cfg["policy"], variant=cfg["variant"], preset=cfg["preset"],
                       steps=cfg["steps"], seed=int(cfg["seed"]), overrides=overrides or None,
                       skip_unreadable=bool(cfg["skip_unreadable"]))
    save_config(Path(run) / "train_command.json", "train", cfg)
    typer.echo(f"run written to {run}")


@policy_app.command("pretrain")
def policy_pretrain(data: list[Path] = typer.Argument(..., help="dataset folder(s): all their episodes and cameras"),
                    out: Path = typer.Option(None, help="encoder file to write (.safetensors; a .json beside it)"),
                    image_size: str = typer.Option(None, help="W x H the encoder reads, e.g. 128x96"),
                    channels: str = typer.Option(None, help="conv widths, a stride-2 layer each: 16,32,64,128,128"),
                    objective: str = typer.Option(None, help="masked | denoise"),
                    mask_patch: int = typer.Option(None, help="masked patches' side, px (divides W and H)"),
                    steps: int = typer.Option(None), max_images: int = typer.Option(None),
                    seed: int = typer.Option(None),
                    threads: int = typer.Option(None, help="torch threads (0: torch's)"),
                    config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Pretrain a frozen image encoder on demonstration frames (masked-image modelling); `mavp train --encoder`."""
    from mavp.policy.pretrain import PretrainConfig, pretrain_encoder

    defaults = PretrainConfig()
    cfg = resolve("policy pretrain", {"data": None, "out": None,
                                      "image_size": "x".join(map(str, defaults.image_size)),
                                      "channels": ",".join(map(str, defaults.channels)),
                                      "objective": defaults.objective, "mask_patch": defaults.mask_patch,
                                      "steps": defaults.steps,
                                      "max_images": defaults.max_images, "seed": 0, "threads": 0},
                  dict(data=[str(d) for d in data], out=out, image_size=image_size, channels=channels,
                       objective=objective, mask_patch=mask_patch, steps=steps, max_images=max_images, seed=seed,
                       threads=threads),
                  config, print_config)
    if cfg["out"] is None:
        raise ConfigError("--out ENCODER.safetensors is required")
    try:
        size = tuple(int(v) for v in str(cfg["image_size"]).lower().split("x"))
        chans = tuple(int(v) for v in str(cfg["channels"]).split(","))
    except ValueError:
        raise ConfigError(f"--image-size must be WxH and --channels comma-separated integers, got "
                          f"{cfg['image_size']!r}, {cfg['channels']!r}") from None
    pcfg = PretrainConfig(image_size=size, channels=chans, objective=cfg["objective"],
                          mask_patch=int(cfg["mask_patch"]), steps=int(cfg["steps"]),
                          max_images=int(cfg["max_images"]), seed=int(cfg["seed"]), num_threads=int(cfg["threads"]))
    path = pretrain_encoder(cfg["data"], cfg["out"], pcfg)
    info = json.loads(Path(path).with_suffix(".json").read_text())
    val = [r["val_loss"] for r in info["history"] if "val_loss" in r]
    typer.echo(f"encoder written to {path} (sha256 {info['sha256'][:16]}..., {info['images']['train']} images, "
               + (f"val loss {val[0]:.3f} -> {val[-1]:.3f}, " if val else "")
               + f"{info['wall_s']['total'] / 60:.1f} min)")


@policy_app.command("replay")
def policy_replay(run: Path = typer.Argument(..., help="training run folder"),
                  data: Path = typer.Argument(..., help="dataset with the features the run's variant reads "
                                                        "(its training data, relabelled)"),
                  episode: int = typer.Option(..., help="episode to replay (e.g. a validation episode: the run's "
                                                        "config.json lists them)"),
                  every: int = typer.Option(5, help="replay every K-th frame"),
                  out: Path = typer.Option(None, help="output folder (default RUN/replay_EPISODE)")):
    """Open loop: feed RUN the recorded frames of one episode and set its chunks beside the episode's labels
    (error and motion per action part and task step; replay.json, replay.png)."""
    from mavp.data import Dataset
    from mavp.eval.replay import replay, write_replay

    res = replay(run, Dataset(data), episode, every=every)
    folder = write_replay(res, out or Path(run) / f"replay_{episode}")
    typer.echo(f"{res['policy']} {res['variant']} ({res['step_trained']} steps), episode {episode}, "
               f"{len(res['frames'])} frames replayed:")
    for name, s in res["summary"].items():
        if name == "frames":
            continue
        ratio = "-" if s["motion_ratio"] is None else f"{s['motion_ratio']:.2f}"
        typer.echo(f"  {name:8s} chunk mae {s['mae']:.4f}, motion predicted / label {s['motion_pred']:.4f} / "
                   f"{s['motion_label']:.4f} (ratio {ratio})")
    typer.echo(f"wrote {folder / 'replay.json'} and {folder / 'replay.png'}")


# ------------------------------------------------------------------------------ eval
# mavp eval's options in --print-config's order; their defaults are EvalConfig's
_EVAL_OPTIONS = ("run", "task", "rollouts", "seed", "out", "map", "pose_noise", "pose_noise_model", "pose_noise_scale",
                 "controller", "localisation", "odometry", "pose_source", "localise_every", "video", "workers",
                 "replan_every", "temporal_ensemble", "ensemble_newest", "session_trials", "rerun", "park_hold_m")


def _eval_defaults() -> dict:
    """The defaults of ``mavp eval``: ``EvalConfig``'s fields; ``out`` (default RUN/eval_TASK) and
    ``pose_source`` (default: map for a run trained on map labels) are resolved by the command."""
    from dataclasses import MISSING, fields

    from mavp.eval.rollout import EvalConfig

    config = {f.name: None if f.default is MISSING else f.default for f in fields(EvalConfig)}
    return {name: config.get(name) for name in _EVAL_OPTIONS} | {"run": None, "out": None, "pose_source": None}


@app.command("eval")
def eval_cmd(run: Path = typer.Argument(..., help="training run folder"),
             task: str = typer.Option(None), rollouts: int = typer.Option(None), seed: int = typer.Option(None),
             out: Path = typer.Option(None, help="folder for eval.json, rollouts.json, trajectories.png"),
             map: Path = typer.Option(None, "--map", help="map folder (overrides the run's)"),
             pose_noise: str = typer.Option(None, help="none | low | medium | high"),
             pose_noise_model: str = typer.Option(None, help="fresh (drawn at every policy query) | held (one "
                                                             "offset per rollout, like a localisation bias)"),
             pose_noise_scale: float = typer.Option(None, help="pose-input noise of this many times the localisation "
                                                               "Sigma of the run's demos (in place of --pose-noise)"),
             controller: str = typer.Option(None, help="ff | ff+fb"),
             localisation: str = typer.Option(None, help="ongoing | initial"),
             odometry: str = typer.Option(None, help="wheel | vo"),
             pose_source: str = typer.Option(None, help="map (localise in the map) | ground-truth (simulator); "
                                                        "default: map when the run was trained on map labels"),
             localise_every: int = typer.Option(None, help="control steps between map queries"),
             video: int = typer.Option(None, help="write OUT/videos/rollout_SEED.mp4 for the first N rollouts"),
             rerun: int = typer.Option(None, help="write OUT/rerun/rollout_SEED.rrd (poses, targets, head images) for "
                                                  "the first N rollouts; needs rerun-sdk (mavp[viz])"),
             session_trials: int = typer.Option(None, help="trials per session without resetting the robot: between "
                                                           "trials the base drives back under its own estimate (Q8)"),
             temporal_ensemble: bool = typer.Option(None, "--temporal-ensemble", help="query every step, ACT "
                                                                                        "ensembling (as mavp bench)"),
             ensemble_newest: str = typer.Option(None, help="with --temporal-ensemble: action parts (e.g. base) "
                                                            "taken from the newest chunk, not averaged"),
             park_hold_m: float = typer.Option(None, "--park-hold", help="m: once parked, the base holds against "
                                                                         "targets that creep less than this (0: off)"),
             workers: int = typer.Option(None), as_json: bool = typer.Option(False, "--json"),
             config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """Closed-loop rollouts of a trained policy in the simulator."""
    cfg = resolve("eval", _eval_defaults(),
                  dict(run=str(run), task=task, rollouts=rollouts, seed=seed, out=out, map=map, pose_noise=pose_noise,
                       pose_noise_model=pose_noise_model, pose_noise_scale=pose_noise_scale, controller=controller,
                       localisation=localisation,
                       odometry=odometry, pose_source=pose_source,
                       localise_every=localise_every, video=video, workers=workers, session_trials=session_trials,
                       rerun=rerun, temporal_ensemble=temporal_ensemble, ensemble_newest=ensemble_newest,
                       park_hold_m=park_hold_m),
                  config, print_config, types={"replan_every": int})
    from mavp.eval.rollout import EvalConfig, claim_eval_dir, evaluate

    out_dir = cfg["out"] or Path(cfg["run"]) / f"eval_{cfg['task']}"
    claim_eval_dir(out_dir)  # before anything is read or run

    source = cfg["pose_source"]
    if source is None:
        run_config = Path(cfg["run"]) / "config.json"
        if not run_config.is_file():
            raise ConfigError(f"{cfg['run']} is not a training run (no config.json)")
        trained_on = (json.loads(run_config.read_text()).get("map") or {}).get("source")
        source = "map" if cfg["map"] is not None or trained_on == "map-localisation" else "ground-truth"
    ecfg = EvalConfig(run=cfg["run"], task=cfg["task"], rollouts=int(cfg["rollouts"]), seed=int(cfg["seed"]),
                      controller=cfg["controller"], pose_noise=cfg["pose_noise"],
                      pose_noise_model=cfg["pose_noise_model"], pose_noise_scale=float(cfg["pose_noise_scale"]),
                      workers=int(cfg["workers"]),
                      localisation=cfg["localisation"], pose_source=source, odometry=cfg["odometry"],
                      map=None if cfg["map"] is None else str(cfg["map"]), localise_every=int(cfg["localise_every"]),
                      video=int(cfg["video"]),
                      replan_every=None if cfg["replan_every"] is None else int(cfg["replan_every"]),
                      temporal_ensemble=bool(cfg["temporal_ensemble"]), ensemble_newest=cfg["ensemble_newest"] or (),
                      session_trials=int(cfg["session_trials"]),
                      rerun=int(cfg["rerun"]), park_hold_m=float(cfg["park_hold_m"]))
    result = evaluate(ecfg, out_dir=out_dir, progress=not as_json)
    save_config(Path(out_dir) / "eval_config.json", "eval", cfg)
    lo, hi = result["success_ci95"]
    _emit(result, as_json, f"{result['variant']} on {result['task']}: {result['successes']}/{result['rollouts']} "
                           f"succeeded ({100 * result['success_rate']:.0f}%, 95% CI {100 * lo:.0f}-{100 * hi:.0f}%); "
                           f"per step {result['per_step_success']}; written to {out_dir}")


# ------------------------------------------------------------------------------ bench / demo
@bench_app.command("gate")
def bench_gate(out: Path = typer.Option(None), profile: str = typer.Option(None, help="quick | tiny"),
               config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """The early gate: velocity vs map-pose on ground-truth poses, with and without base error."""
    cfg = resolve("bench gate", {"out": "out/gate", "profile": "quick"}, dict(out=out, profile=profile), config,
                  print_config)
    from mavp.eval.gate import run_gate

    result = run_gate(cfg["out"], profile=cfg["profile"])
    typer.echo(Path(result["report"]).read_text())


from mavp.cli.bench import register as _register_bench  # noqa: E402  (q1 .. q8, all)

_register_bench(bench_app)
from mavp.cli.robot import register as _register_robot  # noqa: E402  (dataset import, calib check)

_register_robot(app, dataset_app)
from mavp.cli.serve import register as _register_serve  # noqa: E402  (mavp serve)

_register_serve(app)
from mavp.cli.verify import register as _register_verify  # noqa: E402  (policy / map / dataset verify)

_register_verify(policy_app, map_app, dataset_app)


@app.command("demo")
def demo(out: Path = typer.Option(None, help="output folder"),
         profile: str = typer.Option(None, help="demo | demo-true-pose | tiny"),
         config: Path = ConfigOpt, print_config: bool = PrintOpt):
    """The whole pipeline on one task on this machine: demos, the shared map, relabel by
    localising in it, train velocity and map-pose-aug, evaluate (map-pose-aug localising in the
    map), and a Markdown report comparing the two."""
    cfg = resolve("demo", {"out": "out/demo", "profile": "demo"}, dict(out=out, profile=profile), config, print_config)
    from mavp.eval.gate import run_demo

    result = run_demo(cfg["out"], profile=cfg["profile"])
    typer.echo(Path(result["report"]).read_text())


INTERRUPTED = "mavp: interrupted; finished work is kept"


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = sys.argv[1:]
    debug = "--debug" in args or os.environ.get("MAVP_DEBUG", "") not in ("", "0")
    args = [a for a in args if a != "--debug"]
    from mavp.data import DatasetError
    from mavp.mapping import MapError

    try:
        # not standalone: typer would turn Ctrl-C into a silent exit 130 and print errors its own way
        code = app(args=args, prog_name="mavp", standalone_mode=False)
    except (typer.Abort, KeyboardInterrupt):
        code = 130
    except (ConfigError, DatasetError, MapError, OSError, ValueError) as exc:
        if debug:
            raise
        typer.echo(f"mavp: error: {exc}", err=True)
        sys.exit(2)
    except Exception as exc:
        if _is_usage_error(exc):
            exc.show()
            sys.exit(getattr(exc, "exit_code", 2))
        if debug:
            raise
        typer.echo(f"mavp: error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)", err=True)
        sys.exit(1)
    if code == 130:  # typer answers Ctrl-C (KeyboardInterrupt) with exit code 130
        how = ("rerun with --resume to continue" if args[:2] == ["sim", "record"] and "--resume" not in args
               else "rerun the same command to continue")
        typer.echo(f"\n{INTERRUPTED} ({how})", err=True)  # the newline ends the terminal's ^C or a progress bar
    sys.exit(code if isinstance(code, int) else 0)


def _is_usage_error(exc: Exception) -> bool:
    """A bad command line (typer's own click exceptions: unknown option, missing argument, ...)."""
    return hasattr(exc, "show") and hasattr(exc, "exit_code") and type(exc).__module__.startswith(("typer", "click"))


if __name__ == "__main__":
    main()
