"""Frozen pretrained encoder + cached features vs today's from-scratch CNN: training samples/s
(the headline is their ratio), the one-off costs, and validation loss after the same wall time.

    .venv/bin/python benchmarks/bench_encoder.py --data demos/dd [--pretrain-data demos/*]
        [--encoder enc.safetensors | --pretrain-steps 1500 --image-size 128x96]
        [--policy act] [--variant velocity] [--steps 60] [--repeats 3] [--threads 1]
        [--equal-wall-s 0] [--recipes scratch,frozen] [--work out/bench_encoder]
        [--out out/bench_encoder.json] [--figure fig.png] [--from-json A.json ... --figure F]

Recipes, the same policy (the ``cpu`` preset: d = 128, 2 + 2 layers, chunk 30, batch 32)
and the same episodes, differing only in how images become tokens:

- ``scratch``: today's recipe, 3 cameras at 64x48 through the CNN trained with the policy,
  random-shift augmentation of 2 px.
- ``frozen``: the frozen encoder's features (computed once per frame, cached), no
  augmentation; only the LayerNorm + linear map of features to tokens is learned.
- ``frozen-shift``: as frozen, plus 3 cached copies of every image shifted by up to 4 px
  (128x96; 2 px at 64x48), one drawn per sample and camera.
- ``frozen-pool``: as frozen, each camera's features average-pooled to 1 x 2 tokens (6 image
  tokens instead of 36): a cheaper transformer, not the same model any more.
- ``frozen-small``: as frozen-pool with d = 64, ff 256 (0.36 M parameters instead of 1.4 M).

Throughput comes from ``train_policy``'s own metrics (the whole step: batch assembly,
forward, backward, AdamW), the first logging window dropped as warm-up, the recipes run
alternately ``--repeats`` times so that both see the same machine load; the ratio is taken
within each repeat. One-off costs: pretraining (timed here, or read from the encoder's JSON
with ``--encoder``), decoding the training images (scratch) and decoding + computing their
features with an empty and with a filled cache (frozen). ``--equal-wall-s W`` then trains
each recipe for as many steps as it runs in about W s at the measured rate (a whole cosine
schedule each) and reports the validation L1 reached.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import time
from pathlib import Path

import torch

from mavp.policy.frozen import FeatureCache, load_frozen_encoder
from mavp.policy.presets import TrainConfig, resolve
from mavp.policy.pretrain import PretrainConfig, pretrain_encoder
from mavp.policy.samples import FrameTable
from mavp.policy.train import _open_dataset, _split_episodes, train_policy
from mavp.policy.variants import get_variant

try:
    from mavp.provenance import dependency_versions, machine_info
except ImportError:  # a branch without mavp.provenance
    dependency_versions = machine_info = None


RECIPES = ("scratch", "frozen", "frozen-shift", "frozen-pool", "frozen-small")


def recipe_overrides(name: str, encoder: Path | None, feature_cache: Path, image_size) -> dict:
    if name == "scratch":
        return {}
    if encoder is None:
        raise ValueError(f"recipe {name!r} needs an encoder")
    over = {"encoder.frozen": str(encoder), "feature_cache": str(feature_cache)}
    if name == "frozen":
        return over | {"image_shift_px": 0}
    if name == "frozen-shift":
        return over | {"image_shift_px": 4 if image_size[0] >= 128 else 2,
                       "feature_shift_views": 3}
    if name == "frozen-pool":
        return over | {"image_shift_px": 0, "feature_pool": [1, 2]}
    if name == "frozen-small":
        return over | {"image_shift_px": 0, "feature_pool": [1, 2], "act.d_model": 64,
                       "act.ff_dim": 256}
    raise ValueError(f"unknown recipe {name!r}; choose from {RECIPES}")


def _rows(run: Path) -> list[dict]:
    return [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]


def throughput(data, work: Path, recipe: str, over: dict, args, tag: str) -> dict:
    run = work / "throughput" / f"{recipe}_{tag}"
    shutil.rmtree(run, ignore_errors=True)
    t0 = time.perf_counter()
    train_policy(data, run, policy=args.policy, variant=args.variant, steps=args.steps,
                 seed=0, overrides=over | {"log_every": max(1, args.steps // 4),
                                           "num_threads": args.threads, "progress": False,
                                           "checkpoint_every": 10 ** 6,
                                           "eval_every": 10 ** 6, "val_fraction": 0.0})
    wall = time.perf_counter() - t0
    rates = [r["samples_per_s"] for r in _rows(run) if "samples_per_s" in r][1:]
    shutil.rmtree(run, ignore_errors=True)
    return {"samples_per_s": statistics.median(rates), "windows": rates, "wall_s": wall,
            "loadavg": os.getloadavg()[0]}


def one_off_costs(data, encoder: Path | None, args, work: Path) -> dict:
    ds, _ = _open_dataset(data)
    hyper = resolve(args.policy, "cpu")
    tcfg_eps = _split_episodes(ds, TrainConfig(), 0)[0]
    spec = get_variant(args.variant)
    cams, size = hyper["encoder"]["cameras"], hyper["encoder"]["image_size"]
    out = {"episodes": len(tcfg_eps)}
    t = time.perf_counter()
    table = FrameTable(ds, tcfg_eps, spec, cams, size, progress=False)
    out["scratch_decode_s"] = time.perf_counter() - t
    out["frames"] = len(table)
    out["scratch_table_mb"] = table.images.nbytes / 2 ** 20
    del table
    if encoder is not None:
        enc = load_frozen_encoder(encoder)
        root = work / "features_cold"
        shutil.rmtree(root, ignore_errors=True)
        for name in ("frozen_cold_s", "frozen_warm_s"):
            t = time.perf_counter()
            table = FrameTable(ds, tcfg_eps, spec, cams, size, progress=False, frozen=enc,
                               cache=FeatureCache(root))
            out[name] = time.perf_counter() - t
        out["frozen_table_mb"] = table.features.numel() * 4 / 2 ** 20
        out["feature_shape"] = list(enc.feature_shape)
        shutil.rmtree(root, ignore_errors=True)
    return out


def equal_wall(data, work: Path, recipes: dict, rates: dict, args) -> dict:
    out = {}
    batch = resolve(args.policy, "cpu")["train"]["batch_size"]
    for name, over in recipes.items():
        steps = max(50, int(round(args.equal_wall_s * rates[name] / batch)))
        run = work / "equal_wall" / name
        shutil.rmtree(run, ignore_errors=True)
        t0 = time.perf_counter()
        train_policy(data, run, policy=args.policy, variant=args.variant, steps=steps, seed=0,
                     overrides=over | {"num_threads": args.threads, "progress": False,
                                       "eval_every": max(1, steps // 10), "log_every": 25,
                                       "checkpoint_every": steps})
        rows = _rows(run)
        val = [{"step": r["step"], "val_l1": r["val_l1"]} for r in rows if "val_l1" in r]
        out[name] = {"steps": steps, "wall_s": time.perf_counter() - t0,
                     "val_l1": val[-1]["val_l1"] if val else None, "curve": val,
                     "run": str(run)}
        print(f"equal wall {name}: {steps} steps, {out[name]['wall_s']:.0f} s, val_l1 "
              f"{out[name]['val_l1']}", flush=True)
    # how soon (in estimated seconds at the measured rate) each recipe first validates as well
    # as scratch does at the end of its budget
    if "scratch" in out and out["scratch"]["val_l1"] is not None:
        goal = out["scratch"]["val_l1"]
        for name, r in out.items():
            hit = next((v["step"] for v in r["curve"] if v["val_l1"] <= goal), None)
            r["seconds_to_scratch_final_val_l1"] = (hit * batch / rates[name]
                                                    if hit is not None else None)
    return out


def plot(results: list[dict], path: Path) -> None:
    """Validation L1 against estimated training seconds (steps x batch / the recipe's measured
    samples/s) of every equal-wall run in ``results`` (bench JSONs), one line per recipe/run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, res in enumerate(results):
        rates = res["throughput"]["median_samples_per_s"]
        batch = 32
        for name, r in res.get("equal_wall", {}).items():
            xs = [c["step"] * batch / rates[name] for c in r["curve"]]
            ys = [c["val_l1"] for c in r["curve"]]
            label = f"{name} ({rates[name]:.0f} samples/s)" + (f" [run {k + 1}]"
                                                               if len(results) > 1 else "")
            ax.plot(xs, ys, marker="o", ms=3, label=label,
                    ls="--" if name == "scratch" else "-")
    ax.set_xlabel("training seconds at the measured rate (1 thread, shared host)")
    ax.set_ylabel("validation L1 (normalised actions)")
    ax.set_ylim(top=0.3)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("ACT velocity on D&D demos: from-scratch CNN vs frozen pretrained encoder")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True, help="dataset(s) the policy trains on "
                    "(the first is used)")
    ap.add_argument("--pretrain-data", nargs="*", default=None,
                    help="datasets to pretrain on (default: --data)")
    ap.add_argument("--encoder", type=Path, default=None, help="use this encoder file")
    ap.add_argument("--pretrain-steps", type=int, default=1500)
    ap.add_argument("--image-size", default="128x96")
    ap.add_argument("--max-images", type=int, default=6000)
    ap.add_argument("--policy", default="act")
    ap.add_argument("--variant", default="velocity")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--recipes", default="scratch,frozen")
    ap.add_argument("--equal-wall-s", type=float, default=0.0)
    ap.add_argument("--work", type=Path, default=Path("out/bench_encoder"))
    ap.add_argument("--out", type=Path, default=Path("out/bench_encoder.json"))
    ap.add_argument("--figure", type=Path, default=None, help="plot the equal-wall curves here")
    ap.add_argument("--from-json", nargs="*", type=Path, default=None,
                    help="measure nothing: plot --figure from these bench JSONs")
    args = ap.parse_args()
    if args.from_json:
        plot([json.loads(p.read_text()) for p in args.from_json], args.figure)
        return
    torch.set_num_threads(args.threads)
    args.work.mkdir(parents=True, exist_ok=True)
    size = tuple(int(v) for v in args.image_size.split("x"))
    data = args.data[0]
    result = {"bench": "bench_encoder", "args": {k: str(v) for k, v in vars(args).items()},
              "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "loadavg_start": os.getloadavg(),
              "note": "2-core host shared with other jobs: absolute rates are load-dependent; "
                      "compare the interleaved ratios"}
    try:
        result["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"],
                                          capture_output=True, text=True,
                                          cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        pass
    if dependency_versions is not None:
        result["versions"] = dependency_versions()
        result["machine"] = machine_info()
    else:
        result["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count()}

    encoder = args.encoder
    if encoder is None and any(r != "scratch" for r in args.recipes.split(",")):
        ch = (16, 32, 64, 128, 128) if size[0] >= 128 else (32, 64, 128, 128)
        cfg = PretrainConfig(image_size=size, channels=ch, steps=args.pretrain_steps,
                             max_images=args.max_images, num_threads=args.threads,
                             mask_patch=16 if size[0] >= 128 else 8)
        encoder = args.work / "encoder.safetensors"
        pretrain_encoder(args.pretrain_data or args.data, encoder, cfg)
    if encoder is not None:
        info = json.loads(Path(encoder).with_suffix(".json").read_text())
        hist = info.get("history", [])
        val = [r["val_loss"] for r in hist if "val_loss" in r]
        result["encoder"] = {"file": str(encoder), "sha256": info.get("sha256"),
                             "backbone": info.get("backbone"),
                             "pretrain_wall_s": info.get("wall_s"),
                             "pretrain_images": info.get("images"),
                             "pretrain_val_loss": [val[0], val[-1]] if val else None,
                             "pretrain_datasets": info.get("datasets")}
        size = tuple(info["backbone"]["image_size"])
    result["one_off"] = one_off_costs(data, encoder, args, args.work)
    print("one-off:", json.dumps(result["one_off"]), flush=True)

    cache = args.work / "features"
    recipes = {r: recipe_overrides(r, encoder, cache, size) for r in args.recipes.split(",")}
    for name, over in recipes.items():   # warm the feature cache outside the timing
        if name != "scratch":
            throughput(data, args.work, name, over, argparse.Namespace(**{**vars(args),
                                                                          "steps": 4}), "warm")
    per = {r: [] for r in recipes}
    for k in range(args.repeats):
        order = list(recipes) if k % 2 == 0 else list(recipes)[::-1]
        for name in order:
            per[name].append(throughput(data, args.work, name, recipes[name], args, str(k)))
            print(f"repeat {k} {name}: {per[name][-1]['samples_per_s']:.1f} samples/s "
                  f"(load {per[name][-1]['loadavg']:.1f})", flush=True)
    rates = {r: statistics.median(x["samples_per_s"] for x in v) for r, v in per.items()}
    ratios = {r: [per[r][k]["samples_per_s"] / per["scratch"][k]["samples_per_s"]
                  for k in range(args.repeats)] for r in recipes if r != "scratch"}
    result["throughput"] = {"per_repeat": per, "median_samples_per_s": rates,
                            "ratio_vs_scratch": {r: {"median": statistics.median(v),
                                                     "per_repeat": v}
                                                 for r, v in ratios.items()}}
    for r, v in ratios.items():
        print(f"{r} / scratch: {statistics.median(v):.2f}x  ({', '.join(f'{x:.2f}' for x in v)})")
    if args.equal_wall_s > 0:
        result["equal_wall"] = equal_wall(data, args.work, recipes, rates, args)
    result["loadavg_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")
    if args.figure is not None and "equal_wall" in result:
        plot([result], args.figure)


if __name__ == "__main__":
    main()
