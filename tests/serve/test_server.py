"""The server over loopback: the same episode as the in-process loop, tokens, malformed
messages, observation timeouts on both sides, dry run."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mavp.robot.interface import Observation
from mavp.serve.assemble import ServeConfig, build_served_policy
from mavp.serve.client import PolicyClient, ServeError
from mavp.serve.protocol import PROTOCOL, observation_message, pack
from mavp.serve.server import PolicyServer, TransportConfig

TASK = "disassemble_and_deliver"
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "robot_client.py"


def _example():
    spec = importlib.util.spec_from_file_location("robot_client", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("robot_client", module)
    spec.loader.exec_module(module)
    return module


def _server(run, token=None, **cfg) -> PolicyServer:
    served = build_served_policy(run, ServeConfig(pose_source="ground-truth", **cfg))
    return PolicyServer(served, TransportConfig(port=0, token=token)).start()


class _Clock:
    """Observations stamped with the wall clock, as a robot would."""

    def __init__(self, seed=0):
        self.rng = np.random.default_rng(seed)
        self.t0 = time.monotonic()

    def obs(self) -> Observation:
        images = {c: self.rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
                  for c in ("head_left", "wrist_left", "wrist_right")}
        return Observation(time=time.monotonic() - self.t0, images=images, state=self.rng.normal(0, 0.2, 18),
                           odom_pose=np.zeros(3), privileged={"base_pose_world": np.zeros(3)})


def test_an_episode_over_loopback_matches_the_in_process_loop(run):
    from mavp.control.runtime import GroundTruthPose, PolicyRunner, run_episode
    from mavp.data import features as F
    from mavp.policy import load_policy
    from mavp.sim.env import SimEnv
    from mavp.sim.params import load_sim_params

    steps, seed = 8, 1000  # two policy queries (chunks of 6)
    params = load_sim_params()  # small images and textures: the scene builds in a second, not fifteen
    params["cameras"].update(head_size=[64, 48], wrist_size=[32, 24])
    params["textures"]["size"] = 64
    srv = _server(run, observation_timeout_s=30.0)  # a loaded CI machine may step the simulator slowly
    try:
        served = srv.served
        env = SimEnv(TASK, params=params, cameras=tuple(served.spec.cameras))
        # in process: what `mavp eval` does with the same runtime config
        commands, trajectory = [], []

        class Recorder:
            control_hz = env.control_hz

            def apply(self, cmd):
                commands.append(np.concatenate([cmd.base_velocity, cmd.torso, cmd.arm, cmd.gripper]))
                env.apply(cmd)

            def observe(self):
                o = env.observe()
                trajectory.append(o.privileged[F.GT_BASE_POSE].tolist())
                return o

        runner = PolicyRunner(load_policy(run, seed=0), GroundTruthPose(), served.runtime, np.random.default_rng(0))
        obs = env.reset(seed)
        start = obs.privileged[F.GT_BASE_POSE].tolist()
        run_episode(Recorder(), runner, obs, steps, stop=lambda o: bool(o.privileged[F.GT_STEPS_DONE].all()))
        local = {"commands": np.asarray(commands), "trajectory": [start] + trajectory, "success": env.success}
        # through the server, with the example robot script's loop (paced at the control rate)
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            remote = _example().drive(env, client, seed, steps, realtime=True, policy_seed=0)
        env.close()
    finally:
        srv.shutdown()
    assert remote["steps"] == len(local["commands"]) == steps
    assert remote["late_or_refused"] == 0 and all(w is None for w in remote["watchdog"])
    np.testing.assert_array_equal(np.asarray(remote["commands"]), local["commands"])
    np.testing.assert_array_equal(np.asarray(remote["trajectory"]), np.asarray(local["trajectory"]))
    assert remote["success"] == local["success"]
    assert np.abs(local["commands"][:, :3]).max() > 0.01  # the base did move


def test_a_token_is_required_when_set(run):
    srv = _server(run, token="s3cret-token")
    try:
        with pytest.raises(ServeError, match="HTTP 401 .*missing or wrong token"):
            PolicyClient(srv.uri)
        with pytest.raises(ServeError, match="HTTP 401"):
            PolicyClient(srv.uri, token="s3cret-tokeN")
        with PolicyClient(srv.uri, token="s3cret-token") as client:
            assert client.metadata["protocol"] == PROTOCOL and client.ping() is not None
            with pytest.raises(ServeError, match="another robot session"):  # one robot session at a time
                PolicyClient(srv.uri, token="s3cret-token")
    finally:
        srv.shutdown()


def test_loopback_is_the_default_and_remote_needs_a_flag():
    assert TransportConfig().host == "127.0.0.1"
    with pytest.raises(ValueError, match="--allow-remote"):
        TransportConfig(host="0.0.0.0")
    assert TransportConfig(host="0.0.0.0", allow_remote=True, token="a-long-token").allow_remote  # and a token
    with pytest.raises(ValueError, match="8 characters"):
        TransportConfig(token="short")


def test_malformed_messages_get_errors_and_the_server_keeps_serving(run):
    srv, clock = _server(run), _Clock(1)
    try:
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            good = observation_message(clock.obs(), 1, privileged=True)
            cases = {
                b"\xc1not msgpack": "bad_msgpack",
                "text": "bad_frame",
                pack({**good, "protocol": "mavp.serve/0"}): "bad_protocol",
                pack({**good, "type": "observe"}): "unknown_type",
                pack({**good, "state": np.zeros(17)}): "bad_shape",
                pack({**good, "state": np.zeros(18, np.float16).astype(np.int32)}): "bad_dtype",
                pack({**good, "odom_pose": np.array([np.nan, 0.0, 0.0])}): "bad_value",
                pack({**good, "images": {**good["images"], "head_left": np.zeros((24, 32, 4), np.uint8)}}):
                    "bad_shape",
            }
            for frame, code in cases.items():
                reply = client.send_raw(frame)
                assert reply["type"] == "error" and reply["code"] == code, (code, reply)
                assert "base_velocity" not in reply
            bad = clock.obs()
            bad.state[3] = np.nan
            with pytest.raises(ServeError, match="nothing safe to hold"):  # no command yet, no finite joints
                client.act(bad)
            r = client.act(clock.obs())
            assert r.ok and r.fields["type"] == "command" and r.fields["timing"]["server_ms"] > 0
            assert r.fields["policy_queried"] and r.fields["timing"]["policy_ms"] > 0
            bad = clock.obs()
            bad.state[3] = np.nan
            held = client.act(bad)
            assert not held.ok and "NaN" in held.error and not held.command.base_velocity.any()
            np.testing.assert_array_equal(held.command.arm, r.command.arm)
    finally:
        srv.shutdown()


def test_observation_timeout_stops_the_base_on_both_sides(run):
    srv, clock = _server(run, observation_timeout_s=0.3), _Clock(2)
    try:
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            first = client.act(clock.obs())
            assert first.ok and first.command.base_velocity.any()
            time.sleep(0.5)  # the robot stops sending
            resumed = client.act(clock.obs())
            assert resumed.ok and "resumed after" in resumed.watchdog
            assert not resumed.command.base_velocity.any()  # the last command is not repeated
            assert any(n["type"] == "stop" for n in client.notices)  # the server said so when it timed out
            again = client.act(clock.obs())
            assert again.fields["policy_queried"] and again.watchdog is None  # runner restarted
            # client side: no reply within the deadline -> the client stops the base itself
            client.reply_deadline_s = 1e-9  # passed before the reply can come (1e-4 s was flaky: loopback is fast)
            late = client.act(clock.obs())
            assert not late.ok and "no reply" in late.error and not late.command.base_velocity.any()
            np.testing.assert_array_equal(late.command.arm, again.command.arm)  # arms hold their last target
            client.reply_deadline_s = 2.0
            on_time = client.act(clock.obs())  # the late reply is discarded, not taken for this one
            assert on_time.ok and on_time.fields["seq"] == client.seq
    finally:
        srv.shutdown()


def test_dry_run_sends_zero_base_velocity_over_the_wire(run):
    srv, clock = _server(run, dry_run=True), _Clock(3)
    try:
        with PolicyClient(srv.uri, reply_deadline_s=2.0) as client:
            assert client.metadata["dry_run"] is True
            moved = False
            for _ in range(3):
                obs = clock.obs()
                r = client.act(obs)
                assert r.ok and not r.command.base_velocity.any()
                np.testing.assert_allclose(r.command.arm, np.concatenate([obs.state[0:7], obs.state[7:14]]))
                moved |= bool(np.abs(r.fields["would_command"]["base_velocity"]).max() > 0)
            assert moved
    finally:
        srv.shutdown()
