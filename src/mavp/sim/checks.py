"""Measurements of the simulator's properties that make the paper's comparison meaningful
(issue 2): open-loop drift of replayed velocity commands and the spread of start poses. Used
by the tests (as bounds) and by benchmarks/bench_sim.py (as figures)."""

from __future__ import annotations

import numpy as np

from mavp.data import features as F
from mavp.sim.demonstrator import run_demonstration


def open_loop_replay_gap(env, seed: int, replay_seed: int) -> float:
    """Play demonstration ``seed``, then replay its commands open loop from the same start
    pose on a base with the errors of ``replay_seed``; metres between the two end positions."""
    cmds, start = [], []
    run_demonstration(env, seed, record=lambda o, c: (cmds.append(c), start.append(o.privileged[F.GT_BASE_POSE])))
    end = env.base_pose()
    env.reset(replay_seed, start_pose=start[0])
    for c in cmds:
        env.apply(c)
    return float(np.hypot(*(env.base_pose()[:2] - end[:2])))


def start_spread(env, seeds) -> np.ndarray:
    """(x m, y m, yaw rad) range of the start poses over ``seeds``."""
    starts = np.array([env.reset(s).privileged[F.GT_BASE_POSE] for s in seeds])
    return starts.max(axis=0) - starts.min(axis=0)
