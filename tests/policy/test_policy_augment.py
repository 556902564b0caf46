import numpy as np
import pytest
import torch
from tests.helpers.policy import make_episodes

from mavp.data import features as F
from mavp.geometry import wrap_angle
from mavp.policy.augment import PoseNoise, random_shift
from mavp.policy.samples import ArrayDataset, BatchMaker, FrameTable
from mavp.policy.variants import get_variant

CAMS = ("head_left", "wrist_left", "wrist_right")


def test_noise_statistics_and_yaw_wrap_near_pi():
    noise = PoseNoise(0.02, 0.05, 0.3)
    poses = np.tile([1.0, -2.0, np.pi - 1e-3], (20000, 1))
    out = noise(poses, np.random.default_rng(0))
    assert (out[:, 2] > -np.pi).all() and (out[:, 2] <= np.pi).all()
    assert (out[:, 2] < 0).mean() > 0.4                      # about half wrapped past +pi
    err = np.stack([out[:, 0] - 1.0, out[:, 1] + 2.0, wrap_angle(out[:, 2] - poses[:, 2])], 1)
    np.testing.assert_allclose(err.std(axis=0), [0.02, 0.05, 0.3], rtol=0.03)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.01)
    again = noise(poses, np.random.default_rng(0))
    np.testing.assert_array_equal(out, again)                # seeded


def test_torch_generator_path_wraps_too():
    noise = PoseNoise(0.0, 0.0, 0.5)
    poses = torch.tensor([[0.0, 0.0, -np.pi + 1e-3]]).repeat(1000, 1)
    a = noise(poses, torch.Generator().manual_seed(1))
    b = noise(poses, torch.Generator().manual_seed(1))
    assert torch.equal(a, b)
    assert (a[:, 2] > -np.pi).all() and (a[:, 2] <= np.pi).all() and (a[:, 2] > 0).any()
    assert (a[:, :2] == 0).all()


def test_sigma_from_dataset_meta_or_a_clear_error():
    meta = {"sigma_x_m": 0.01, "sigma_y_m": 0.02, "sigma_yaw_rad": 0.005, "samples": 40}
    assert PoseNoise.from_meta(meta) == PoseNoise(0.01, 0.02, 0.005)
    with pytest.raises(ValueError, match="pose_noise_sigma"):
        PoseNoise.from_meta(None)
    with pytest.raises(ValueError, match=">= 0"):
        PoseNoise(-1.0, 0.0, 0.0)


def test_augmentation_keeps_the_absolute_targets_with_relative_labels():
    """With relative targets the labels are offsets from the perturbed input, so decoding them
    with that input gives exactly the demonstrated absolute targets (Eq. 7)."""
    from mavp.policy.variants import BASE_SLICE, targets_from_relative

    eps = make_episodes(2, length=12)
    ds = ArrayDataset(eps)
    spec = get_variant("map-pose-aug", relative_targets=True)
    table = FrameTable(ds, [0, 1], spec, CAMS, (32, 24), progress=False)
    norm = table.compute_stats(horizon=4)
    clean = BatchMaker(table, norm, horizon=4)
    noisy = BatchMaker(table, norm, horizon=4, pose_noise=PoseNoise(0.05, 0.05, 0.2))
    frames = np.arange(len(table))
    a, b = clean(frames, np.random.default_rng(0)), noisy(frames, np.random.default_rng(0))
    for key in ("images", "state", "action_pad"):
        assert torch.equal(a[key], b[key]), key
    absolute = []
    for batch in (a, b):
        phys = norm.decode("action", batch["action"].double()).numpy()
        pose = norm.decode("pose", batch["pose"].double()).numpy()
        phys[..., BASE_SLICE] = targets_from_relative(phys[..., BASE_SLICE], pose)
        absolute.append(phys)
    np.testing.assert_allclose(absolute[0], absolute[1], atol=1e-4)
    rows, _ = table.chunk_rows(frames, 4)
    np.testing.assert_allclose(absolute[0][..., :2], table.actions[rows][..., :2], atol=1e-4)


def test_augmentation_changes_only_the_pose_input():
    eps = make_episodes(2, length=12)
    eps[0].frames[F.BASE_POSE_MAP][:, 2] = np.pi - 1e-3      # at the wrap-around
    ds = ArrayDataset(eps)
    spec = get_variant("map-pose-aug", relative_targets=False)
    table = FrameTable(ds, [0, 1], spec, CAMS, (32, 24), progress=False)
    norm = table.compute_stats()
    clean = BatchMaker(table, norm, horizon=4)
    noisy = BatchMaker(table, norm, horizon=4, pose_noise=PoseNoise(0.05, 0.05, 0.2))
    frames = np.arange(len(table))
    a, b = clean(frames, np.random.default_rng(0)), noisy(frames, np.random.default_rng(0))
    for key in ("images", "state", "action", "action_pad"):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["pose"], b["pose"])
    pose_noisy = norm.decode("pose", b["pose"].double()).numpy()
    assert (pose_noisy[:, 2] > -np.pi).all() and (pose_noisy[:, 2] <= np.pi).all()
    assert (pose_noisy[:12, 2] < 0).any()                    # wrapped past +pi
    assert np.abs(wrap_angle(pose_noisy[:, 2] - table.pose[:, 2])).max() < 1.5
    # the table's own arrays are never modified
    np.testing.assert_array_equal(table.pose[:12, 2], eps[0].frames[F.BASE_POSE_MAP][:, 2])


def test_arm_state_noise_changes_only_the_arm_joints_of_the_state_input():
    eps = make_episodes(2, length=12)
    spec = get_variant("map-pose", relative_targets=False)
    table = FrameTable(ArrayDataset(eps), [0, 1], spec, CAMS, (32, 24), progress=False)
    norm = table.compute_stats()
    clean = BatchMaker(table, norm, horizon=4)
    noisy = BatchMaker(table, norm, horizon=4, arm_state_noise=0.05)
    frames = np.arange(len(table))
    a, b = clean(frames, np.random.default_rng(0)), noisy(frames, np.random.default_rng(0))
    for key in ("images", "pose", "action", "action_pad"):
        assert torch.equal(a[key], b[key]), key
    state = norm.decode("state", b["state"].double()).numpy()
    diff = state - table.state
    arms = np.r_[np.arange(*F.STATE_SLICES["left_arm"].indices(18)),
                 np.arange(*F.STATE_SLICES["right_arm"].indices(18))]
    rest = np.setdiff1d(np.arange(18), arms)
    assert np.abs(diff[:, rest]).max() < 1e-5
    assert 0.03 < diff[:, arms].std() < 0.07
    assert torch.equal(noisy(frames)["state"], a["state"])  # no rng (validation): no noise
    with pytest.raises(ValueError, match="arm_state_noise"):
        BatchMaker(table, norm, horizon=4, arm_state_noise=-1.0)


def test_random_shift_is_a_seeded_translation():
    img = torch.arange(2 * 3 * 6 * 8, dtype=torch.float32).reshape(2, 3, 6, 8)
    a = random_shift(img, 2, torch.Generator().manual_seed(0))
    b = random_shift(img, 2, torch.Generator().manual_seed(0))
    assert a.shape == img.shape and torch.equal(a, b)
    off = torch.randint(0, 5, (2, 2), generator=torch.Generator().manual_seed(0))
    padded = torch.nn.functional.pad(img, (2, 2, 2, 2), mode="replicate")
    for i in range(2):
        r, c = off[i].tolist()
        assert torch.equal(a[i], padded[i, :, r:r + 6, c:c + 8])
    assert random_shift(img, 0, torch.Generator()) is img
