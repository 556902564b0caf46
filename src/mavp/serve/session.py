"""One robot's serving session: observations in, replies out, with no network in sight.

A session wraps a ``PolicyRunner`` (``mavp.control.runtime``) and adds what a remote robot
needs on top of the in-process loop:

- timestamps: ``time`` must increase within an episode, and may not run ahead of the server's
  clock by more than ``future_tolerance_s`` since the episode's first observation (this catches
  milliseconds sent as seconds, a clock jump, a replayed log);
- observation gaps: an observation that arrives more than ``observation_timeout_s`` after the
  previous one (or that the server already timed out waiting for) resets the runner and is
  answered with the base stopped and the arms holding the observed joints; the next one runs the
  loop again from fresh data. The server never sends a command without an observation, so the
  last command is never repeated;
- dry run: the loop runs as usual but the reply commands zero base velocity and holds the
  observed joints; what would have been commanded travels under ``would_command``.

``handle(frame, arrival)`` answers one frame from the robot (``observation``, ``reset`` or
``ping``); neither it nor ``step(msg, arrival)`` raises on a bad message: they answer an
``error`` map, which echoes the request's ``seq`` whenever it had a valid one.
"""

from __future__ import annotations

import time

import numpy as np

from mavp.control.runtime import PolicyRunner
from mavp.data.features import STATE_DIM, STATE_SLICES
from mavp.robot.interface import Command, LocalisationCounts, Observation
from mavp.serve.assemble import ServedPolicy, runner_rng
from mavp.serve.protocol import (
    PROTOCOL,
    SEED_MAX,
    ProtocolError,
    check_protocol,
    command_fields,
    error_message,
    parse_observation,
    parse_request,
    peek_seq,
    unpack,
    valid_seq,
)


def hold_command(state: np.ndarray) -> Command:
    """Base at rest; torso, arms and grippers hold the observed joint state (which must be finite)."""
    st = np.asarray(state, float)
    if st.shape != (STATE_DIM,) or not np.all(np.isfinite(st)):
        raise ValueError(f"cannot hold the observed joints: the state is not {STATE_DIM} finite values ({st.tolist()})")
    arm = np.concatenate([st[STATE_SLICES["left_arm"]], st[STATE_SLICES["right_arm"]]])
    return Command(np.zeros(3), st[STATE_SLICES["torso"]], arm, np.clip(st[STATE_SLICES["gripper"]], 0.0, 1.0))


class ServeSession:
    def __init__(self, served: ServedPolicy, seed: int | None = None):
        self.served = served
        self.cfg = served.config
        self.seed = self.cfg.seed if seed is None else int(seed)
        self.runner = PolicyRunner(served.policy, served.source, served.runtime, runner_rng(self.seed))
        self.episode = 0
        self._new_episode()

    # ------------------------------------------------------------------ episode state
    def _new_episode(self) -> None:
        self.steps = 0
        self.started = False  # the runner is reset on the next good observation
        self.last_time: float | None = None
        self.last_arrival: float | None = None
        self.anchor: tuple[float, float] | None = None  # (robot time, server time) of the first observation
        self.timed_out = False
        self.served.source.take_stats()  # localisation totals per episode; keeps a long session's memory flat

    def reset(self, seed: int | None = None) -> dict:
        """Start a new episode: timestamps may start again from any value; ``seed`` reseeds the
        policy's sampler and the runner's generator (so an episode can be repeated exactly)."""
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= int(seed) <= SEED_MAX:
                raise ValueError(f"a seed is an int in 0..2**64-1, got {seed!r}")  # before anything changes
            self.seed = int(seed)
            self.served.policy.reset(seed=self.seed)
            self.runner.rng = runner_rng(self.seed)
        self.episode += 1
        self._new_episode()
        return {"type": "reset_done", "protocol": PROTOCOL, "episode": self.episode, "seed": self.seed}

    def timeout(self, now: float) -> dict | None:
        """Called when no observation arrived within ``observation_timeout_s``: marks the session
        so the next observation restarts from a stopped base; -> a ``stop`` notice (once)."""
        if not self.started or self.timed_out:
            return None
        self.timed_out = True
        gap = now - self.last_arrival
        return {"type": "stop", "protocol": PROTOCOL, "reason": f"no observation for {gap:.2f} s (timeout "
                f"{self.cfg.observation_timeout_s} s): base stopped; the next observation restarts the runner",
                "since_last_observation_s": gap}

    def deadline(self) -> float | None:
        """Server time by which the next observation must arrive, or None (not waiting for one)."""
        if not self.started or self.timed_out:
            return None
        return self.last_arrival + self.cfg.observation_timeout_s

    # ------------------------------------------------------------------ checks
    def _check_times(self, obs: Observation, arrival: float) -> None:
        cfg = self.cfg
        if self.last_time is not None and obs.time <= self.last_time:
            raise ProtocolError("bad_time", f"time {obs.time:.6f} is not after the previous observation's "
                                            f"{self.last_time:.6f}; timestamps must increase (send a reset message to "
                                            "start a new episode)")
        if self.anchor is not None:
            lead = (obs.time - self.anchor[0]) - (arrival - self.anchor[1])
            if lead > cfg.future_tolerance_s:
                raise ProtocolError("bad_time", f"time runs {lead:.3f} s ahead of the server's clock since this "
                                                f"episode's first observation (tolerance {cfg.future_tolerance_s} s): "
                                                "send seconds, on a clock that runs at real time")
        if obs.odom_time is not None and obs.odom_time > obs.time + cfg.future_tolerance_s:
            raise ProtocolError("bad_time", f"odom_time {obs.odom_time:.6f} is {obs.odom_time - obs.time:.3f} s after "
                                            f"the observation's time {obs.time:.6f}")

    def _gap(self, obs: Observation, arrival: float) -> float | None:
        if not self.started:
            return None
        gap = max(arrival - self.last_arrival, obs.time - self.last_time)
        if self.timed_out or gap > self.cfg.observation_timeout_s:
            return gap
        return None

    # ------------------------------------------------------------------ one request
    def handle(self, frame, arrival: float | None = None) -> dict:
        """One frame from the robot -> its reply map (``command``, ``reset_done``, ``pong`` or ``error``)."""
        arrival = time.monotonic() if arrival is None else arrival
        seq = None
        try:
            msg = unpack(frame)
            seq = valid_seq(msg.get("seq"))
            kind = check_protocol(msg)
            if kind == "observation":
                return self.step(msg, arrival)
            if kind not in ("reset", "ping"):
                raise ProtocolError("unknown_type", f"unknown message type {kind[:40]!r} (observation, reset, ping)")
            seq, fields = parse_request(msg, kind)
        except ProtocolError as exc:
            return error_message(exc.code, str(exc), peek_seq(frame) if seq is None else seq)
        if kind == "ping":
            return {"type": "pong", "protocol": PROTOCOL, "seq": seq}
        try:
            return self.reset(seed=fields["seed"]) | {"seq": seq}
        except Exception as exc:  # reseeding the policy must not end the session either
            return error_message("runtime_error", f"reset failed: {type(exc).__name__}: {exc}", seq)

    # ------------------------------------------------------------------ the step
    def step(self, msg: dict, arrival: float | None = None) -> dict:
        """A decoded observation message -> a ``command`` or ``error`` reply map."""
        arrival = time.monotonic() if arrival is None else arrival
        seq = valid_seq(msg.get("seq"))
        try:
            seq, obs = parse_observation(msg, self.served.spec)
            self._check_times(obs, arrival)
        except ProtocolError as exc:
            return error_message(exc.code, str(exc), seq)
        gap = self._gap(obs, arrival)
        source = self.served.source
        before = source.localisation_counts()
        n_policy = len(self.runner.latencies_ms)
        try:
            if not self.started or gap is not None:
                self.runner.reset(obs)
                self.anchor = (obs.time, arrival)
            if gap is not None:
                cmd = hold_command(obs.state)
                watchdog = (f"observations resumed after a {gap:.2f} s gap (timeout "
                            f"{self.cfg.observation_timeout_s} s): runner reset, base stopped for this step")
                pose = target = None
            else:
                cmd, log = self.runner.act(obs)
                watchdog, pose, target = log.watchdog, log.pose, log.target
        except Exception as exc:  # a fault in localisation or the policy must not end the session
            return error_message("runtime_error", f"the runtime loop failed on this observation: "
                                                  f"{type(exc).__name__}: {exc}", seq)
        after = source.localisation_counts()
        self.started, self.timed_out = True, False
        self.last_time, self.last_arrival = obs.time, arrival
        self.steps += 1
        reply = {"type": "command", "protocol": PROTOCOL, "seq": seq, "time": obs.time, "episode": self.episode,
                 "step": self.steps - 1, "dry_run": self.cfg.dry_run, "watchdog": watchdog,
                 "pose": pose, "target": target, "pose_frame": source.frame,
                 "policy_queried": len(self.runner.latencies_ms) > n_policy,
                 "localisation": self._localisation(before, after)}
        if self.cfg.dry_run:
            reply["would_command"] = command_fields(cmd)
            reply.update(command_fields(hold_command(obs.state)))
        else:
            reply.update(command_fields(cmd))
        policy_ms = self.runner.latencies_ms[-1] if reply["policy_queried"] else None
        loc_ms = after.latest_latency_ms if after is not None and after.latencies > before.latencies else None
        reply["timing"] = {"server_ms": 1e3 * (time.monotonic() - arrival), "policy_ms": policy_ms,
                           "localisation_ms": loc_ms,
                           "clock_lead_s": (obs.time - self.anchor[0]) - (arrival - self.anchor[1])}
        return reply

    @staticmethod
    def _localisation(before: LocalisationCounts | None, after: LocalisationCounts | None) -> dict | None:
        """What the pose source's map localisation did this step, from its counts around it."""
        if before is None or after is None:
            return None
        queried = after.queries > before.queries
        accepted = after.accepted > before.accepted if queried else None
        reason = None
        if queried and not accepted:
            grown = [k for k, v in after.reasons.items() if v > before.reasons.get(k, 0)]
            reason = grown[0] if grown else "rejected"
        return {"queried": queried, "accepted": accepted, "reason": reason, "aligned": after.aligned,
                "queries": after.queries, "accepted_total": after.accepted, "rejected_total": after.rejected}
