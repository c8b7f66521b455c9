"""Damped-least-squares differential IK for a planar end-effector velocity command (paper Sec. 4).

The command (x_dot, y_dot) is lifted to a 6-d twist whose z and angular parts are proportional corrections
that hold the wiping height and the downward tool orientation; joint velocities solve
dq = J^T (J J^T + lambda^2 I)^-1 v, plus a null-space pull toward a rest posture.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class DiffIK:
    """Differential IK on a set of arm joints of a MuJoCo model, for one site."""

    model: mujoco.MjModel
    site: str
    joints: tuple[str, ...]
    damping: float = 0.05
    """lambda of the damped least squares."""
    height_gain: float = 10.0
    """1/s: z velocity per metre of height error."""
    orientation_gain: float = 10.0
    """1/s: angular velocity per radian of orientation error."""
    null_gain: float = 1.0
    """1/s: null-space pull toward the rest posture."""

    def __post_init__(self) -> None:
        self.site_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.site)
        if self.site_id < 0:
            raise ValueError(f"site {self.site!r} not in the model: check the scene XML")
        self.dof = np.array([self.model.jnt_dofadr[self.model.joint(j).id] for j in self.joints])
        self.qadr = np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in self.joints])
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def site_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Site position (3,) and orientation quaternion (4,) from the current kinematics."""
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[self.site_id])
        return data.site_xpos[self.site_id].copy(), quat

    def joint_velocity(
        self,
        data: mujoco.MjData,
        xy_velocity: np.ndarray,
        height: float,
        quat_ref: np.ndarray,
        q_rest: np.ndarray,
    ) -> np.ndarray:
        """Arm joint velocities (len(joints),) realising ``xy_velocity`` while holding height and orientation.

        ``data`` must hold current kinematics (``mj_kinematics``/``mj_forward`` called).
        """
        pos, quat = self.site_pose(data)
        rot_err = np.zeros(3)
        mujoco.mju_subQuat(rot_err, quat_ref, quat)  # rotation taking quat to quat_ref, in the site frame
        rot_err_world = data.site_xmat[self.site_id].reshape(3, 3) @ rot_err
        twist = np.concatenate(
            [
                [xy_velocity[0], xy_velocity[1], self.height_gain * (height - pos[2])],
                self.orientation_gain * rot_err_world,
            ]
        )
        mujoco.mj_jacSite(self.model, data, self._jacp, self._jacr, self.site_id)
        jac = np.vstack([self._jacp[:, self.dof], self._jacr[:, self.dof]])
        jjt = jac @ jac.T + self.damping**2 * np.eye(6)
        dq = jac.T @ np.linalg.solve(jjt, twist)
        pinv = jac.T @ np.linalg.solve(jjt, np.eye(6))
        null = np.eye(len(self.dof)) - pinv @ jac
        q = data.qpos[self.qadr]
        return dq + null @ (self.null_gain * (q_rest - q))

    def solve_pose(
        self,
        data: mujoco.MjData,
        target: np.ndarray,
        quat_ref: np.ndarray,
        q_rest: np.ndarray,
        iters: int = 200,
        tol: float = 1e-5,
    ) -> float:
        """Kinematic IK: move ``data.qpos`` until the site is at ``target``, ``quat_ref``; returns error."""
        err = np.inf
        for _ in range(iters):
            mujoco.mj_kinematics(self.model, data)
            mujoco.mj_comPos(self.model, data)
            pos, _ = self.site_pose(data)
            delta = target - pos
            err = float(np.linalg.norm(delta))
            if err < tol:
                break
            dq = self.joint_velocity(data, delta[:2] * 10.0, target[2], quat_ref, q_rest) * 0.1
            q = data.qpos[self.qadr] + dq
            lo, hi = self.model.jnt_range[[self.model.joint(j).id for j in self.joints]].T
            data.qpos[self.qadr] = np.clip(q, lo, hi)
        return err
