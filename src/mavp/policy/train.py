"""Training stage: a dataset in, a run folder out (config.json, metrics.jsonl, checkpoints).

    run = train_policy("data_map/", "runs/act_map_pose", policy="act", variant="map-pose")

Calling it again on the same folder resumes from the newest checkpoint (a killed run loses
at most one checkpoint interval); a finished run returns at once. ``steps`` larger than the
recorded one extends a finished run. Everything random comes from ``seed``: on the CPU two
runs with the same inputs give bit-identical weights (and EMA weights, for DP / FM), with or
without an interruption. Under torchrun (``distributed.py``) the same call trains with one
process per rank; rank 0 writes the run folder.

With a frozen encoder (``overrides={"encoder.frozen": "encoder.safetensors"}``, see
``frozen.py`` and ``pretrain.py``) the file is copied into the run (``frozen_encoder.safetensors``,
its sha256 in config.json's ``frozen_encoder``), the features of every frame are computed once
(cached under ``train.feature_cache``, default ``RUN/features/<encoder key>/``; how long that
took in ``RUN/features.json``) and each step trains only the policy on them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

import mavp
from mavp.policy import checkpoint as ckpt_io
from mavp.policy import distributed
from mavp.policy.augment import PoseNoise, random_shift
from mavp.policy.ema import EMA
from mavp.policy.encoder import images_to_float
from mavp.policy.families import build_policy, chunk_size, obs_steps, uses_ema
from mavp.policy.frozen import (
    FROZEN_FILE,
    FeatureCache,
    FrozenEncoder,
    frozen_record,
    load_frozen_encoder,
    load_run_encoder,
)
from mavp.policy.normalize import Normalizer
from mavp.policy.presets import build, resolve, resolve_autocast
from mavp.policy.samples import ArrayDataset, BatchMaker, EpisodeArrays, FrameTable
from mavp.policy.variants import ACTION_PARTS, get_variant

CONFIG_SCHEMA = "mavp.train_config/1"
# Fields that may differ when a run is continued: they change how, not what, is trained.
_RESUMABLE = {"steps", "progress", "num_threads", "log_every", "feature_cache"}


def train_policy(dataset_path_or_arrays, out_dir, policy: str = "act",
                 variant: str = "map-pose", preset: str = "cpu", steps: int | None = None,
                 seed: int = 0, overrides: dict | None = None, skip_unreadable: bool = False) -> Path:
    """Train (or resume) a policy; returns the run folder.

    dataset_path_or_arrays: a dataset folder (``mavp.data.Dataset``), a Dataset-like object,
    or a sequence of ``EpisodeArrays``. policy: "act" | "dp" | "fm". overrides: ``{"lr": 3e-4,
    "act.d_model": 64, "pose_input": "none", ...}`` (see ``presets.resolve``). ``out_dir`` must
    be new, empty or a run folder (``is_run_folder``); one without a finished checkpoint starts
    over. An unreadable episode is an error unless ``skip_unreadable``.
    """
    from mavp.io_safety import claim_output_dir

    out = claim_output_dir(out_dir, is_run_folder, f"training run (config.json of schema {CONFIG_SCHEMA!r})")
    ds, dataset_ref = _open_dataset(dataset_path_or_arrays)
    call = _plain({"policy": policy, "variant": variant, "preset": preset, "seed": seed,
                   "dataset": dataset_ref, "overrides": overrides or {}})
    old = _read_run_config(out)
    if old is not None and ckpt_io.latest_checkpoint(out) is None:
        old = None  # nothing trained yet (e.g. a start that failed): start over with this call
    if old is not None:
        # A run continues as recorded, even if a preset's defaults have changed since.
        _check_same_call(old.get("call") or _legacy_call(old), call, out)
        hyper = json.loads(json.dumps(old["hyper"]))
        resumable = {k: v for k, v in (overrides or {}).items()
                     if k.removeprefix("train.") in _RESUMABLE}
        hyper["train"].update({k.removeprefix("train."): v for k, v in resumable.items()})
        if steps is not None:
            hyper["train"]["steps"] = int(steps)
        hyper["train"] = dataclasses.asdict(build("train", hyper["train"]))
    else:
        hyper = resolve(policy, preset, steps, overrides)
    spec = get_variant(variant, **hyper["variant"])
    tcfg, enc = build("train", hyper["train"]), build("encoder", hyper["encoder"])
    if tcfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(f"train.device={tcfg.device!r} but CUDA is not available; pass "
                           "overrides={'device': 'cpu'} or use preset='cpu'")
    missing_cams = [c for c in enc.cameras if c not in ds.cameras]
    if missing_cams:
        raise ValueError(f"dataset has cameras {ds.cameras}, policy needs {missing_cams}; "
                         "set overrides={'cameras': [...]}")

    if old is not None:
        train_eps, val_eps = old["episodes"]["train"], old["episodes"]["val"]
        skipped = old["episodes"]["skipped_failed"]
    else:
        train_eps, val_eps, skipped = _split_episodes(ds, tcfg, seed, skip_unreadable)
    noise = None
    if spec.pose_noise:
        sigma = tcfg.pose_noise_sigma
        if old is not None:
            noise = PoseNoise(**old["pose_noise"])
        elif sigma is not None:
            noise = PoseNoise(*sigma)
        else:
            noise = PoseNoise.from_meta(ds.mavp_meta("localisation_noise"))
    config = {
        "schema": CONFIG_SCHEMA, "mavp_version": mavp.__version__,
        "policy": policy, "variant": variant, "variant_spec": dataclasses.asdict(spec),
        "preset": preset, "seed": seed, "hyper": _plain(hyper),
        "dataset": dataset_ref, "fps": float(ds.fps), "map": ds.mavp_meta("map"),
        "episodes": {"train": train_eps, "val": val_eps, "skipped_failed": skipped},
        "action_layout": {k: [s.start, s.stop] for k, s in ACTION_PARTS.items()},
        "pose_noise": dataclasses.asdict(noise) if noise is not None else None,
        "call": call,
    }
    if old is not None:
        config["map"] = old.get("map")
    frozen = None
    if enc.frozen is not None:
        if old is not None and old.get("frozen_encoder"):
            config["frozen_encoder"] = old["frozen_encoder"]
            frozen = load_run_encoder(out, old["frozen_encoder"])
        else:
            frozen = load_frozen_encoder(enc.frozen)
            config["frozen_encoder"] = frozen_record(frozen)

    last = ckpt_io.latest_checkpoint(out)
    state = ckpt_io.read_state(last) if last is not None else None
    if state is not None and state["step"] >= tcfg.steps:
        return out
    ctx = distributed.setup(tcfg.device)  # every rank has read the folder before rank 0 writes
    _train(out, ds, config, tcfg, enc, spec, policy, hyper, train_eps, val_eps, noise, state,
           last, seed, ctx, frozen)
    distributed.barrier(ctx)              # no rank returns before the checkpoint is written
    return out


def _train(out, ds, config, tcfg, enc, spec, policy, hyper, train_eps, val_eps, noise, state,
           last, seed, ctx, frozen: FrozenEncoder | None = None) -> None:
    # what train.autocast ("auto": bf16 where the hardware has it) came to on this machine
    config["autocast"] = resolve_autocast(tcfg.autocast, tcfg.device)
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        if frozen is not None and not (out / FROZEN_FILE).is_file():
            tmp = out / (FROZEN_FILE + ".tmp")
            shutil.copyfile(frozen.source, tmp)
            tmp.replace(out / FROZEN_FILE)
        (out / "config.json").write_text(json.dumps(config, indent=1))

    progress = tcfg.progress and ctx.is_main
    t0 = time.perf_counter()
    cache = None
    extra = {}
    if frozen is not None:
        cache = FeatureCache(tcfg.feature_cache if tcfg.feature_cache is not None
                             else out / "features")
        extra = {"frozen": frozen, "cache": cache, "shift_px": tcfg.image_shift_px,
                 "shift_seed": seed}
    table = FrameTable(ds, train_eps, spec, enc.cameras, enc.image_size, progress,
                       shifted_views=tcfg.feature_shift_views if frozen is not None else 0,
                       **extra)
    val_table = (FrameTable(ds, val_eps, spec, enc.cameras, enc.image_size, progress, **extra)
                 if val_eps else None)
    if frozen is not None and ctx.is_main:
        (out / "features.json").write_text(json.dumps({
            "encoder_key": frozen.key, "encoder_sha256": frozen.sha256,
            "cache": str(cache.root), "hits": cache.hits, "misses": cache.misses,
            "views": table.views, "frames": len(table) + (len(val_table) if val_table else 0),
            "wall_s": time.perf_counter() - t0}, indent=1))
    horizon = chunk_size(policy, hyper)
    norm = (Normalizer.from_json(state["normalizer"]) if state is not None
            else table.compute_stats(tcfg.min_std, horizon))
    if ctx.is_main:
        norm.save(out / "stats.json")
    n_obs = obs_steps(policy, hyper)
    make_batch = BatchMaker(table, norm, horizon, noise, n_obs, tcfg.arm_state_noise)
    val_batch = BatchMaker(val_table, norm, horizon, None, n_obs) if val_table is not None else None

    threads = torch.get_num_threads()
    if tcfg.num_threads > 0:
        torch.set_num_threads(tcfg.num_threads)
    try:
        with torch.random.fork_rng(devices=[]):
            _loop(out, config, tcfg, spec, policy, hyper, norm, make_batch, val_batch, state,
                  last, seed, ctx, frozen.feature_shape if frozen is not None else None)
    finally:
        torch.set_num_threads(threads)


def _latent_key(rank: int) -> str:
    return "gen_latent" if rank == 0 else f"gen_latent.rank{rank}"


def _loop(out, config, tcfg, spec, policy, hyper, norm, make_batch, val_batch, state, last,
          seed, ctx, feature_shape=None):
    torch.manual_seed(seed)  # model init and dropout; fork_rng restores the caller's state
    device = ctx.device(tcfg.device)
    model = build_policy(policy, hyper, spec, feature_shape).to(device)
    ema = None
    if uses_ema(policy, hyper):
        ema = EMA(model, hyper[policy]["ema_power"], hyper[policy]["ema_max_decay"])
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    np_rng = np.random.default_rng(seed)
    # "shift" draws for the whole global batch (the same on every rank); "latent" feeds the
    # objective's noise for this rank's slice, so it differs between ranks.
    gens = {"shift": torch.Generator().manual_seed(seed + 1),
            "latent": torch.Generator().manual_seed(seed + 2 + 1000 * ctx.rank)}
    step = 0
    if state is not None:
        ckpt_io.load_model(last, model)
        ckpt_io.load_optimizer(last, opt, state)
        rng = ckpt_io.load_rng(last)
        torch.set_rng_state(rng["torch_global"])
        gens["shift"].set_state(rng["gen_shift"])
        if _latent_key(ctx.rank) in rng:   # absent when resumed with more processes
            gens["latent"].set_state(rng[_latent_key(ctx.rank)])
        if ema is not None:
            weights = ckpt_io.load_weights(last, "ema")
            if weights is None:
                raise ValueError(f"{last} has no ema.safetensors but the run uses an EMA")
            ema.load_state_dict(weights)
        np_rng.bit_generator.state = state["rng"]["numpy"]
        step = int(state["step"])
    if ctx.is_main:
        _truncate_metrics(out / "metrics.jsonl", step)
    compute_losses = distributed.loss_fn(model, ctx, device)
    shard = ctx.shard(tcfg.batch_size) if ctx.enabled else None

    def save(at: int) -> None:
        latents = distributed.gather_states(ctx, gens["latent"].get_state())
        if not ctx.is_main:
            return
        rng = {"torch_global": torch.get_rng_state(), "gen_shift": gens["shift"].get_state(),
               **{_latent_key(r): s for r, s in enumerate(latents)}}
        body = {"config": config, "normalizer": norm.to_json(),
                "rng": {"seed": seed, "numpy": np_rng.bit_generator.state}}
        extra = {"ema": ema.state_dict()} if ema is not None else None
        ckpt_io.save_checkpoint(out, at, model, opt, body, rng, keep=tcfg.keep_checkpoints,
                                extra_weights=extra)

    val_frames = None
    if val_batch is not None:
        n_val = len(val_batch.table)
        pick = np.random.default_rng(seed + 3).permutation(n_val)[:tcfg.val_max_samples]
        val_frames = np.sort(pick)
    autocast = (torch.autocast(device.type, dtype=torch.bfloat16)
                if config["autocast"] == "bf16" else nullcontext())
    n_frames = len(make_batch.table)
    bar = tqdm(total=tcfg.steps, initial=step, desc=f"train {policy}/{config['variant']}",
               disable=not (tcfg.progress and ctx.is_main), dynamic_ncols=True)
    model.train()
    window_t, window_n, sums = time.perf_counter(), 0, {}
    with open(out / "metrics.jsonl", "a") if ctx.is_main else nullcontext() as metrics:
        while step < tcfg.steps:
            lr = _lr_at(step, tcfg)
            for g in opt.param_groups:
                g["lr"] = lr
            frames = np_rng.integers(0, n_frames, tcfg.batch_size)
            batch = _to_model(make_batch(frames, np_rng), device, tcfg.mask_padded_steps)
            if tcfg.image_shift_px > 0 and "images" in batch:
                shifted = random_shift(batch["images"].flatten(0, -4), tcfg.image_shift_px,
                                       gens["shift"])
                batch["images"] = shifted.unflatten(0, batch["images"].shape[:-3])
            if shard is not None:
                batch = {k: v[shard] for k, v in batch.items()}
            with autocast:
                losses = compute_losses(batch, gens["latent"])
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            if tcfg.grad_clip > 0:
                gn = torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
                losses["grad_norm"] = gn
            opt.step()
            step += 1
            if ema is not None:
                ema.update(model, step)
            window_n += tcfg.batch_size
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            log_now = step % tcfg.log_every == 0 or step == tcfg.steps
            if log_now and not ctx.is_main:
                window_n, sums = 0, {}  # rank 0 logs the losses of its own slice
            elif log_now:
                dt = time.perf_counter() - window_t
                n_steps = window_n // tcfg.batch_size
                row = {"step": step, "lr": lr, "samples_per_s": window_n / max(dt, 1e-9),
                       **{k: v / n_steps for k, v in sums.items()}}
                if ctx.enabled:
                    row["world_size"] = ctx.world_size
                metrics.write(json.dumps(row) + "\n")
                metrics.flush()
                bar.set_postfix(loss=f"{row['loss']:.4f}",
                                samples_s=f"{row['samples_per_s']:.0f}")
                window_t, window_n, sums = time.perf_counter(), 0, {}
            if ctx.is_main and val_frames is not None and (step % tcfg.eval_every == 0
                                                          or step == tcfg.steps):
                sampler = torch.Generator().manual_seed(seed + 4)   # same draws every time
                row = {"step": step, **evaluate(ema.module if ema is not None else model,
                                                val_batch, val_frames, device, norm, sampler)}
                model.train()
                metrics.write(json.dumps(row) + "\n")
                metrics.flush()
                bar.write(f"step {step}: val_l1 {row['val_l1']:.4f}")
                window_t = time.perf_counter()
            if step % tcfg.checkpoint_every == 0 or step == tcfg.steps:
                save(step)
                window_t = time.perf_counter()
            bar.update()
    bar.close()


@torch.no_grad()
def evaluate(model, make_batch: BatchMaker, frames: np.ndarray, device, norm: Normalizer,
             generator: torch.Generator | None = None, batch_size: int = 64) -> dict:
    """Validation of ``model.predict`` (ACT: z = 0; DP / FM: sampled from ``generator``):
    L1 on normalised actions, and errors in physical units."""
    model.eval()
    l1, n, arm_err, grip_err = 0.0, 0, 0.0, 0.0
    for i in range(0, len(frames), batch_size):
        batch = _to_model(make_batch(frames[i:i + batch_size]), device, False)
        pred = model.predict(batch, generator=generator).float()
        l1 += float((pred - batch["action"]).abs().mean()) * len(pred)
        n += len(pred)
        p, t = norm.decode("action", pred.cpu()), norm.decode("action", batch["action"].cpu())
        arm_err += float((p[..., ACTION_PARTS["arm"]] - t[..., ACTION_PARTS["arm"]]).abs()
                         .mean()) * len(pred)
        grip_err += float((p[..., ACTION_PARTS["gripper"]] - t[..., ACTION_PARTS["gripper"]])
                          .abs().mean()) * len(pred)
    return {"val_l1": l1 / n, "val_arm_mae_rad": arm_err / n, "val_gripper_mae": grip_err / n}


def _to_model(batch: dict, device, keep_pad: bool) -> dict:
    out = {k: v.to(device) for k, v in batch.items() if k != "action_pad" or keep_pad}
    if "images" in out:
        out["images"] = images_to_float(out["images"])
    return out


def _lr_at(step: int, tcfg) -> float:
    if step < tcfg.warmup_steps:
        return tcfg.lr * (step + 1) / tcfg.warmup_steps
    if tcfg.schedule == "constant":
        return tcfg.lr
    progress = (step - tcfg.warmup_steps) / max(1, tcfg.steps - tcfg.warmup_steps)
    cos = 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
    return tcfg.lr * (tcfg.min_lr_ratio + (1 - tcfg.min_lr_ratio) * cos)


def _open_dataset(src):
    if isinstance(src, (str, Path)):
        try:
            from mavp.data import Dataset
        except ImportError as e:
            raise ImportError("mavp.data.Dataset is not available; pass episodes in memory "
                              "(a list of EpisodeArrays) instead") from e
        return Dataset(src), str(Path(src).resolve())
    if isinstance(src, Sequence) and all(isinstance(e, EpisodeArrays) for e in src):
        src = ArrayDataset(list(src))
    return src, str(getattr(src, "root", "<in-memory>"))


def _split_episodes(ds, tcfg, seed: int, skip_unreadable: bool = False
                    ) -> tuple[list[int], list[int], list[int]]:
    from mavp.data.reader import readable_episodes

    indices = readable_episodes(ds, skip_unreadable, "train")
    skipped = [] if tcfg.include_failed else [i for i in indices if not ds.episode(i).success]
    usable = [i for i in indices if i not in skipped]
    if not usable:
        raise ValueError(f"no usable episodes ({len(skipped)} failed ones skipped; "
                         "set overrides={'include_failed': True} to train on them)")
    n_val = 0
    if tcfg.val_fraction > 0 and len(usable) >= 5:
        n_val = max(1, round(tcfg.val_fraction * len(usable)))
    order = np.random.default_rng(seed).permutation(len(usable))
    val = sorted(usable[j] for j in order[:n_val])
    return [i for i in usable if i not in val], val, skipped


def is_run_folder(out: str | Path) -> bool:
    """Whether ``out`` holds a training run: its config.json (written first) of this schema."""
    from mavp.io_safety import json_field

    return json_field(Path(out) / "config.json", "schema") == CONFIG_SCHEMA


def _read_run_config(out: Path) -> dict | None:
    path = out / "config.json"
    if not path.is_file():
        return None
    try:
        config = json.loads(path.read_text())
        if not isinstance(config, dict) or not isinstance(config.get("hyper"), dict):
            raise ValueError("no 'hyper' section")
    except (OSError, ValueError) as e:
        raise ckpt_io.CheckpointError(f"{path}: not a readable run config ({e}); restore it, or train "
                                      "into a new folder") from None
    return config


def _check_same_call(old: dict, new: dict, out: Path) -> None:
    """Raise unless ``new`` repeats ``old``'s arguments; how a run is watched may change."""
    def essential(call: dict) -> dict:
        # compare only what ``old`` recorded: runs from before overrides were kept lack them
        call = {k: call.get(k) for k in old}
        if "overrides" in call:
            call["overrides"] = {k: v for k, v in (call["overrides"] or {}).items()
                                 if k.removeprefix("train.") not in _RESUMABLE}
        return call

    a, b = essential(old), essential(new)
    if a != b:
        diff = sorted(k for k in a if a[k] != b[k])
        raise ValueError(f"{out} holds a run started with different arguments "
                         f"({ {k: a[k] for k in diff} }); resume with the same arguments or "
                         "choose a new out_dir")


def _legacy_call(config: dict) -> dict:
    return {k: config.get(k) for k in ("policy", "variant", "preset", "seed", "dataset")}


def _plain(value):
    """JSON-normalised copy (tuples become lists), so that recorded and new values compare."""
    return json.loads(json.dumps(value))


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop rows logged after the checkpoint a run resumes from (they will be redone)."""
    if not path.is_file():
        return
    rows = [ln for ln in path.read_text().splitlines()
            if ln.strip() and json.loads(ln)["step"] <= step]
    path.write_text("".join(r + "\n" for r in rows))
