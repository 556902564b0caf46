"""Running the experiments (``mavp bench q1 ... all``): their units on an executor, then each
experiment's results and the manifest.

``run_bench`` computes the units the experiments ask for (``mavp.eval.experiments.units_for``)
that the cache lacks, then writes ``DIR/<q>/results.json`` (schema ``mavp.bench/<q>/1``),
``DIR/<q>/table.md`` and its figures (``mavp.eval.tables``), ``DIR/manifest.json`` (commit, date,
machine, profile, the simulator parameters' hash and the wall time of every unit) and
``DIR/report.md``. ``plan_bench`` says what it would do.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from dataclasses import replace
from pathlib import Path

from mavp.eval.experiments import (
    ALIASES,
    EXPERIMENTS,
    PROFILES,
    BenchProfile,
    _sim_params,
    experiment_tasks,
    units_for,
    with_tasks,
)
from mavp.eval.tables import TABLES, policy_maps, result_odometry, with_map_lines, write_report
from mavp.eval.units import Cache, Unit, closure, run_local, run_ray
from mavp.provenance import dependency_versions, machine_info

# What "map-frame pose" means in each experiment's results.json: the profile's, except where the
# experiment fixes it: q6 evaluates maps and runs no policy; q8 always relabels the demos by
# localising them in a map of the demos and localises in that map at run time.
_RESULT_MAP_FRAME = {"q6": "none", "q8": "map"}


# ------------------------------------------------------------------------------ the runner
def _git_commit() -> str | None:
    """The commit of the running code: git's, or ``MAVP_GIT_COMMIT`` for a copy outside a checkout
    (``git archive HEAD | tar -x``); None when neither is known."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parent, check=True).stdout.strip()
    except Exception:
        return os.environ.get("MAVP_GIT_COMMIT") or None


def _bench_units(experiment: str, profile: str | BenchProfile, tasks, map_frame: str | None = None,
                 odometry: str | None = None) -> tuple[BenchProfile, dict, dict]:
    """The profile (with ``tasks``, ``map_frame`` and ``odometry`` where given), {q: the units it
    asks for}, and {q: why it is skipped} of a bench."""
    if isinstance(profile, str) and profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; one of {list(PROFILES)}")
    p = PROFILES[profile] if isinstance(profile, str) else profile
    if tasks:
        p = with_tasks(p, tasks)
    p = replace(p, map_frame=map_frame or p.map_frame, odometry=odometry or p.odometry)
    qs = list(EXPERIMENTS) if experiment == "all" else [ALIASES.get(experiment, experiment)]
    units: dict[str, list[Unit]] = {}
    skipped: dict[str, str] = {}
    for q in qs:
        try:
            units[q] = units_for(q, p)
        except NotImplementedError as exc:
            if experiment != "all":
                raise
            skipped[q] = str(exc)
    return p, units, skipped


def plan_bench(experiment: str, out: str | Path, profile: str | BenchProfile = "quick",
               cache_dir: str | Path | None = None, tasks: tuple[str, ...] | list[str] | str | None = None,
               map_frame: str | None = None, odometry: str | None = None) -> list[dict]:
    """What ``run_bench`` with the same arguments would do, running nothing: every unit it needs,
    dependencies first, each with its stage, label, cache key and whether the cache holds it."""
    _, units, _ = _bench_units(experiment, profile, tasks, map_frame, odometry)
    cache = Cache(cache_dir or Path(out) / "cache")
    return [{"stage": u.stage, "label": u.label, "key": u.key, "cached": cache.done(u)}
            for u in closure(u for us in units.values() for u in us)]


def is_bench_folder(out: str | Path) -> bool:
    """Whether ``out`` holds a bench's output: its manifest, its unit cache or an experiment's
    results (a gate's or demo's folder, which has a unit cache too, is not one)."""
    from mavp.io_safety import json_field

    out = Path(out)
    if json_field(out / "results.json", "schema") in ("mavp.bench/gate/1", "mavp.demo/1"):
        return False
    return (json_field(out / "manifest.json", "schema") == "mavp.bench/manifest/1" or (out / "cache").is_dir()
            or any((out / q / "results.json").is_file() for q in EXPERIMENTS))


def run_bench(experiment: str, out: str | Path, profile: str | BenchProfile = "quick", executor: str = "local",
              address: str | None = None, cache_dir: str | Path | None = None,
              tasks: tuple[str, ...] | list[str] | str | None = None, map_frame: str | None = None,
              odometry: str | None = None) -> dict:
    """Run ``experiment`` (q1..q8, or ``all``) into ``out``; returns {q: results}. ``tasks``
    (a list, or comma-separated) replaces the profile's tasks of q1, q4, q7 and q8; ``map_frame``
    ("map" | "ground-truth") and ``odometry`` ("vo" | "wheel") the profile's."""
    from mavp.io_safety import claim_output_dir
    from mavp.sim.params import params_hash

    out = claim_output_dir(out, is_bench_folder, "bench output (manifest.json, cache/ or <q>/results.json)")
    p, units, skipped = _bench_units(experiment, profile, tasks, map_frame, odometry)
    cache = Cache(cache_dir or out / "cache")
    commit = _git_commit()  # the code the run starts with (a checkout can move while it runs)
    t0 = time.time()
    wanted = [u for us in units.values() for u in us]
    if executor == "local":
        log = run_local(wanted, cache)
    elif executor == "ray":
        log = run_ray(wanted, cache, address=address, num_cpus=None if address else 2)
    else:
        raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
    results = {}
    for q in units:
        qdir = out / q
        qdir.mkdir(parents=True, exist_ok=True)
        table = TABLES[q](cache, p, qdir)
        maps = policy_maps(cache, p, q)
        if maps:
            table = table | {"lines": with_map_lines(table["lines"], maps),
                             "extra": table.get("extra", {}) | {"maps": maps}}
        res = {"schema": f"mavp.bench/{q}/1", "profile": p.name, "map_frame": _RESULT_MAP_FRAME.get(q, p.map_frame),
               "odometry": {"q6": "none", "q8": p.odometry}.get(q, result_odometry(p)),
               "tasks": list(experiment_tasks(p, q)),
               "cells": table["cells"],
               **table.get("extra", {})}
        (qdir / "results.json").write_text(json.dumps(res, indent=2))
        (qdir / "table.md").write_text("\n".join(table["lines"]) + "\n")
        results[q] = res
    manifest = {"schema": "mavp.bench/manifest/1", "experiment": experiment, "commit": commit,
                "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "machine": machine_info(), "versions": dependency_versions(),
                "profile": p.name, "executor": executor, "sim_params_sha256": params_hash(_sim_params()),
                "wall_s": time.time() - t0, "units": log.entries, "skipped": skipped}
    end = _git_commit()
    if end != commit:  # units that started after the checkout moved may have run its code
        manifest["commit_at_end"] = end
    out.mkdir(parents=True, exist_ok=True)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    for q in units:  # each experiment keeps its own, so a later bench into the same OUT loses nothing
        (out / q / "manifest.json").write_text(json.dumps(manifest | {"experiment": q, "bench": experiment},
                                                          indent=2))
    write_report(out)
    return results


__all__ = ["plan_bench", "run_bench", "write_report"]
