"""Damped least-squares inverse kinematics of one arm's pinch point, on a scratch MjData.

Used by the scripted demonstrators (a teleoperator's arm interface) and by tests; the policy
never sees it. Targets are world-frame: pinch position (m) and gripper yaw (rad) with the
gripper pointing straight down.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np


def down_rotation(yaw: float) -> np.ndarray:
    """Hand frame with the gripper pointing down (hand z up, fingers along -z), hand x at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ArmIK:
    def __init__(self, env):
        self.env = env
        self.model = env.model
        self.scratch = mujoco.MjData(env.model)
        self.jacp = np.zeros((3, env.model.nv))
        self.jacr = np.zeros((3, env.model.nv))

    def solve(self, side: str, target_pos, target_R, q_init, q_rest=None, iters: int = 40,
              tol_pos: float = 5e-4, tol_rot: float = 2e-3) -> tuple[np.ndarray, float]:
        """Joint angles (7,) for the arm ``side`` that put its pinch point at ``target_pos`` with
        hand rotation ``target_R``, starting from ``q_init``; returns (q, position error m)."""
        env, m, d = self.env, self.model, self.scratch
        d.qpos[:] = env.data.qpos
        qadr, dadr = env.arm_qadr[side], env.arm_dadr[side]
        lo, hi = m.jnt_range[[m.dof_jntid[i] for i in dadr]].T
        q = np.clip(np.asarray(q_init, float).copy(), lo, hi)
        q_rest = q.copy() if q_rest is None else np.asarray(q_rest, float)
        site = env.pinch_site[side]
        err_p = np.inf
        for _ in range(iters):
            d.qpos[qadr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            p = d.site_xpos[site]
            R = d.site_xmat[site].reshape(3, 3)
            e_p = np.asarray(target_pos) - p
            e_r = 0.5 * sum(np.cross(R[:, i], target_R[:, i]) for i in range(3))
            err_p = float(np.linalg.norm(e_p))
            if err_p < tol_pos and float(np.linalg.norm(e_r)) < tol_rot:
                break
            mujoco.mj_jacSite(m, d, self.jacp, self.jacr, site)
            J = np.vstack([self.jacp[:, dadr], 0.5 * self.jacr[:, dadr]])
            e = np.concatenate([e_p, 0.5 * e_r])
            lam = 0.03
            JJt = J @ J.T + lam**2 * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, e)
            # secondary task: stay near the rest posture (null space of the primary task)
            N = np.eye(7) - J.T @ np.linalg.solve(JJt, J)
            dq += N @ (0.1 * (q_rest - q))
            step = np.max(np.abs(dq))
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, lo, hi)
        return q, err_p
