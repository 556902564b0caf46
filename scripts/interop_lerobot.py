"""The checks of scripts/interop_lerobot.sh, both ways between mavp and the real LeRobot package.

Run by that script only (not a pytest module): each subcommand runs in one environment.

    SIDE_ENV/bin/python scripts/interop_lerobot.py lerobot WORK   # LeRobot's venv (Python >= 3.12)
    .venv/bin/python scripts/interop_lerobot.py mavp WORK         # mavp's venv
    SIDE_ENV/bin/python scripts/interop_lerobot.py bench-lerobot WORK --steps N --batch B --threads T
    .venv/bin/python scripts/interop_lerobot.py bench-mavp WORK --steps N --batch B --threads T --out JSON

WORK holds mavp_a and mavp_b (two mavp recordings); the lerobot step writes LeRobot's datasets
beside them. Every check prints ``PASS name: what`` or ``FAIL name: why``; the exit status is
the number of failures (capped at 100).
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
import traceback
from pathlib import Path

FAILURES: list[str] = []

# LeRobot ACT sized like mavp's `cpu` ACT preset (d_model 128, 4 heads, ff 512, 2 encoder and
# 2 VAE layers, latent 32, chunk 30) on the same three cameras at the preset's 64 x 48. LeRobot's
# backbone is a ResNet-18 (no smaller one is offered), left untrained: no weights download here.
BENCH_CAMERAS = ("head_left", "wrist_left", "wrist_right")
BENCH_IMAGE_HW = (48, 64)
LEROBOT_ACT = {"dim_model": 128, "n_heads": 4, "dim_feedforward": 512, "n_encoder_layers": 2,
               "n_decoder_layers": 1, "n_vae_encoder_layers": 2, "latent_dim": 32, "chunk_size": 30,
               "n_action_steps": 30, "pretrained_backbone_weights": None}


def check(name: str, fn) -> object:
    """Run one check: PASS with what it returned (a string), or FAIL with the reason."""
    try:
        result = fn()
    except Exception as e:  # every failure is reported, the other checks still run
        FAILURES.append(name)
        print(f"FAIL {name}: {type(e).__name__}: {e}", flush=True)
        if "--debug" in sys.argv:
            traceback.print_exc()
        return None
    print(f"PASS {name}: {result}", flush=True)
    return result


def expect(cond: bool, message: str) -> None:
    if not cond:
        raise AssertionError(message)


# ------------------------------------------------------------------------------ LeRobot side
class _Warnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def lerobot_side(work: Path) -> None:
    import numpy as np
    import pyarrow.parquet as pq
    import torch
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata, aggregate_datasets

    warnings = _Warnings()
    logging.getLogger().addHandler(warnings)
    a, b = work / "mavp_a", work / "mavp_b"
    n_eps = {p: json.loads((p / "meta" / "info.json").read_text())["total_episodes"] for p in (a, b)}

    def metadata():
        warnings.messages.clear()
        meta = LeRobotDatasetMetadata("mavp/a", root=a)
        expect(meta.total_episodes == n_eps[a], f"{meta.total_episodes} episodes, info.json says {n_eps[a]}")
        action = meta.features["action"]
        expect(action["shape"] == [21] or tuple(action["shape"]) == (21,), f"action shape {action['shape']}")
        expect(len(action["names"]) == 21, f"action names {action['names']}")
        expect(len(meta.camera_keys) == 4, f"cameras {meta.camera_keys}")
        for key in ("action", "observation.state", meta.camera_keys[0]):
            expect(all(q in meta.stats[key] for q in ("q01", "q99", "mean", "std")),
                   f"stats[{key}] has {sorted(meta.stats[key])}")
        unknown = [m for m in warnings.messages if "Unknown fields" in m]
        expect(not unknown, f"LeRobot warned: {unknown}")
        return f"{meta.total_episodes} episodes, {meta.total_frames} frames, {len(meta.camera_keys)} cameras, " \
               f"action names {action['names'][:3]}..., stats with quantiles, no warning"

    check("lerobot-metadata-of-mavp", metadata)
    meta = LeRobotDatasetMetadata("mavp/a", root=a)
    fps = meta.fps
    cam0 = meta.camera_keys[0]

    def frames():
        ds = LeRobotDataset("mavp/a", root=a)
        expect(len(ds) == meta.total_frames, f"{len(ds)} frames, metadata says {meta.total_frames}")
        table = pq.read_table(sorted((a / "data").rglob("*.parquet"))[-1]).to_pydict()
        row = len(table["index"]) - 1
        item = ds[int(table["index"][row])]
        expect(np.allclose(item["action"].numpy(), np.asarray(table["action"][row])),
               "action of the last frame differs from the parquet row")
        expect(np.allclose(item["observation.state"].numpy(), np.asarray(table["observation.state"][row])),
               "observation.state differs from the parquet row")
        img = item[cam0]
        expect(img.dtype == torch.float32 and img.shape[0] == 3 and 0 <= float(img.min()) <= float(img.max()) <= 1,
               f"{cam0}: {img.dtype} {tuple(img.shape)}")
        return f"{len(ds)} frames; last frame's action and state equal the parquet row; {cam0} {tuple(img.shape)}"

    check("lerobot-frames-of-mavp", frames)

    def deltas():
        dt = {"action": [i / fps for i in range(10)], cam0: [-1 / fps, 0.0], "observation.state": [-1 / fps, 0.0]}
        ds = LeRobotDataset("mavp/a", root=a, delta_timestamps=dt)
        item = ds[5]
        expect(tuple(item["action"].shape) == (10, 21), f"action {tuple(item['action'].shape)}")
        expect(tuple(item[cam0].shape[:2]) == (2, 3), f"{cam0} {tuple(item[cam0].shape)}")
        loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True,
                                             generator=torch.Generator().manual_seed(0))
        batch = next(iter(loader))
        expect(tuple(batch["action"].shape) == (4, 10, 21), f"batch action {tuple(batch['action'].shape)}")
        expect("action_is_pad" in batch, "no action_is_pad in the batch")
        return f"delta_timestamps item action {tuple(item['action'].shape)}, {cam0} {tuple(item[cam0].shape)}; " \
               f"DataLoader batch action {tuple(batch['action'].shape)}"

    check("lerobot-delta-timestamps-and-dataloader", deltas)

    ab = work / "mavp_ab"

    def aggregate():
        aggregate_datasets(["mavp/a", "mavp/b"], "mavp/ab", roots=[a, b], aggr_root=ab)
        m = LeRobotDatasetMetadata("mavp/ab", root=ab)
        expect(m.total_episodes == n_eps[a] + n_eps[b], f"{m.total_episodes} episodes")
        ds_ab, ds_b = LeRobotDataset("mavp/ab", root=ab), LeRobotDataset("mavp/b", root=b)
        first_b = int(m.episodes["dataset_from_index"][n_eps[a]])
        x, y = ds_ab[first_b], ds_b[0]
        expect(np.allclose(x["action"].numpy(), y["action"].numpy()), "b's first action moved")
        diff = float((x[cam0] - y[cam0]).abs().max())
        expect(diff < 2 / 255, f"b's first {cam0} frame differs by {diff:.3f} after aggregation")
        return f"{m.total_episodes} episodes in {ab.name}; b's first frame (index {first_b}) equal, " \
               f"image max diff {diff:.4f}"

    check("lerobot-aggregate-mavp", aggregate)

    def train():
        out = work / "lerobot_train"
        cmd = [str(Path(sys.executable).parent / "lerobot-train"), "--dataset.repo_id=mavp/a",
               f"--dataset.root={a}", "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
               "--policy.pretrained_backbone_weights=null", "--policy.dim_model=128",
               "--policy.dim_feedforward=512", "--policy.n_heads=4", "--policy.chunk_size=10",
               "--policy.n_action_steps=10", "--steps=3", "--batch_size=2", "--num_workers=0",
               "--log_freq=1", "--save_checkpoint=false", f"--output_dir={out}", "--trackio.enable=false"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        log = r.stdout + r.stderr
        (work / "lerobot_train.log").write_text(log)
        expect(r.returncode == 0, f"lerobot-train exited {r.returncode}: {log.strip().splitlines()[-3:]}")
        losses = [ln for ln in log.splitlines() if "loss:" in ln]
        expect(losses, "lerobot-train logged no loss (log in lerobot_train.log)")
        return f"lerobot-train ACT 3 steps on CPU in {time.perf_counter() - t0:.0f} s; last: {losses[-1].strip()[-90:]}"

    check("lerobot-train-act-on-mavp", train)

    # LeRobot's own writer: a copy of mavp_a (then of mavp_b), with videos and with images in parquet.
    src = LeRobotDataset("mavp/a", root=a)
    src_b = LeRobotDataset("mavp/b", root=b)
    keep = ["observation.state", "observation.odom_pose", "action"]

    def features_of(use_videos: bool) -> dict:
        feats = {k: {"dtype": "float32", "shape": tuple(meta.features[k]["shape"]), "names": meta.features[k]["names"]}
                 for k in keep}
        for key in meta.camera_keys:
            feats[key] = {"dtype": "video" if use_videos else "image", "shape": tuple(meta.features[key]["shape"]),
                          "names": ["height", "width", "channels"]}
        return feats

    def write(name: str, source, use_videos: bool) -> Path:
        root = work / name
        ds = LeRobotDataset.create(f"lerobot/{name}", fps=int(round(fps)), features=features_of(use_videos),
                                   root=root, robot_type="mavp_sim", use_videos=use_videos)
        current = None
        for i in range(len(source)):
            item = source[i]
            e = int(item["episode_index"])
            if current is not None and e != current:
                ds.save_episode()
            current = e
            frame = {k: item[k].numpy() for k in keep}
            for key in meta.camera_keys:
                frame[key] = (item[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            frame["task"] = item["task"]
            ds.add_frame(frame)
        ds.save_episode()
        ds.finalize()
        return root

    def writer(name, source, use_videos):
        def run():
            root = write(name, source, use_videos)
            m = LeRobotDatasetMetadata(f"lerobot/{name}", root=root)
            expect(m.total_frames == len(source), f"{m.total_frames} frames written, source has {len(source)}")
            return f"{root.name}: {m.total_episodes} episodes, {m.total_frames} frames, use_videos={use_videos}"
        return run

    check("lerobot-writer-video", writer("lerobot_video", src, True))
    check("lerobot-writer-images-in-parquet", writer("lerobot_images", src, False))
    check("lerobot-writer-video-b", writer("lerobot_video_b", src_b, True))

    def aggregate_lerobot():
        root = work / "lerobot_aggr"
        aggregate_datasets(["lerobot/lerobot_video", "lerobot/lerobot_video_b"], "lerobot/aggr",
                           roots=[work / "lerobot_video", work / "lerobot_video_b"], aggr_root=root)
        m = LeRobotDatasetMetadata("lerobot/aggr", root=root)
        expect(m.total_episodes == n_eps[a] + n_eps[b], f"{m.total_episodes} episodes")
        return f"{root.name}: {m.total_episodes} episodes, {m.total_frames} frames"

    check("lerobot-aggregate-lerobot-written", aggregate_lerobot)
    (work / "lerobot_side.json").write_text(json.dumps({"episodes": {"mavp_a": n_eps[a], "mavp_b": n_eps[b]}}))


# ------------------------------------------------------------------------------ mavp side
def mavp_side(work: Path, repo: Path) -> None:
    import shutil

    import numpy as np
    import yaml

    from mavp.data import Dataset
    from mavp.data import features as F

    n = json.loads((work / "lerobot_side.json").read_text())["episodes"]
    expected = {"mavp_a": n["mavp_a"], "mavp_b": n["mavp_b"], "mavp_ab": n["mavp_a"] + n["mavp_b"],
                "lerobot_video": n["mavp_a"], "lerobot_images": n["mavp_a"], "lerobot_video_b": n["mavp_b"],
                "lerobot_aggr": n["mavp_a"] + n["mavp_b"]}
    for name, episodes in expected.items():
        def info(name=name, episodes=episodes):
            r = subprocess.run([sys.executable, "-m", "mavp.cli.main", "dataset", "info", str(work / name), "--json"],
                               capture_output=True, text=True)
            expect(r.returncode == 0, f"mavp dataset info exited {r.returncode}: {r.stderr.strip()[-300:]}")
            got = json.loads(r.stdout)
            expect(got["episodes"] == episodes, f"{got['episodes']} episodes, expected {episodes}; "
                                                f"incomplete {got.get('incomplete')}")
            expect(not got.get("incomplete"), f"incomplete: {got['incomplete']}")
            return f"{got['episodes']} episodes, {got['frames']} frames, none incomplete"
        check(f"mavp-info-{name}", info)

    def sources(name):
        """(source dataset, its episode) for each episode of a dataset LeRobot wrote from mavp_a
        (then mavp_b, where aggregated)."""
        a, b = Dataset(work / "mavp_a"), Dataset(work / "mavp_b")
        out = [(a, i) for i in a.episode_indices]
        return out + [(b, i) for i in b.episode_indices] if name.endswith(("_ab", "_aggr")) else out

    def reads(name, camera="wrist_left"):
        def run():
            ds = Dataset(work / name)
            pairs = sources(name)
            expect(ds.episode_indices == list(range(len(pairs))), f"episodes {ds.episode_indices}")
            worst = 0.0
            for index, (src, i) in enumerate(pairs):
                x, y = ds.episode(index), src.episode(i)
                for key in (F.ACTION, F.STATE):
                    expect(np.array_equal(x.frames[key], y.frames[key]), f"episode {index}'s {key} differs")
                if camera in ds.cameras:
                    got, ref = ds.images(index, camera), src.images(i, camera)
                    expect(got.shape == ref.shape, f"episode {index}'s {camera}: {got.shape} vs {ref.shape}")
                    worst = max(worst, float(np.abs(got.astype(int) - ref.astype(int)).mean()))
            lossy = name.startswith("lerobot_")   # LeRobot's writer re-encodes (AV1)
            expect(worst < (12 if lossy else 0.5), f"{camera} mean abs difference {worst:.2f}")
            images = (f"{camera} {'(re-encoded) ' if lossy else ''}mean abs difference {worst:.2f} / 255"
                      if camera in ds.cameras else "images in parquet are not videos: mavp-import reads them")
            return (f"{len(pairs)} episodes: action and state equal to the mavp originals; {images}; "
                    f"file_check {ds.file_check}")
        return run

    check("mavp-reads-lerobot-aggregated-mavp", reads("mavp_ab"))
    check("mavp-reads-lerobot-written-video", reads("lerobot_video"))
    check("mavp-reads-lerobot-written-images-in-parquet", reads("lerobot_images"))
    check("mavp-reads-lerobot-aggregated-lerobot", reads("lerobot_aggr"))

    def truncated():
        # The aggregated dataset keeps mavp's size columns of its sources, which mavp does not
        # use for another tool's dataset; a cut file must still be caught (LeRobot's videos
        # are faststart: the moov box first, so the file still opens).
        cut = work / "mavp_ab_cut"
        for name in ("data", "wrist_left"):
            shutil.rmtree(cut, ignore_errors=True)
            shutil.copytree(work / "mavp_ab", cut)
            ds = Dataset(cut)
            expect(ds.file_check == "structure", f"file_check {ds.file_check!r}")
            path = ds.file_path(0, name)
            sharing = [i for i in ds.episode_indices if ds.file_path(i, name) == path]
            size = path.stat().st_size
            with open(path, "r+b") as f:
                f.truncate(size - size // 10)
            bad = Dataset(cut).unreadable
            expect(sharing and set(sharing) <= set(bad) and all(str(path) in bad[i] for i in sharing),
                   f"{path} cut by 10%: unreadable {bad}")
        shutil.rmtree(cut)
        return "a data file and a (faststart) video of mavp_ab, each cut by 10%, make the episodes in them unreadable"

    check("mavp-catches-truncation-in-lerobot-aggregated", truncated)

    robot = {
        "schema": "mavp.robot/1", "robot_type": "mavp_sim",
        "calibration": str(repo / "examples" / "robot" / "calibration.yaml"),
        "control_hz": float(Dataset(work / "mavp_a").fps), "max_gap_s": 0.5, "success": True,
        "cameras": {cam: {"feature": f"observation.images.{cam}"} for cam in F.CAMERAS},
        "state": {part: {"feature": F.STATE, "names": F.STATE_NAMES[sl]} for part, sl in F.STATE_SLICES.items()},
        "odometry": {"feature": F.ODOM_POSE},
        "base_velocity": {"feature": F.ACTION, "names": F.ACTION_PART_NAMES[F.BASE_VELOCITY]},
        "action": {"arm": {"feature": F.ACTION, "names": F.ACTION_PART_NAMES[F.ARM]},
                   "gripper": {"feature": F.ACTION, "names": F.ACTION_PART_NAMES[F.GRIPPER]},
                   "torso": {"feature": F.ACTION, "names": F.ACTION_PART_NAMES[F.TORSO]}},
    }
    robot["state"]["gripper"].update({"open": [0.0, 0.0], "closed": [1.0, 1.0]})
    config = work / "robot_lerobot.yaml"
    config.write_text(yaml.safe_dump(robot, sort_keys=False))
    for name in ("lerobot_video", "lerobot_images", "lerobot_aggr"):
        def imp(name=name):
            out = work / f"imported_{name}"
            shutil.rmtree(out, ignore_errors=True)
            r = subprocess.run([sys.executable, "-m", "mavp.cli.main", "dataset", "import", str(work / name),
                                "--config", str(config), "--out", str(out), "--json"], capture_output=True, text=True)
            expect(r.returncode == 0, f"mavp dataset import exited {r.returncode}: {r.stderr.strip()[-300:]}")
            got, src = Dataset(out), Dataset(work / "mavp_a")
            expect(len(got.episode_indices) == expected[name], f"{len(got.episode_indices)} episodes imported")
            x, y = got.episode(0), src.episode(0)
            m = min(len(x.frames[F.ACTION]), len(y.frames[F.ACTION]))
            err = float(np.abs(x.frames[F.STATE][:m] - y.frames[F.STATE][:m]).max())
            expect(err < 1e-4, f"episode 0's state differs from mavp_a's by {err}")
            cam = "wrist_left"
            diff = float(np.abs(got.images(0, cam)[:m].astype(int) - src.images(0, cam)[:m].astype(int)).mean())
            expect(diff < 12, f"episode 0's {cam} differs from mavp_a's by {diff:.2f} / 255 on average")
            return (f"{len(got.episode_indices)} episodes; episode 0's state within {err:.1e} of the original, "
                    f"{cam} mean abs difference {diff:.2f} / 255")
        check(f"mavp-import-{name}", imp)


# ------------------------------------------------------------------------------ samples/s
def bench_lerobot(work: Path, steps: int, batch: int, threads: int) -> None:
    import numpy as np
    import torch
    import torchvision.transforms.v2 as T
    from lerobot.configs.types import FeatureType
    from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.policies import make_pre_post_processors
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.utils.feature_utils import dataset_to_policy_features

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    load_start = _load()
    root = work / "mavp_a"
    meta = LeRobotDatasetMetadata("mavp/a", root=root)
    feats = dataset_to_policy_features(meta.features)
    cams = [f"observation.images.{c}" for c in BENCH_CAMERAS]
    inputs = {k: f for k, f in feats.items() if k == "observation.state" or k in cams}
    for k in cams:
        inputs[k] = type(inputs[k])(type=FeatureType.VISUAL, shape=(3, *BENCH_IMAGE_HW))
    outputs = {k: f for k, f in feats.items() if f.type is FeatureType.ACTION}
    cfg = ACTConfig(input_features=inputs, output_features=outputs, device="cpu", **LEROBOT_ACT)
    policy = ACTPolicy(cfg)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    delta = {"action": [i / meta.fps for i in range(cfg.chunk_size)]}
    ds = LeRobotDataset("mavp/a", root=root, delta_timestamps=delta,
                        image_transforms=T.Resize(BENCH_IMAGE_HW, antialias=True))
    loader = torch.utils.data.DataLoader(ds, batch_size=batch, shuffle=True, num_workers=0, drop_last=True,
                                         generator=torch.Generator().manual_seed(0))
    optim = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4, weight_decay=1e-4)
    params = sum(p.numel() for p in policy.parameters())
    data_s, step_s, it = [], [], iter(loader)
    policy.train()
    for step in range(steps + 2):   # two warm-up steps, not counted
        t0 = time.perf_counter()
        try:
            raw = next(it)
        except StopIteration:
            it = iter(loader)
            raw = next(it)
        raw = {k: v for k, v in raw.items() if k in inputs or k in outputs or k.endswith("_is_pad")
               or k in ("task", "index", "episode_index")}
        b = pre(raw)
        t1 = time.perf_counter()
        loss, _ = policy.forward(b)
        optim.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optim.step()
        t2 = time.perf_counter()
        if step >= 2:
            data_s.append(t1 - t0)
            step_s.append(t2 - t1)
    total = np.add(data_s, step_s)
    result = {"policy": "LeRobot ACT", "params": params, "config": {k: v for k, v in LEROBOT_ACT.items()},
              "vision_backbone": cfg.vision_backbone, "cameras": list(BENCH_CAMERAS), "image_hw": BENCH_IMAGE_HW,
              "batch_size": batch, "threads": threads, "steps_timed": steps,
              "samples_per_s": batch / float(np.median(total)),
              "samples_per_s_update_only": batch / float(np.median(step_s)),
              "median_data_s": float(np.median(data_s)), "median_update_s": float(np.median(step_s)),
              "load_average_start": load_start, "load_average_end": _load(),
              "loss_last": float(loss), "versions": _versions(["lerobot", "torch", "torchvision", "torchcodec",
                                                                  "datasets", "av", "numpy"])}
    print(json.dumps(result, indent=2))
    (work / "bench_lerobot.json").write_text(json.dumps(result, indent=2))


def _load() -> str:
    """The 1, 5 and 15 min load averages now (the host is shared: they go with every figure)."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _versions(names: list[str]) -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for n in names:
        try:
            out[n] = version(n)
        except PackageNotFoundError:
            out[n] = None
    return out


def bench_mavp(work: Path, steps: int, batch: int, threads: int, out: Path, load: str) -> None:
    import os
    import platform

    import numpy as np
    import torch

    from mavp.policy.train import train_policy
    from mavp.provenance import dependency_versions, machine_info

    torch.set_num_threads(threads)
    load_start = _load()
    run = train_policy(work / "mavp_a", work / "mavp_train", policy="act", variant="velocity", steps=steps + 10,
                       overrides={"batch_size": batch, "num_threads": threads, "log_every": 5, "progress": False,
                                  "checkpoint_every": steps + 10, "eval_every": steps + 10, "autocast": "none"})
    rows = [json.loads(ln) for ln in (Path(run) / "metrics.jsonl").read_text().splitlines()]
    rates = [r["samples_per_s"] for r in rows if "samples_per_s" in r][1:]   # the first window warms up
    from mavp.policy.runtime import load_policy

    params = sum(p.numel() for p in load_policy(run).model.parameters())
    mavp = {"policy": "mavp ACT (cpu preset, variant velocity: state + 3 cameras -> action)", "params": params,
            "batch_size": batch, "threads": threads, "steps": steps + 10, "autocast": "none",
            "samples_per_s": float(np.median(rates)), "windows": rates,
            "load_average_start": load_start, "load_average_end": _load()}
    lerobot = json.loads((work / "bench_lerobot.json").read_text())
    result = {"schema": "mavp.bench_interop/1", "dataset": str(work / "mavp_a"),
              "load_average_at_start": load, "mavp": mavp, "lerobot": lerobot,
              "dependency_versions": dependency_versions(), "machine": machine_info(),
              "host": platform.node(), "cpu_count": os.cpu_count()}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=str))
    print(f"mavp ACT {mavp['samples_per_s']:.1f} samples/s ({params / 1e6:.2f} M params); LeRobot ACT "
          f"{lerobot['samples_per_s']:.1f} samples/s end to end, {lerobot['samples_per_s_update_only']:.1f} "
          f"update only ({lerobot['params'] / 1e6:.2f} M params); batch {batch}, {threads} thread(s); {out}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("side", choices=["lerobot", "mavp", "bench-lerobot", "bench-mavp"])
    p.add_argument("work", type=Path)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--load", default="")
    p.add_argument("--debug", action="store_true")
    args = p.parse_args()
    repo = Path(__file__).resolve().parent.parent
    if args.side == "lerobot":
        lerobot_side(args.work)
    elif args.side == "mavp":
        mavp_side(args.work, repo)
    elif args.side == "bench-lerobot":
        bench_lerobot(args.work, args.steps, args.batch, args.threads)
    else:
        bench_mavp(args.work, args.steps, args.batch, args.threads, args.out, args.load)
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed: {', '.join(FAILURES)}", flush=True)
    return min(len(FAILURES), 100)


if __name__ == "__main__":
    sys.exit(main())
