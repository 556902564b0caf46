"""The numbers that make the paper's comparison meaningful (issue 2), over many seeds.

tau is a task step's placement tolerance (about 3 cm / 3 deg, ``Step.tolerance_*``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavp.sim.checks import open_loop_replay_gap, start_spread
from mavp.sim.demonstrator import run_demonstration
from mavp.sim.env import SimEnv
from mavp.sim.params import load_sim_params

TAU_M = 0.03
TASK = "disassemble_and_deliver"


@pytest.fixture(scope="module")
def env():
    e = SimEnv(TASK, render=False)
    yield e
    e.close()


@pytest.mark.slow
def test_open_loop_velocity_replay_drifts(env):
    """Replaying a demo's velocity commands from the same start on a base with new errors
    ends, in the median, >= 2 tau from where the demo ended."""
    gaps = [open_loop_replay_gap(env, seed, 10_000 + seed) for seed in range(12)]
    assert np.median(gaps) >= 2 * TAU_M, f"median open-loop gap {np.median(gaps):.3f} m"


def test_start_poses_spread(env):
    spread = start_spread(env, range(40))
    assert spread[0] >= 4 * TAU_M and spread[1] >= 4 * TAU_M, spread
    assert math.degrees(spread[2]) >= 4 * 3.0


def _manipulation_phase(env, seed):
    """Run a demo; return the snapshot where the base parks at the table and the commands
    from there until the first step (remove_peg) is done."""
    snaps, cmds = [], []

    def rec(obs, cmd):
        if not env.steps_done[0]:
            snaps.append(env.snapshot())
            cmds.append(cmd)

    run_demonstration(env, seed, record=rec)
    speeds = [float(np.abs(c.base_velocity).max()) for c in cmds]
    last_move = max(i for i, s in enumerate(speeds) if s > 0)
    return snaps[last_move + 1], cmds[last_move + 1:]


def _replay_with_offset(env, snap, cmds, offset_m, offset_deg, rng):
    env.restore(snap)
    direction = rng.uniform(0, 2 * math.pi)
    pose = env.base_pose() + np.array([offset_m * math.cos(direction), offset_m * math.sin(direction),
                                       math.radians(offset_deg) * rng.choice([-1, 1])])
    env.set_base_pose(pose)
    for c in cmds:
        env.apply(c)
        if env.steps_done[0]:
            return True
    for _ in range(5):
        env.apply(cmds[-1])
    return bool(env.steps_done[0])


@pytest.mark.slow
def test_manipulation_needs_the_base_in_place(env):
    rng = np.random.default_rng(0)
    near, far, n = 0, 0, 0
    for seed in range(10):
        snap, cmds = _manipulation_phase(env, seed)
        for _ in range(2):
            near += _replay_with_offset(env, snap, cmds, 0.01, 1.0, rng)
            far += _replay_with_offset(env, snap, cmds, 0.06, 5.0, rng)
            n += 1
    assert near / n >= 0.9, f"1 cm / 1 deg off: {near}/{n} succeeded"
    assert far / n <= 0.3, f"6 cm / 5 deg off: {far}/{n} succeeded"


def test_base_error_model_can_be_switched_off():
    from mavp.sim.params import without_base_error

    p = without_base_error(load_sim_params())
    e = SimEnv(TASK, params=p, render=False)
    try:
        gaps = [open_loop_replay_gap(e, seed, 10_000 + seed) for seed in range(3)]
        assert max(gaps) < 0.005, gaps
    finally:
        e.close()
