"""Pair selection per variant, the variants themselves, and the mutual-NN matchers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavp.mapping.config import VARIANTS, MapConfig, get_variant
from mavp.mapping.layout import image_name
from mavp.mapping.matching import mutual_nn
from mavp.mapping.pairs import retrieval_pairs, select_pairs, stereo_pairs, temporal_pairs
from mavp.mapping.retrieval import GlobalDescriptors, Vocabulary


def _refs(episodes=(0, 1), frames=(0, 10, 20, 30)):
    images, fr = [], []
    for e in episodes:
        for t in frames:
            for role in ("left", "right"):
                images.append({"name": image_name(role, e, t), "role": role, "episode": e,
                               "frame": t})
            fr.append({"episode": e, "frame": t, "left": image_name("left", e, t),
                       "right": image_name("right", e, t)})
    return {"images": images, "frames": fr}


def _descriptors(refs):
    # Image k of demo 0 looks like image k of demo 1 (one-hot on the frame), both cameras.
    names = sorted(r["name"] for r in refs["images"])
    frame = {r["name"]: r["frame"] for r in refs["images"]}
    vecs = np.zeros((len(names), 4), np.float32)
    for i, n in enumerate(names):
        vecs[i, frame[n] // 10] = 1.0
        vecs[i] += 0.01 * i  # break ties deterministically
        vecs[i] /= np.linalg.norm(vecs[i])
    return GlobalDescriptors(names, vecs, Vocabulary(np.zeros((4, 4), np.float32),
                                                     np.ones(4, np.float32)))


def test_temporal_pairs_stay_in_one_camera_and_demo():
    refs = _refs()
    pairs = temporal_pairs(refs["images"], window=2)
    # per (demo, camera): 4 frames, window 2 -> (0,1) (0,2) (1,2) (1,3) (2,3) = 5 pairs
    assert len(pairs) == 2 * 2 * 5
    for a, b in pairs:
        assert a.split("/")[0] == b.split("/")[0]
        assert a.split("_")[0][-4:] == b.split("_")[0][-4:]
    assert (image_name("left", 0, 0), image_name("left", 0, 20)) in pairs
    assert (image_name("left", 0, 0), image_name("left", 0, 30)) not in pairs


def test_stereo_pairs_are_the_same_time_step():
    refs = _refs()
    pairs = stereo_pairs(refs["frames"])
    assert len(pairs) == 8
    assert all(a.replace("left", "right") == b for a, b in pairs)


def test_retrieval_pairs_link_demonstrations_only():
    refs = _refs()
    gd = _descriptors(refs)
    pairs = retrieval_pairs(refs["images"], gd, top_k=2)
    episode = {r["name"]: r["episode"] for r in refs["images"]}
    assert pairs and all(episode[a] != episode[b] for a, b in pairs)
    frame = {r["name"]: r["frame"] for r in refs["images"]}
    # the best matches are the same phase of the other demo
    assert all(frame[a] == frame[b] for a, b in pairs)


@pytest.mark.parametrize("variant,expected", [
    ("full", {"temporal", "retrieval", "stereo"}),
    ("no-arm-mask", {"temporal", "retrieval", "stereo"}),
    ("temporal-only", {"temporal", "stereo"}),
    ("no-temporal", {"retrieval", "stereo"}),
    ("nn-matching", {"temporal", "retrieval", "stereo"}),
])
def test_pair_sources_per_variant(variant, expected):
    refs = _refs()
    v = get_variant(variant)
    chosen = select_pairs(refs, _descriptors(refs), v.temporal_pairs, v.retrieval_pairs,
                          v.stereo_pairs, temporal_window=2, top_k=2)
    sources = {s for srcs in chosen.values() for s in srcs}
    assert sources == expected
    if "retrieval" not in expected:  # no pair crosses demonstrations
        assert all(a.split("_")[0][-4:] == b.split("_")[0][-4:] for a, b in chosen)


def test_each_variant_changes_one_component():
    full = dataclasses.asdict(VARIANTS["full"])
    for name, v in VARIANTS.items():
        changed = [k for k, val in dataclasses.asdict(v).items()
                   if k not in ("name", "description") and val != full[k]]
        assert len(changed) == (0 if name == "full" else 1), (name, changed)
    cfg = MapConfig()
    assert VARIANTS["nn-matching"].matcher(cfg) == "mutual-nn"
    assert VARIANTS["full"].matcher(cfg) == "mutual-nn+ratio"
    with pytest.raises(ValueError, match="unknown map variant"):
        get_variant("no-such-variant")


def test_mutual_nn_and_ratio_test():
    rng = np.random.default_rng(0)
    d0 = rng.normal(size=(50, 16)).astype(np.float32)
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    perm = rng.permutation(50)
    d1 = d0[perm] + 0.05 * rng.normal(size=(50, 16)).astype(np.float32)
    # an ambiguous pair: two near copies of d0[0] in d1
    d1 = np.concatenate([d1, d0[:1] + 0.05 * rng.normal(size=(1, 16)).astype(np.float32)])
    d1 /= np.linalg.norm(d1, axis=1, keepdims=True)
    plain = mutual_nn(d0, d1, None)
    ratio = mutual_nn(d0, d1, 0.8)
    inv = np.argsort(perm)
    assert all(j == inv[i] or j == 50 for i, j in plain)
    assert len(plain) >= 49
    assert 0 not in ratio[:, 0]  # the ambiguous feature fails the ratio test
    assert set(map(tuple, ratio)) <= set(map(tuple, plain))
    assert mutual_nn(d0[:0], d1, 0.8).shape == (0, 2)


def test_mutual_nn_matches_the_distance_matrix_reference():
    """The plain computation on the whole squared-distance matrix (argmin both ways, the two
    smallest of each row for the ratio test) gives the same matches, near-duplicates included."""
    rng = np.random.default_rng(1)

    def reference(d0, d1, ratio):
        dist2 = np.maximum(2.0 - 2.0 * (d0 @ d1.T), 0.0)
        nn01, nn10 = np.argmin(dist2, axis=1), np.argmin(dist2, axis=0)
        i = np.arange(len(d0))
        ok = nn10[nn01] == i
        if ratio is not None:
            two = np.sort(dist2, axis=1)[:, :2]
            ok &= two[:, 0] < ratio ** 2 * two[:, 1]
        return np.stack([i[ok], nn01[ok]], 1)

    for n0, n1 in ((300, 250), (40, 2)):
        d0 = np.abs(rng.normal(size=(n0, 128))).astype(np.float32)
        d1 = np.concatenate([d0[rng.permutation(n0)[: n1 // 2]] + 0.02 * rng.normal(size=(n1 // 2, 128)),
                             np.abs(rng.normal(size=(n1 - n1 // 2, 128)))]).astype(np.float32)
        d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
        d1 /= np.linalg.norm(d1, axis=1, keepdims=True)
        for ratio in (0.8, None):
            np.testing.assert_array_equal(mutual_nn(d0, d1, ratio), reference(d0, d1, ratio))


def test_config_validation_says_what_to_fix():
    with pytest.raises(ValueError, match="pairs_per_episode"):
        MapConfig(pairs_per_episode=1)
    with pytest.raises(ValueError, match="features must be one of"):
        MapConfig(features="orb")
    with pytest.raises(ValueError, match="works on features"):
        MapConfig(matcher="lighterglue")
    with pytest.raises(ValueError, match="episodes"):
        MapConfig(episodes=(0, 0))
    assert MapConfig(episodes=[0, 1]).episodes == (0, 1)  # lists from JSON / YAML
    cfg = MapConfig(episodes=(2, 5))
    assert MapConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown keys"):
        MapConfig.from_dict({"nope": 1})
