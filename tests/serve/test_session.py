"""A serving session without the network: timestamps, observation gaps and dry run, with the
arrival times given explicitly so that nothing depends on this machine's speed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mavp.control.runtime import GroundTruthPose
from mavp.deploy.assemble import RuntimeOptions, choose_pose_source
from mavp.localisation.online import OnlineStats
from mavp.robot.interface import Observation
from mavp.serve.assemble import ServeConfig, build_served_policy
from mavp.serve.protocol import observation_message, pack, unpack
from mavp.serve.session import ServeSession


def _msg(t: float, seq: int, rng: np.random.Generator, odom_time=None) -> dict:
    images = {c: rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for c in ("head_left", "wrist_left", "wrist_right")}
    obs = Observation(time=t, images=images, state=rng.normal(0, 0.2, 18), odom_pose=np.zeros(3), odom_time=odom_time,
                      privileged={"base_pose_world": np.array([0.1 * t, 0.0, 0.0])})
    return unpack(pack(observation_message(obs, seq, privileged=True)))


def _session(run, **kw) -> ServeSession:
    return ServeSession(build_served_policy(run, ServeConfig(pose_source="ground-truth", **kw)))


def test_timestamps_must_increase_and_not_run_ahead(run):
    s, rng = _session(run, future_tolerance_s=0.3), np.random.default_rng(0)
    assert s.step(_msg(5.0, 0, rng), arrival=100.0)["type"] == "command"
    back = s.step(_msg(5.0, 1, rng), arrival=100.1)
    assert back["type"] == "error" and back["code"] == "bad_time" and "not after" in back["message"]
    ahead = s.step(_msg(5.6, 2, rng), arrival=100.1)  # 0.6 s of robot time in 0.1 s
    assert ahead["type"] == "error" and "ahead of the server's clock" in ahead["message"] and ahead["seq"] == 2
    odom = s.step(_msg(5.1, 3, rng, odom_time=6.0), arrival=100.1)
    assert odom["type"] == "error" and "odom_time" in odom["message"]
    assert s.step(_msg(5.1, 4, rng), arrival=100.1)["type"] == "command"  # errors changed nothing
    assert s.reset(seed=3)["type"] == "reset_done"
    assert s.step(_msg(0.0, 5, rng), arrival=100.2)["type"] == "command"  # a new episode may start at 0


def test_an_observation_gap_stops_the_base_then_restarts_the_runner(run):
    s, rng = _session(run, observation_timeout_s=0.5), np.random.default_rng(1)
    first = s.step(_msg(0.0, 0, rng), arrival=10.0)
    assert first["policy_queried"] and first["watchdog"] is None
    assert s.step(_msg(0.1, 1, rng), arrival=10.1)["policy_queried"] is False  # executing the chunk
    assert s.deadline() == pytest.approx(10.6)
    notice = s.timeout(now=10.7)
    assert notice["type"] == "stop" and "no observation for 0.60 s" in notice["reason"]
    assert s.timeout(now=10.8) is None and s.deadline() is None  # one notice, then wait
    msg = _msg(0.9, 2, rng)
    resumed = s.step(msg, arrival=11.0)
    assert resumed["type"] == "command" and "resumed after" in resumed["watchdog"]
    np.testing.assert_array_equal(resumed["base_velocity"], np.zeros(3))
    state = msg["state"]
    np.testing.assert_allclose(resumed["arm"], np.concatenate([state[0:7], state[7:14]]))
    after = s.step(_msg(1.0, 3, rng), arrival=11.1)
    assert after["policy_queried"] and after["watchdog"] is None  # a fresh chunk from fresh data
    # a gap the server did not time out on (it was busy) counts the same
    late = s.step(_msg(1.1, 4, rng), arrival=11.8)
    assert "resumed after a 0.70 s gap" in late["watchdog"]


def test_dry_run_commands_zero_base_and_reports_what_it_would_do(run):
    live, dry, rng = _session(run), _session(run, dry_run=True), np.random.default_rng(2)
    for k in range(3):
        msg = _msg(0.1 * k, k, rng)
        a, b = live.step(msg, arrival=1.0 + 0.1 * k), dry.step(msg, arrival=1.0 + 0.1 * k)
        assert b["dry_run"] and not a["dry_run"] and "would_command" not in a
        np.testing.assert_array_equal(b["base_velocity"], np.zeros(3))
        np.testing.assert_allclose(b["arm"], np.concatenate([msg["state"][0:7], msg["state"][7:14]]))
        for key in ("base_velocity", "arm", "torso", "gripper"):
            np.testing.assert_array_equal(b["would_command"][key], a[key])
    assert np.abs(a["base_velocity"]).max() > 0  # the live loop does move the base


def test_the_pose_source_must_fit_the_variant(run):
    served = build_served_policy(run, ServeConfig(pose_source="ground-truth"))
    assert choose_pose_source(served.policy.spec, RuntimeOptions(pose_source="auto")) == "map"
    with pytest.raises(ValueError, match="needs a map-frame base pose"):
        choose_pose_source(served.policy.spec, RuntimeOptions(pose_source="odometry"))
    with pytest.raises(ValueError, match="dataset"):  # trained in memory: no calibration to localise with
        build_served_policy(run, ServeConfig(pose_source="map"))
    with pytest.raises(ValueError, match="dataset"):
        build_served_policy(run, ServeConfig(pose_source="map", odometry="vo"))
    with pytest.raises(ValueError, match="replaces the odometry"):  # nothing for VO to feed
        build_served_policy(run, ServeConfig(pose_source="ground-truth", odometry="vo"))
    with pytest.raises(ValueError, match="odometry must be 'wheel'"):
        ServeConfig(odometry="wheels")
    for old in ("base", "sim"):  # the spellings before "wheel" was the one
        with pytest.raises(ValueError, match=f"'{old}' is now spelled 'wheel'"):
            ServeConfig(odometry=old)


class _CountingSource(GroundTruthPose):
    """The true pose, with the counters of a map localiser that queries every other step: the
    first query accepted, the next rejected for too few inliers."""

    def __init__(self):
        self.stats = OnlineStats()
        self.steps = 0

    def pose(self, obs):
        if self.steps % 2 == 0:
            self.stats.queries += 1
            self.stats.latency_ms.append(float(self.steps))
            if self.stats.queries == 1:
                self.stats.accepted += 1
            else:
                self.stats.rejected += 1
                self.stats.reasons["inliers"] = self.stats.reasons.get("inliers", 0) + 1
        self.steps += 1
        return super().pose(obs)

    def localisation_counts(self):
        return self.stats.counts(aligned=self.stats.accepted > 0)


def test_each_reply_says_what_the_localisation_did_that_step(run):
    served = build_served_policy(run, ServeConfig(pose_source="ground-truth"))
    s, rng = ServeSession(replace(served, source=_CountingSource())), np.random.default_rng(2)
    replies = [s.step(_msg(0.1 * k, k, rng), arrival=10.0 + 0.1 * k) for k in range(3)]
    assert [r["localisation"]["queried"] for r in replies] == [True, False, True]
    assert [r["localisation"]["accepted"] for r in replies] == [True, None, False]
    assert [r["localisation"]["reason"] for r in replies] == [None, None, "inliers"]
    assert all(r["localisation"]["aligned"] for r in replies)
    assert replies[-1]["localisation"] == {"queried": True, "accepted": False, "reason": "inliers",
                                                 "aligned": True, "queries": 2, "accepted_total": 1,
                                                 "rejected_total": 1}
    assert [r["timing"]["localisation_ms"] for r in replies] == [0.0, None, 2.0]
    assert _session(run).step(_msg(0.0, 0, rng), arrival=10.0)["localisation"] is None  # the true pose counts nothing
