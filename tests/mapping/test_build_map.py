"""End to end: a small real map (2 demonstrations x 6 stereo pairs) built with pycolmap, its
folder, reruns, damage detection, pictures and the Table IV variants."""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest
from tests.helpers.mapping import small_config

from mavp.geometry import umeyama
from mavp.mapping import MapError, build_map, evaluate_reference_poses, load_map, show_map
from mavp.mapping.features import load_features
from mavp.mapping.layout import read_mask
from mavp.mapping.reconstruction import (
    colmap_log_level,
    moving_view_fraction,
    odometry_outliers,
    odometry_residuals,
    rebundle,
    repair_odometry_outliers,
)

STAGES = ["sampling", "arm_masks", "dynamic_masks", "combined_masks", "features", "pairs",
          "matching", "reconstruction"]


def test_full_map_is_complete_and_metric(full_map, dataset):
    m = load_map(full_map)
    q = m.quality
    assert q["complete"], q
    assert q["components"] == 1
    assert q["registered_images"] == q["selected_images"] == len(m.references["images"])
    assert q["mean_reprojection_error_px"] < 1.0
    ev = evaluate_reference_poses(m, dataset)  # SIMULATION ONLY ground truth
    assert ev["registered"] == q["selected_images"]
    assert ev["scale_error_pct"] < 2.0, ev
    assert ev["median_position_error_cm"] < 2.0, ev
    assert ev["gravity_error_deg"] < 1.0, ev
    # the map frame: the first reference base pose is the origin, the floor z = 0
    first = m.references["images"][0]
    map_from_base = m.map_from_cam(first["name"]) @ np.linalg.inv(first["base_from_cam"])
    np.testing.assert_allclose(map_from_base[:3, 3], 0.0, atol=0.01)
    assert map_from_base[2, 2] > 0.999


def test_meta_json_follows_the_contract(full_map):
    meta = json.loads((full_map / "meta.json").read_text())
    assert meta["format"] == "mavp-map" and meta["format_version"] == 1
    assert set(meta["source_dataset"]) >= {"path", "sha256", "episodes"}
    assert meta["source_dataset"]["sha256"].startswith("sha256:")
    assert meta["variant"] == "full"
    assert meta["features"] == "rootsift" and meta["matcher"] == "mutual-nn+ratio"
    assert np.asarray(meta["map_from_colmap"]).shape == (4, 4)
    assert set(meta["quality"]) >= {"complete", "components", "selected_images",
                                    "registered_images", "points", "mean_reprojection_error_px",
                                    "mean_track_length", "checks"}
    assert set(meta["timings_s"]) >= {"sampling", "arm_masks", "dynamic_masks", "features",
                                      "pairs", "matching", "reconstruction", "total"}
    assert {"references.json", "features.npz", "global_descriptors.npz",
            "sparse/images.bin", "sparse/points3D.bin"} <= set(meta["checksums"])
    assert meta["build_config"]["pairs_per_episode"] == 6


def test_no_kept_landmark_lies_mostly_in_dynamic_masks(full_map):
    m = load_map(full_map)
    rec = m.reconstruction
    xyz = np.array([p.xyz for p in rec.points3D.values()])
    views = [(rec.cameras[im.camera_id].img_from_cam, im.cam_from_world().matrix(),
              read_mask(m.layout.dynamic_mask_path(im.name)))
             for im in rec.images.values() if im.has_pose]
    limit = m.meta["build_config"]["max_moving_view_fraction"]
    assert (moving_view_fraction(xyz, views) <= limit).all()
    assert isinstance(m.quality["moving_landmarks_removed"], int)


def test_rebundle_pulls_a_displaced_frame_back(full_map):
    """After moving landmarks are deleted the model is bundle-adjusted again (``rebundle``,
    intrinsics and rig fixed): a rig frame knocked 3 cm off returns to where the other frames
    and the landmarks put it."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(load_map(full_map).layout.sparse_dir))
    ids = sorted(rec.reg_frame_ids())

    def centres():
        out = {}
        for f in ids:
            T = rec.frames[f].rig_from_world
            R, t = T.rotation.matrix(), np.asarray(T.translation)
            out[f] = -R.T @ t
        return out

    before = centres()
    moved = ids[len(ids) // 2]
    T = rec.frames[moved].rig_from_world
    rec.frames[moved].rig_from_world = pycolmap.Rigid3d(T.rotation, np.asarray(T.translation) + [0.03, 0.0, 0.0])
    rebundle(rec, num_threads=1)
    after = centres()
    others = [f for f in ids if f != moved]
    # the adjustment's gauge may shift the whole model slightly: compare after fitting the others
    R, t, _ = umeyama(np.stack([after[f] for f in others]), np.stack([before[f] for f in others]),
                      with_scale=False)
    back = np.linalg.norm(R @ after[moved] + t - before[moved])
    assert back < 0.005, f"the displaced frame is still {back * 100:.2f} cm off after rebundle"


def test_rebundle_logs_nothing_and_keeps_the_level_when_colmap_is_quiet(full_map, capfd):
    """pycolmap's bundle adjustment resets COLMAP's log level to INFO and logs a heading: under
    ``colmap_log_level(quiet=True)`` neither reaches the terminal nor outlives the call."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(load_map(full_map).layout.sparse_dir))
    capfd.readouterr()
    with colmap_log_level(quiet=True):
        rebundle(rec, num_threads=1)
        level = pycolmap.logging.minloglevel
    err = capfd.readouterr().err
    assert level == 2, f"COLMAP's log level is {level} after rebundle, not 2 (errors only)"
    assert "bundle adjustment" not in err.lower(), err[-2000:]


def _frame_centres(rec) -> dict[int, np.ndarray]:
    out = {}
    for f in rec.reg_frame_ids():
        T = rec.frames[f].rig_from_world
        out[f] = -T.rotation.matrix().T @ np.asarray(T.translation)
    return out


def _knock(rec, frame_id: int, metres) -> None:
    import pycolmap

    T = rec.frames[frame_id].rig_from_world
    rec.frames[frame_id].rig_from_world = pycolmap.Rigid3d(T.rotation, np.asarray(T.translation) + metres)


def test_a_frame_the_odometry_contradicts_is_put_back(full_map):
    """A rig frame 40 cm from where the wheel odometry puts it relative to its neighbours
    (as PnP can place a frame that sees only distant structure) is found, and only it; it is
    moved to the odometry's place and bundle-adjusted back to within a few mm of where it was.
    The built map passes the odometry check and lists what it repaired."""
    import pycolmap

    m = load_map(full_map)
    assert m.quality["checks"]["odometry_consistency"]["passed"], m.quality["checks"]
    assert m.quality["odometry_outliers_reseated"] == m.quality["odometry_outliers_removed"] == []
    refs = m.references
    rec = pycolmap.Reconstruction(str(m.layout.sparse_dir))
    res = odometry_residuals(rec, refs, 10.0, 3.0)
    assert set(res) == set(rec.reg_frame_ids()) and max(r["residual"] for r in res.values()) < 1.0
    same, out = repair_odometry_outliers(rec, refs, 10.0, 3.0, num_threads=1)
    assert same is rec and out == {"reseated": [], "removed": []}
    before = _frame_centres(rec)
    moved = sorted(before)[1]
    _knock(rec, moved, [0.0, 0.0, 0.4])
    assert odometry_residuals(rec, refs, 10.0, 3.0)[moved]["position_cm"] > 30
    assert odometry_outliers(rec, refs, 10.0, 3.0) == {moved}
    names = sorted(im.name for im in rec.images.values() if im.frame_id == moved)
    rec, out = repair_odometry_outliers(rec, refs, 10.0, 3.0, num_threads=1)
    assert out == {"reseated": names, "removed": []}
    after = _frame_centres(rec)
    others = [f for f in before if f != moved]
    R, t, _ = umeyama(np.stack([after[f] for f in others]), np.stack([before[f] for f in others]), with_scale=False)
    back = np.linalg.norm(R @ after[moved] + t - before[moved])
    assert back < 0.01, f"the re-seated frame is {back * 100:.2f} cm from where it was"
    assert max(r["residual"] for r in odometry_residuals(rec, refs, 10.0, 3.0).values()) < 1.0
    assert odometry_outliers(rec, refs, 10.0, 3.0) == set()
    _knock(rec, moved, [0.0, 0.0, 0.4])
    assert repair_odometry_outliers(rec, refs, None, 3.0) == (rec, {"reseated": [], "removed": []})  # None: no check


def test_a_frame_with_no_consistent_neighbour_is_dropped(full_map):
    """An episode whose frames all disagree with the odometry has nowhere to re-seat from (or
    a re-seat that does not hold): its frames are deregistered until what is left is
    consistent."""
    import pycolmap

    m = load_map(full_map)
    refs = m.references
    rec = pycolmap.Reconstruction(str(m.layout.sparse_dir))
    ep_of = {r["name"]: r["episode"] for r in refs["images"]}
    frames_of_ep0 = sorted({im.frame_id for im in rec.images.values() if ep_of[im.name] == 0 and im.has_pose})
    for k, f in enumerate(frames_of_ep0):  # every frame a different way off
        _knock(rec, f, [0.3 * np.cos(k), 0.3 * np.sin(k), 0.2 * (k % 3)])
    rec, out = repair_odometry_outliers(rec, refs, 10.0, 3.0, num_threads=1)
    assert out["removed"], out
    left = {im.frame_id for im in rec.images.values() if im.has_pose}
    assert len(left) < rec.num_frames() and set(frames_of_ep0) - left
    assert odometry_outliers(rec, refs, 10.0, 3.0) == set()


def test_reseat_tries_stop_after_three_that_fail(full_map, monkeypatch):
    """Frames whose wheel odometry is wrong, not their map pose: re-seated at the odometry's
    place, none holds. After MAX_FAILED_RESEATS such tries the other outliers are deregistered
    without one (each try is a global bundle adjustment)."""
    import copy

    import pycolmap

    from mavp.mapping import reconstruction as R

    m = load_map(full_map)
    refs = copy.deepcopy(m.references)
    rec = pycolmap.Reconstruction(str(m.layout.sparse_dir))
    fid_of = {im.name: im.frame_id for im in rec.images.values() if im.has_pose}
    frame = {fid_of[r["name"]]: (r["episode"], r["frame"]) for r in refs["images"] if r["name"] in fid_of}
    wrong: list[int] = []
    for ep in sorted({e for e, _ in frame.values()}):  # every third frame of each demo, away from its ends
        wrong += sorted((f for f in frame if frame[f][0] == ep), key=frame.get)[2:-2:3]
    assert len(wrong) > R.MAX_FAILED_RESEATS
    for r in refs["images"]:
        if fid_of.get(r["name"]) in wrong:
            r["odom_pose"] = list(np.asarray(r["odom_pose"], float) + [0.4, 0.0, 0.0])
    assert R.odometry_outliers(rec, refs, 10.0, 3.0) == set(wrong)
    tries, real = [], R.rebundle

    def counted(model, num_threads=-1):
        tries.append(1)
        return real(model, num_threads)

    monkeypatch.setattr(R, "rebundle", counted)
    rec, out = R.repair_odometry_outliers(rec, refs, 10.0, 3.0, num_threads=1)
    assert len(tries) == R.MAX_FAILED_RESEATS and out["reseated"] == []
    assert {fid_of[n] for n in out["removed"]} == set(wrong)
    assert R.odometry_outliers(rec, refs, 10.0, 3.0) == set()


def test_a_frame_the_checks_left_out_is_registered_again(full_map, tmp_path, monkeypatch):
    """A rig frame the checks after the mapper deregister (here forced, as the weak-link check
    drops one whose shared points a multi-threaded run left short) comes back: the mapper is
    continued from the checked model, the frame is registered against all of its points, and
    the map is whole again, the frame where it was, the quality listing it as re-registered."""
    import pycolmap

    from mavp.mapping import reconstruction as R
    from mavp.mapping.layout import MapLayout

    m = load_map(full_map)
    rec = pycolmap.Reconstruction(str(m.layout.sparse_dir))
    before = _frame_centres(rec)
    names = {im.name: im.frame_id for im in rec.images.values() if im.has_pose}
    victim = sorted(names)[len(names) // 2]  # one image's name: its frame is the one dropped
    dropped = sorted(n for n, f in names.items() if f == names[victim])
    folder = tmp_path / "map"
    shutil.copytree(full_map, folder)
    real, calls = R.prune_weak_frames, []

    def prune_one_more(model, min_links):
        weak = real(model, min_links)
        if not calls:  # the first check only: what a continuation registers stays
            ids = [im.frame_id for im in model.images.values() if im.name == victim and im.has_pose]
            for f in ids:
                model.deregister_frame(f)
            weak = sorted(set(weak) | set(dropped))
        calls.append(1)
        return weak

    monkeypatch.setattr(R, "prune_weak_frames", prune_one_more)
    c = small_config()
    info = R.reconstruct(MapLayout(folder), R.ReconstructionSettings(
        c.min_num_matches, 1, c.seed, c.min_frame_links, c.max_moving_view_fraction,
        c.odometry_tolerance_cm, c.odometry_tolerance_deg), show_progress=False)
    assert info["before_reregistering"]["registered"] == len(names) - len(dropped)
    assert set(dropped) <= set(info["reregistered"]), info["reregister_rounds"]
    assert info["weak_images"] == [] and info["components"][0] == len(names)
    after_rec = pycolmap.Reconstruction(str(MapLayout(folder).sparse_dir))
    assert {im.name for im in after_rec.images.values() if im.has_pose} == set(names)
    assert R.frame_links(after_rec)[names[victim]] >= c.min_frame_links
    after = _frame_centres(after_rec)
    others = [f for f in before if f != names[victim]]
    Rot, t, _ = umeyama(np.stack([after[f] for f in others]), np.stack([before[f] for f in others]),
                        with_scale=False)
    back = np.linalg.norm(Rot @ after[names[victim]] + t - before[names[victim]])
    assert back < 0.01, f"the re-registered frame is {back * 100:.2f} cm from where it was"


def test_no_feature_lies_in_a_masked_pixel(full_map):
    m = load_map(full_map)
    feats = load_features(m.layout.features_path)
    arm_pixels = 0
    for r in m.references["images"]:
        f = feats[r["name"]]
        keep = read_mask(m.layout.keep_mask_path(r["name"]))
        arm = read_mask(m.layout.arm_mask_path(r["name"]))
        cam = m.references["cameras"][r["role"]]
        assert keep.shape == (cam["height"], cam["width"])  # never a silently ignored mask
        px = np.floor(f.keypoints).astype(int)
        assert keep[px[:, 1], px[:, 0]].all()
        arm_pixels += int(arm[px[:, 1], px[:, 0]].sum())
        assert not (keep & arm).any()
    assert arm_pixels == 0


def test_rerun_skips_finished_stages(full_map, dataset):
    before = json.loads((full_map / "meta.json").read_text())
    t0 = time.perf_counter()
    build_map(dataset, full_map, "full", small_config(), progress=False)
    assert time.perf_counter() - t0 < 20
    after = json.loads((full_map / "meta.json").read_text())
    assert after["skipped_stages"] == STAGES
    assert after["checksums"] == before["checksums"]


def test_damaged_map_fails_naming_the_file(full_map, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(full_map, broken)
    with open(broken / "features.npz", "r+b") as f:
        f.seek(100)
        f.write(b"\x00damage\x00")
    with pytest.raises(MapError, match=r"features\.npz: checksum mismatch"):
        load_map(broken)
    (broken / "sparse" / "points3D.bin").unlink()
    meta = json.loads((broken / "meta.json").read_text())
    del meta["checksums"]["features.npz"]
    (broken / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(MapError, match=r"points3D\.bin: missing"):
        load_map(broken)
    meta["format_version"] = 99
    (broken / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(MapError, match="format version 99"):
        load_map(broken)
    (broken / "meta.json").unlink()
    with pytest.raises(MapError, match=r"meta\.json: missing"):
        load_map(broken)
    with pytest.raises(MapError, match="no such map folder"):
        load_map(tmp_path / "nothing")


def test_show_map_writes_pictures(full_map, tmp_path):
    files = show_map(full_map, tmp_path / "show")
    names = {f.name for f in files}
    assert {"topdown.png", "masks.png"} <= names
    assert all(f.stat().st_size > 10_000 for f in files if f.suffix == ".png")


def _variant(full_map, tmp_path, name):
    out = tmp_path / name
    shutil.copytree(full_map, out)  # finished stages with unchanged settings are reused
    build_map(load_map(full_map).meta["source_dataset"]["path"], out, name, small_config(),
              progress=False)
    return load_map(out)


def test_variant_temporal_only_cannot_join_demonstrations(full_map, tmp_path):
    m = _variant(full_map, tmp_path, "temporal-only")
    assert set(m.meta["pairs"]["by_source"]) == {"temporal", "stereo"}
    assert m.meta["skipped_stages"] == STAGES[:5]
    q = m.quality
    assert not q["complete"]
    assert q["registered_images"] < q["selected_images"] or q["components"] > 1


def test_variant_no_temporal_and_nn_matching(full_map, tmp_path):
    full = load_map(full_map)
    m = _variant(full_map, tmp_path, "no-temporal")
    assert set(m.meta["pairs"]["by_source"]) == {"retrieval", "stereo"}
    n = _variant(full_map, tmp_path, "nn-matching")
    assert n.meta["matcher"] == "mutual-nn"
    assert n.meta["skipped_stages"] == STAGES[:6]
    assert n.meta["matching"]["raw_matches_mean"] > full.meta["matching"]["raw_matches_mean"]


def test_variant_no_arm_mask_keeps_arm_features(full_map, tmp_path):
    m = _variant(full_map, tmp_path, "no-arm-mask")
    assert m.meta["skipped_stages"] == STAGES[:3]
    feats = load_features(m.layout.features_path)
    on_arm = 0
    for r in m.references["images"]:
        px = np.floor(feats[r["name"]].keypoints).astype(int)
        on_arm += int(read_mask(m.layout.arm_mask_path(r["name"]))[px[:, 1], px[:, 0]].sum())
    assert on_arm > 100
