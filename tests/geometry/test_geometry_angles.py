import numpy as np
import pytest

from mavp.geometry import angle_difference, unwrap_angles, wrap_angle


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (np.pi, np.pi),
        (-np.pi, np.pi),
        (3 * np.pi, np.pi),
        (-3 * np.pi, np.pi),
        (2 * np.pi, 0.0),
        (np.pi + 0.1, -np.pi + 0.1),
        (-np.pi + 0.1, -np.pi + 0.1),
        (np.deg2rad(190.0), np.deg2rad(-170.0)),
        (np.deg2rad(-190.0), np.deg2rad(170.0)),
        (100.0, 100.0 - 32 * np.pi),
    ],
)
def test_wrap_angle_cases(angle, expected):
    out = wrap_angle(angle)
    assert isinstance(out, float)
    assert out == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_range_on_arrays():
    rng = np.random.default_rng(0)
    a = rng.uniform(-50.0, 50.0, size=(40, 25))
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    # Same angle: differs by a multiple of 2 pi.
    k = (a - w) / (2 * np.pi)
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


def test_wrap_angle_tiny_negative_multiple_of_two_pi_does_not_give_minus_pi():
    w = wrap_angle(np.array([-1e-20, 1e-20, -np.pi * (1 + 1e-16)]))
    assert np.all(w > -np.pi)


def test_angle_difference_short_way():
    assert angle_difference(np.deg2rad(-179.0), np.deg2rad(179.0)) == pytest.approx(
        np.deg2rad(2.0)
    )
    assert angle_difference(np.deg2rad(179.0), np.deg2rad(-179.0)) == pytest.approx(
        np.deg2rad(-2.0)
    )


def test_unwrap_angles_continuous():
    yaw = wrap_angle(np.linspace(0.0, 4 * np.pi, 50))
    np.testing.assert_allclose(unwrap_angles(yaw), np.linspace(0.0, 4 * np.pi, 50), atol=1e-12)
