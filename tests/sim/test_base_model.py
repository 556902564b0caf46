"""The base error and odometry models."""

from __future__ import annotations

import numpy as np

from mavp.sim.base_model import BaseExecution, OdometryModel
from mavp.sim.params import load_sim_params, params_hash, without_base_error


def test_executed_velocity_has_latency_gain_and_limits():
    p = load_sim_params()["base"]
    base = BaseExecution(p, np.random.default_rng(0), 0.1)
    cmd = np.array([0.3, 0.0, 0.0])
    first = base.step(cmd)
    np.testing.assert_allclose(first, 0.0)  # one step of latency
    prev = first
    for _ in range(30):
        v = base.step(cmd)
        assert abs(v[0] - prev[0]) <= p["max_accel_xy"] * 0.1 + 1e-12  # acceleration limit
        assert np.hypot(v[0], v[1]) <= p["max_speed_xy"] + 1e-12
        prev = v
    # steady state differs from the command (gain error and bias), by a realistic amount
    assert 0.0 < abs(prev[0] - 0.3) < 0.1


def test_per_episode_errors_differ_between_seeds():
    p = load_sim_params()["base"]
    gains = [BaseExecution(p, np.random.default_rng(s), 0.1).gain for s in range(20)]
    assert np.std(np.array(gains)[:, 0]) > 0.02


def test_perfect_base_executes_the_command():
    p = without_base_error(load_sim_params())["base"]
    base = BaseExecution(p, np.random.default_rng(0), 0.1)
    for _ in range(20):
        v = base.step(np.array([0.05, -0.02, 0.1]))
    np.testing.assert_allclose(v, [0.05, -0.02, 0.1], atol=1e-12)


def test_odometry_starts_at_identity_and_drifts_slowly():
    p = load_sim_params()["odometry"]
    odo = OdometryModel(p, np.random.default_rng(1), 0.1)
    np.testing.assert_allclose(odo.pose, 0.0)
    for _ in range(100):  # 10 s at 0.2 m/s straight ahead: 2 m
        pose = odo.step(np.array([0.2, 0.0, 0.0]))
    assert abs(pose[0] - 2.0) < 0.1
    assert abs(pose[1]) < 0.1


def test_params_hash_changes_with_content():
    a = load_sim_params()
    b = load_sim_params(overrides={"base": {"gain_sigma": 0.0}})
    assert params_hash(a) == params_hash(load_sim_params())
    assert params_hash(a) != params_hash(b)
