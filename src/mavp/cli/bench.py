"""``mavp bench q1 .. q8 | all``: the paper's experiments (``mavp.eval.experiments``).

Registered on ``mavp.cli.main.bench_app`` beside ``mavp bench gate``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from mavp.cli.config import resolve


def _make(name: str, doc: str):
    def command(out: Path = typer.Option(None, help="output folder (tables, figures, manifest)"),
                profile: str = typer.Option(
                    None, help="quick | quick-frozen (policies on a frozen pretrained encoder) | paper | tiny"),
                executor: str = typer.Option(None, help="local | ray"),
                tasks: str = typer.Option(None, help="comma-separated tasks for q1, q4, q7 and q8 (default: the "
                                                     "profile's; quick runs q1 on both Table II tasks, q4 and q7 on "
                                                     "disassemble_and_deliver)"),
                map_frame: str = typer.Option(None, help="map (the paper's method: map labels, map localisation over "
                                                         "the odometry at run time; quick and paper) | ground-truth "
                                                         "(the simulator's true pose; tiny)"),
                odometry: str = typer.Option(None, help="Eq. 2-3's odometry on the map: vo (head stereo VO, default) "
                                                        "| wheel"),
                address: str = typer.Option(None, help="Ray cluster address (default: a local Ray instance)"),
                cache: Path = typer.Option(None, help="unit cache shared between benches (default OUT/cache)"),
                config: Path = typer.Option(None, "--config", help="YAML/JSON file with option values"),
                print_config: bool = typer.Option(False, "--print-config",
                                                  help="print the resolved configuration and exit"),
                dry_run: bool = typer.Option(False, "--dry-run",
                                             help="list the units the bench needs and which the cache holds; "
                                                  "run nothing")):
        cfg = resolve(f"bench {name}", {"out": f"out/bench/{name}", "profile": "quick", "executor": "local",
                                         "tasks": None, "map_frame": None, "odometry": None, "address": None,
                                         "cache": None},
                      dict(out=out, profile=profile, executor=executor, tasks=tasks, map_frame=map_frame,
                           odometry=odometry, address=address, cache=cache),
                      config, print_config)
        from mavp.eval.bench import plan_bench, run_bench

        if dry_run:
            _print_plan(plan_bench(name, cfg["out"], profile=cfg["profile"], cache_dir=cfg["cache"],
                                   tasks=cfg["tasks"], map_frame=cfg["map_frame"], odometry=cfg["odometry"]))
            return

        results = run_bench(name, cfg["out"], profile=cfg["profile"], executor=cfg["executor"],
                            address=cfg["address"], cache_dir=cfg["cache"], tasks=cfg["tasks"],
                            map_frame=cfg["map_frame"], odometry=cfg["odometry"])
        for q in results:
            typer.echo((Path(cfg["out"]) / q / "table.md").read_text())
        typer.echo(f"every experiment in {cfg['out']}: {Path(cfg['out']) / 'report.md'}")

    command.__doc__ = doc
    return command


def _print_plan(plan: list[dict]) -> None:
    from collections import Counter

    for u in plan:
        typer.echo(f"{'cached ' if u['cached'] else 'compute'}  {u['stage']:<8}  {u['label']}")
    todo = Counter(u["stage"] for u in plan if not u["cached"])
    by_stage = ", ".join(f"{n} {stage}" for stage, n in todo.items())
    typer.echo(f"{len(plan)} units: {len(plan) - todo.total()} cached, {todo.total()} to compute"
               + (f" ({by_stage})" if by_stage else ""))


EXPERIMENT_HELP = {
    "q1": "Q1-Q3 (Table II): the six control variants, Q1-Q3's differences, label variation (Fig. 5), base "
          "trajectories (Fig. 6).",
    "q2": "Alias of q1 (Q2 is a comparison inside Table II).",
    "q3": "Alias of q1 (Q3 is a comparison inside Table II).",
    "q4": "Q4 (Table III): map-pose vs map-pose-aug under four pose-noise levels.",
    "q5": "Q5 (Fig. 9): feedforward only vs feedforward + feedback on conveyor_picking.",
    "q6": "Q6 (Table IV): the map-construction variants on all six tasks.",
    "q7": "Q7 (Table V): ACT, DP and FM, velocity vs map-pose-aug.",
    "q8": "Q8 (Table VI): initial alignment only vs ongoing map localisation.",
    "all": "Every experiment (those this build cannot run are listed in the manifest as skipped).",
}


def report(out: Path = typer.Argument(..., help="a bench output folder")):
    """Write OUT/report.md again from the experiment tables in OUT (runs nothing)."""
    from mavp.eval.experiments import EXPERIMENTS
    from mavp.eval.tables import write_report

    found = [q for q in EXPERIMENTS if (out / q / "table.md").exists()]
    if not found:
        tables = ", ".join(f"{q}/table.md" for q in EXPERIMENTS)
        raise typer.BadParameter(f"{out} holds no experiment tables ({tables}); run `mavp bench QN --out` there first",
                                 param_hint="OUT")
    typer.echo(f"{write_report(out)}: {', '.join(found)}")


def register(bench_app: typer.Typer) -> None:
    for name, doc in EXPERIMENT_HELP.items():
        bench_app.command(name)(_make(name, doc))
    bench_app.command("report")(report)
