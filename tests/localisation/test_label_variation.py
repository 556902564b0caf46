"""The label-variation diagnostic (Fig. 5) on two demonstrations whose gaps are known by
construction: the same straight drive 1 cm apart, from start poses 30 cm apart, one with 5%
odometry scale drift and half the speed of the other; and the q1 table that shows it beside
Q1-Q3's differences."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavp.data import Dataset, DatasetWriter
from mavp.data import features as F
from mavp.localisation.label_variation import label_variation

FPS = 10.0
CAMERAS = {"head_left": (12, 16)}


def _episode(x0: float, y: float, speed: float, odom_scale: float, t: int) -> dict:
    """A drive along +x in the map at ``speed`` from (x0, y), yaw 0; episode-local odometry
    (identity at the start) that measures ``odom_scale`` times the distance driven."""
    x = x0 + speed * np.arange(t) / FPS
    truth = np.stack([x, np.full(t, y), np.zeros(t)], axis=1)
    odom = np.stack([odom_scale * (x - x0), np.zeros(t), np.zeros(t)], axis=1)
    frames = {k: np.zeros((t, dim), np.float32) for k, (dim, _) in F.VECTOR_FEATURES.items()}
    frames[F.ODOM_POSE] = odom.astype(np.float32)
    frames[F.BASE_POSE_MAP] = truth.astype(np.float32)
    frames[F.ACTION][:, F.ACTION_PARTS[F.BASE_VELOCITY]] = [speed, 0.0, 0.0]
    gt = {F.GT_BASE_POSE: truth, F.GT_SIM_QPOS: np.zeros((t, 25)), F.GT_STEPS_DONE: np.zeros((t, 3), np.uint8)}
    return {"frames": frames, "timestamps": np.arange(t) / FPS, "images": {"head_left": np.zeros((t, 12, 16, 3),
                                                                                              np.uint8)},
            "task": "synthetic", "success": True, "ground_truth": gt}


def _write(root, with_map: bool = True):
    feats = dict(F.VECTOR_FEATURES)
    if with_map:
        feats[F.BASE_POSE_MAP] = (3, F.POSE_NAMES)
    eps = [_episode(0.0, 0.0, 0.2, 1.0, 50), _episode(-0.3, 0.01, 0.1, 1.05, 130)]
    with DatasetWriter(root, FPS, CAMERAS, feats, mavp_meta={"sim": {"task": "synthetic"}}) as w:
        for e in eps:
            if not with_map:
                e["frames"].pop(F.BASE_POSE_MAP)
            w.add_episode(**e)
    return Dataset(root)


def test_gaps_in_the_three_frames_and_the_label_fractions(tmp_path):
    ds = _write(tmp_path / "data")
    out = label_variation(ds, every_n_frames=1, radius_m=0.015, out_dir=tmp_path / "lv")
    assert out["reference"] == "simulator ground truth" and out["pairs"] > 20
    # nearby pairs lie 1 cm apart across the drive (the reference), up to 1.5 cm along it
    assert 1.0 <= out["median_gap_reference_cm"] <= 1.5
    assert out["median_gap_map_cm"] == pytest.approx(out["median_gap_reference_cm"], abs=1e-4)  # map = truth
    # the 30 cm between the starts, plus the drift: 5% of the 0.3-1.3 m the second demo has driven
    assert 31.5 < out["median_gap_raw_odometry_cm"] < 36.5
    # aligned at the first frame, only the drift is left (1.5-6.4 cm, 1 cm across)
    assert 3.0 < out["median_gap_aligned_odometry_cm"] < 5.0
    # the speeds differ by 0.1 m/s everywhere; neither stops
    assert out["velocity_label_differs_fraction"] == 1.0 and out["stop_move_label_differs_fraction"] == 0.0
    saved = json.loads((tmp_path / "lv" / "label_variation.json").read_text())
    assert saved["pairs"] == out["pairs"] and (tmp_path / "lv" / "label_variation.png").stat().st_size > 1000


def test_no_nearby_pairs_and_no_map_pose_are_clear(tmp_path):
    ds = _write(tmp_path / "data")
    out = label_variation(ds, radius_m=0.001)  # the drives are 1 cm apart: nothing is this near
    assert out["pairs"] == 0 and out["median_gap_map_cm"] is None and out["velocity_label_differs_fraction"] is None
    with pytest.raises(ValueError, match="relabel"):
        label_variation(_write(tmp_path / "raw", with_map=False))


def test_q1_table_states_q1_to_q3_differences_and_fig5(tmp_path):
    from mavp.eval.experiments import PROFILES, VARIANT_ROWS, relabel_unit, units_for
    from mavp.eval.tables import table_q1
    from mavp.eval.units import Cache

    p = PROFILES["tiny"]
    task = p.tasks[0]
    units = units_for("q1", p)
    assert [u.stage for u in units] == ["eval"] * len(VARIANT_ROWS) + ["relabel"]
    assert units[-1].key == relabel_unit(p, task, "map").key and units[-1].config["source"] == "map"
    cache = Cache(tmp_path / "cache")
    successes = {"velocity": 0, "odometry-pose": 1, "map-pose-no-input": 4, "velocity-with-pose": 2, "map-pose": 8,
                 "map-pose-aug": 9}
    for u in units[:-1]:
        k = successes[u.deps[0].config["variant"]]
        d = cache.path(u)
        d.mkdir(parents=True)
        (d / "eval.json").write_text(json.dumps({"rollouts": 10, "successes": k, "success_rate": k / 10,
                                                 "success_ci95": [0.0, 1.0]}))
        track = [[0.0, 0.0, 0.0], [0.5, 0.2, 0.1]]
        (d / "rollouts.json").write_text(json.dumps({"rollouts": [{"trajectory": track, "success": i < k}
                                                                  for i in range(10)]}))
    _write(cache.path(units[-1]))
    (tmp_path / "q1").mkdir()
    t = table_q1(cache, p, tmp_path / "q1")
    by_pair = {(c["a"], c["b"]): c for c in t["extra"]["comparisons"][task]}
    central = by_pair[("map-pose-aug", "velocity")]
    assert central["difference"] == pytest.approx(90) and central["excludes_zero"]
    assert central["ci95"][0] == pytest.approx(49, abs=1) and central["ci95"][1] == pytest.approx(98, abs=1)
    q3 = by_pair[("map-pose", "map-pose-no-input")]
    assert q3["difference"] == pytest.approx(40) and not q3["excludes_zero"]  # 8/10 vs 4/10 cannot be told apart
    text = "\n".join(t["lines"])
    assert "| Q1 | `map-pose-aug` - `velocity` | +90 [+49, +98] (excludes 0) |" in text
    lv = t["extra"]["label_variation"][task]
    assert lv["pairs"] > 0 and lv["median_gap_raw_odometry_cm"] > lv["median_gap_map_cm"]
    assert f"| {task} | {lv['pairs']} |" in text
    assert "differ by more than 0.05 m/s, or whose stop/move labels (below 0.01 m/s: stopped) differ" in text
    assert (tmp_path / "q1" / "label_variation" / task / "label_variation.png").stat().st_size > 1000
    assert (tmp_path / "q1" / "base_trajectories.png").stat().st_size > 1000
