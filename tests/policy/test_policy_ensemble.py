import numpy as np
import pytest

from mavp.policy.ensemble import TemporalEnsembler


def _offline(chunks: np.ndarray, m: float) -> np.ndarray:
    """Every action from the whole table of predictions at once (ACT's all_time_actions)."""
    steps, horizon, dim = chunks.shape
    table = np.full((steps, steps + horizon, dim), np.nan)
    for s in range(steps):
        table[s, s:s + horizon] = chunks[s]
    out = []
    for t in range(steps):
        col = table[:, t]
        preds = col[~np.isnan(col[:, 0])]                    # oldest first
        w = np.exp(-m * np.arange(len(preds)))
        out.append((w[:, None] * preds).sum(0) / w.sum())
    return np.array(out)


def test_matches_an_offline_computation():
    rng = np.random.default_rng(0)
    chunks = rng.normal(size=(12, 4, 3))
    ens = TemporalEnsembler(m=0.3, chunk_size=4)
    online = np.array([ens.update(c) for c in chunks])
    np.testing.assert_allclose(online, _offline(chunks, 0.3), rtol=1e-12)


def test_hand_computed_third_step():
    ens = TemporalEnsembler(m=0.5, chunk_size=3)
    ens.update(np.array([[1.0], [2.0], [3.0]]))
    ens.update(np.array([[10.0], [20.0], [30.0]]))
    out = ens.update(np.array([[100.0], [200.0], [300.0]]))
    w = np.exp(-0.5 * np.arange(3))                          # oldest prediction weighs most
    assert out[0] == pytest.approx((w[0] * 3 + w[1] * 20 + w[2] * 100) / w.sum())
    ens.reset()
    assert ens.update(np.array([[7.0], [8.0], [9.0]]))[0] == 7.0


def test_angles_average_on_the_circle():
    ens = TemporalEnsembler(m=0.0, chunk_size=2, angle_dims=(1,))
    ens.update(np.array([[0.0, np.pi - 0.1], [0.0, np.pi - 0.1]]))
    out = ens.update(np.array([[2.0, -np.pi + 0.1], [0.0, 0.0]]))
    assert out[0] == pytest.approx(1.0)
    assert abs(abs(out[1]) - np.pi) < 1e-9                   # not 0, the naive mean


def test_rejects_bad_chunks():
    with pytest.raises(ValueError, match=r"\(4, D\)"):
        TemporalEnsembler(0.1, 4).update(np.zeros((3, 2)))


def test_newest_dims_take_the_newest_prediction_and_the_others_the_average():
    """A body-frame velocity (dim 0 here) goes stale as the robot moves: it takes the newest
    chunk's value, while an absolute target (dim 1) keeps the ensemble's average."""
    rng = np.random.default_rng(1)
    chunks = rng.normal(size=(9, 4, 2))
    both = TemporalEnsembler(m=0.3, chunk_size=4)
    newest = TemporalEnsembler(m=0.3, chunk_size=4, newest_dims=(0,))
    for t, c in enumerate(chunks):
        avg, out = both.update(c), newest.update(c)
        assert out[0] == c[0, 0]  # the chunk predicted now, at its first step
        assert out[1] == pytest.approx(avg[1], rel=1e-12)
        assert t == 0 or out[0] != pytest.approx(avg[0])
    with pytest.raises(ValueError, match=r"newest_dims \[2\] out of range for chunks of 2 dims"):
        TemporalEnsembler(0.1, 4, newest_dims=(2,)).update(np.zeros((4, 2)))


def test_ensemble_newest_names_action_parts():
    from mavp.policy.ensemble import check_ensemble_newest

    assert check_ensemble_newest("base, arm,base", True) == ("base", "arm")
    assert check_ensemble_newest(["gripper"], True) == ("gripper",) and check_ensemble_newest(None, False) == ()
    with pytest.raises(ValueError, match=r"unknown action parts \['wheels'\]; choose from \['base', 'torso'"):
        check_ensemble_newest(["wheels"], True)
    with pytest.raises(ValueError, match="needs temporal ensembling"):
        check_ensemble_newest(["base"], False)
