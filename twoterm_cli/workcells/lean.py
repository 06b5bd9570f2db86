"""A lean control path: robosuite's OSC_POSE and gripper control law on robosuite's own MjData, without its bookkeeping.

:class:`LeanStepper` advances the simulation one control step as
``env.step(action)`` does, on the same compiled model and ``MjData``: the same
number of physics substeps, ``mj_step1`` / control / ``mj_step2`` in each
(robosuite's ``lite_physics`` order), and the same control law. Per control
step it updates the goal from the delta action exactly as
``OperationalSpaceController.set_goal`` does (input clipping, scaling to the
output range, goal relative to the achieved pose in the robot-base frame, no
interpolator, no position or orientation limits) and integrates the Panda
gripper's action as ``PandaGripper.format_action`` does. Per substep it
computes OSC_POSE's torques (``run_controller``: pose error times kp, velocity
error times kd, the decoupled position and orientation inertias, nullspace
torques toward the initial joints, gravity and Coriolis compensation from
``qfrc_bias``), clips them to the actuator ranges and writes ``ctrl``. What it
leaves out is robosuite's per-substep Python bookkeeping: observables and
sensors, robot history buffers, controller property look-ups.

The gains, scalings, ranges, sites and indices are read from robosuite's own
controller objects when the stepper is built (after ``env.reset()``), so the
stepper follows the configuration robosuite loaded; configurations it does not
implement (interpolators, variable impedance, absolute input, world frame,
position/orientation limits, coupled pos/ori) raise :class:`LeanUnsupported`.
"""

from __future__ import annotations

import numba
import mujoco
import numpy as np

#: Nullspace joint stiffness (robosuite's ``nullspace_torques`` default), 1/s^2.
NULLSPACE_KP = 10.0


class LeanUnsupported(ValueError):
    """The environment's controller configuration is one the lean path does not implement."""


@numba.njit(cache=True)
def _inv_like_pinv(x: np.ndarray) -> np.ndarray:
    # robosuite takes np.linalg.pinv of the (symmetric positive definite)
    # inverse operational-space inertias. pinv equals the inverse unless a
    # singular value is below 1e-15 of the largest; the LU inverse costs a
    # fraction of the SVD, so take it and fall back to pinv when the inverse
    # is not accurate (a near-singular Jacobian).
    inv = np.linalg.inv(x)
    r = np.dot(x, inv)
    n = x.shape[0]
    err = 0.0
    for i in range(n):
        for j in range(n):
            e = abs(r[i, j] - (1.0 if i == j else 0.0))
            if e > err:
                err = e
    if not (err < 1e-9):
        return np.linalg.pinv(x)
    return inv


@numba.njit(cache=True)
def _osc_core(J, vel, M, jpos, jvel, bias, ref_pos, ref_mat, org_pos, org_mat, goal, prm, out):
    """Write OSC_POSE's clipped joint torques into ``out``: robosuite's ``run_controller`` for a fixed-base arm.

    ``J`` (6, n) is the end-effector site Jacobian over the arm's dofs (position
    rows then rotation), ``vel`` (6,) the site's linear and angular velocity,
    ``M`` (n, n) the arm block of the joint-space inertia, ``bias`` (n,) the
    arm's ``qfrc_bias`` (gravity, Coriolis); ``goal`` (12,) the goal position
    then rotation (row-major), both in the base frame; ``prm`` (5, n): kp
    (row 0, first 6), kd (row 1, first 6), initial joints (row 2), torque low
    (row 3), high (row 4).
    """
    n = J.shape[1]
    R0 = org_mat.reshape(3, 3)
    Rd = np.dot(R0, goal[3:12].reshape(3, 3))
    Rc = ref_mat.reshape(3, 3)
    desired_pos = org_pos + np.dot(R0, goal[0:3])
    # orientation_error(desired, current) = 0.5 * sum_i current[:, i] x desired[:, i]
    ori_err = 0.5 * (np.cross(Rc[:, 0], Rd[:, 0]) + np.cross(Rc[:, 1], Rd[:, 1]) + np.cross(Rc[:, 2], Rd[:, 2]))
    force = np.empty(3)
    torque = np.empty(3)
    for r in range(3):
        # The base is welded to the world: its site velocity is zero.
        force[r] = (desired_pos[r] - ref_pos[r]) * prm[0, r] + (-vel[r]) * prm[1, r]
        torque[r] = ori_err[r] * prm[0, 3 + r] + (-vel[3 + r]) * prm[1, 3 + r]
    Minv = np.linalg.inv(M)
    Jp = J[0:3].copy()
    Jo = J[3:6].copy()
    lam_full = _inv_like_pinv(np.dot(np.dot(J, Minv), J.T))
    lam_pos = _inv_like_pinv(np.dot(np.dot(Jp, Minv), Jp.T))
    lam_ori = _inv_like_pinv(np.dot(np.dot(Jo, Minv), Jo.T))
    Jbar = np.dot(np.dot(Minv, J.T), lam_full)
    N = np.eye(n) - np.dot(Jbar, J)
    wrench = np.empty(6)
    wrench[0:3] = np.dot(lam_pos, force)
    wrench[3:6] = np.dot(lam_ori, torque)
    tau = np.dot(J.T, wrench)
    kv = np.sqrt(NULLSPACE_KP) * 2.0
    tau_null = np.dot(N.T, np.dot(M, NULLSPACE_KP * (prm[2] - jpos) - kv * jvel))
    for k in range(n):
        t = tau[k] + bias[k] + tau_null[k]
        lo = prm[3, k]
        hi = prm[4, k]
        out[k] = lo if t < lo else (hi if t > hi else t)


@numba.njit(cache=True)
def _osc_torques(M_full, jacp, jacr, qpos, qvel, qfrc_bias, ref_pos, ref_mat, org_pos, org_mat, goal, prm, idx, out):
    """Gather the arm's blocks from full-dof arrays, then :func:`_osc_core`; ``idx`` (2, n): qpos, qvel indices."""
    n = idx.shape[1]
    qi = idx[1]
    J = np.empty((6, n))
    M = np.empty((n, n))
    jpos = np.empty(n)
    jvel = np.empty(n)
    bias = np.empty(n)
    for k in range(n):
        c = qi[k]
        for r in range(3):
            J[r, k] = jacp[r, c]
            J[3 + r, k] = jacr[r, c]
        for b in range(n):
            M[k, b] = M_full[c, qi[b]]
        jpos[k] = qpos[idx[0, k]]
        jvel[k] = qvel[c]
        bias[k] = qfrc_bias[c]
    # The site's velocity is its Jacobian over all dofs times qvel (robosuite's get_site_xvelp/xvelr).
    vel = np.zeros(6)
    for r in range(3):
        sp = 0.0
        sr = 0.0
        for c in range(qvel.shape[0]):
            sp += jacp[r, c] * qvel[c]
            sr += jacr[r, c] * qvel[c]
        vel[r] = sp
        vel[3 + r] = sr
    _osc_core(J, vel, M, jpos, jvel, bias, ref_pos, ref_mat, org_pos, org_mat, goal, prm, out)


class LeanStepper:
    """Step a built robosuite Panda environment with OSC_POSE computed directly on its MjData.

    Build it after ``env.reset()``; :meth:`step` then stands in for
    ``env.step``. All state carried between control steps is in
    :meth:`get_state` as plain arrays.
    """

    def __init__(self, env):
        import robosuite.utils.transform_utils as T

        self._T = T
        self.env = env
        self.model, self.data = env.sim.model._model, env.sim.data._data
        m = self.model
        if len(env.robots) != 1:
            raise LeanUnsupported(f"one robot supported, got {len(env.robots)}")
        robot = env.robots[0]
        parts = robot.composite_controller.part_controllers
        arm_name = robot.arms[0]
        grip_name = f"{arm_name}_gripper"
        if len(robot.arms) != 1 or set(parts) != {arm_name, grip_name}:
            raise LeanUnsupported(f"one arm with a gripper supported, got parts {list(parts)}")
        arm, grip = parts[arm_name], parts[grip_name]
        self._check(arm, grip, robot.gripper[arm_name])
        self.n_substeps = int(env.control_timestep / env.model_timestep)
        self.eef_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, arm.ref_name)
        self.base_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{arm.naming_prefix}{arm.part_name}_center")
        if m.body_weldid[m.site_bodyid[self.base_site]] != 0:
            raise LeanUnsupported("the arm's base moves (a mobile base): not supported")
        self.eef_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.robot_model.eef_name[arm_name])
        self.gripper_qpos_index = np.array(robot._ref_gripper_joint_pos_indexes[arm_name])
        self._prefix = robot.robot_model.naming_prefix
        self._arm_act = np.array(robot._ref_actuators_indexes_dict[arm_name])
        self._grip_act = np.array(robot._ref_actuators_indexes_dict[grip_name])
        n = len(arm.qvel_index)
        cr = m.actuator_ctrlrange
        # Scaling of the arm's delta action and of the gripper's integrated action (Controller.scale_action).
        self._arm_in = (arm.input_min, arm.input_max, (arm.input_max + arm.input_min) / 2.0)
        self._arm_scale = abs(arm.output_max - arm.output_min) / abs(arm.input_max - arm.input_min)
        self._arm_out = (arm.output_max + arm.output_min) / 2.0
        self._grip_in = (grip.input_min, grip.input_max, (grip.input_max + grip.input_min) / 2.0)
        self._grip_scale = abs(grip.output_max - grip.output_min) / abs(grip.input_max - grip.input_min)
        self._grip_out = (grip.output_max + grip.output_min) / 2.0
        self._grip_bias = 0.5 * (grip.actuator_max + grip.actuator_min)
        self._grip_weight = 0.5 * (grip.actuator_max - grip.actuator_min)
        self._grip_range = (cr[self._grip_act, 0].copy(), cr[self._grip_act, 1].copy())
        self._grip_speed = float(robot.gripper[arm_name].speed)
        self._prm = np.zeros((5, n))
        self._prm[0, :6] = arm.kp
        self._prm[1, :6] = arm.kd
        self._prm[3] = cr[self._arm_act, 0]
        self._prm[4] = cr[self._arm_act, 1]
        self._idx = np.array([arm.qpos_index, arm.qvel_index], dtype=np.int64)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._M = np.zeros((m.nv, m.nv))
        self._tau = np.zeros(n)
        self._goal = np.zeros(12)
        self._arm = arm
        self._set_state_from(arm, grip, robot.gripper[arm_name])

    @staticmethod
    def _check(arm, grip, gripper) -> None:
        from robosuite.controllers.parts.arm.osc import OperationalSpaceController
        from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
        from robosuite.models.grippers.panda_gripper import PandaGripper

        problems = []
        if type(arm) is not OperationalSpaceController or not arm.use_ori:
            problems.append(f"arm controller {type(arm).__name__} (OSC_POSE only)")
        else:
            if arm.impedance_mode != "fixed":
                problems.append(f"impedance_mode {arm.impedance_mode!r}")
            if arm.input_type != "delta" or arm.input_ref_frame != "base":
                problems.append(f"input {arm.input_type!r} in frame {arm.input_ref_frame!r}")
            if arm._goal_update_mode != "achieved":
                problems.append(f"goal update mode {arm._goal_update_mode!r}")
            if arm.interpolator_pos is not None or arm.interpolator_ori is not None:
                problems.append("an interpolator")
            if arm.position_limits is not None or np.array(arm.orientation_limits).any():
                problems.append("position or orientation limits")
            if not arm.uncoupling:
                problems.append("coupled position and orientation")
            if not arm.lite_physics:
                problems.append("lite_physics off")
        if type(grip) is not SimpleGripController or grip.interpolator is not None or not grip.use_action_scaling:
            problems.append(f"gripper controller {type(grip).__name__}")
        if not isinstance(gripper, PandaGripper):
            problems.append(f"gripper model {type(gripper).__name__}")
        if problems:
            raise LeanUnsupported("lean path does not implement: " + "; ".join(problems))

    # -- state --------------------------------------------------------------------------------
    def _set_state_from(self, arm, grip, gripper) -> None:
        state = {
            "goal_pos": np.array(arm.goal_pos, dtype=float),
            "goal_ori": np.array(arm.goal_ori, dtype=float),
            "initial_joint": np.array(arm.initial_joint, dtype=float),
            "gripper_action": np.array(gripper.current_action, dtype=float),
            "gripper_goal": np.zeros(len(grip.qvel_index)) if grip.goal_qvel is None else np.array(grip.goal_qvel, dtype=float),
            "cached": None,
        }
        if not arm.new_update:
            # robosuite's controller refreshes its robot state (pose, Jacobian,
            # mass matrix) at most once per substep and flags it stale after
            # run_controller; a controller just built at reset holds the state
            # it read then, and its first substep uses that. Keep it.
            state["cached"] = {
                "ref_pos": np.array(arm.ref_pos), "ref_ori_mat": np.array(arm.ref_ori_mat),
                "ref_pos_vel": np.array(arm.ref_pos_vel), "ref_ori_vel": np.array(arm.ref_ori_vel),
                "J_full": np.array(arm.J_full), "joint_pos": np.array(arm.joint_pos),
                "joint_vel": np.array(arm.joint_vel), "mass_matrix": np.array(arm.mass_matrix),
            }
        self.set_state(state)

    def get_state(self) -> dict:
        """Return the controller state carried between control steps, as plain copied arrays."""
        cached = None if self._cached is None else {k: v.copy() for k, v in self._cached.items()}
        return {
            "goal_pos": self._goal[:3].copy(), "goal_ori": self._goal[3:].reshape(3, 3).copy(),
            "initial_joint": self._prm[2].copy(), "gripper_action": self._gripper_action.copy(),
            "gripper_goal": self._gripper_goal.copy(), "cached": cached,
        }

    def set_state(self, state: dict) -> None:
        """Restore a state returned by :meth:`get_state` (the MuJoCo state is restored separately)."""
        self._goal[:3] = state["goal_pos"]
        self._goal[3:] = np.asarray(state["goal_ori"]).ravel()
        self._prm[2] = state["initial_joint"]
        self._gripper_action = np.array(state["gripper_action"], dtype=float)
        self._gripper_goal = np.array(state["gripper_goal"], dtype=float)
        c = state.get("cached")
        self._cached = None if c is None else {k: np.array(v) for k, v in c.items()}

    # -- stepping -----------------------------------------------------------------------------
    def _set_goal(self, action: np.ndarray, ref_pos: np.ndarray, ref_mat: np.ndarray) -> None:
        # OperationalSpaceController.set_goal in "achieved" mode, base frame,
        # with robosuite's own transform helpers (its quat2mat rounds through
        # float32; so must we).
        T, d = self._T, self.data
        lo, hi, mid = self._arm_in
        delta = (np.clip(action[:6], lo, hi) - mid) * self._arm_scale + self._arm_out
        origin = T.make_pose(np.array(d.site_xpos[self.base_site]), np.array(d.site_xmat[self.base_site].reshape(3, 3)))
        origin_inv = T.pose_inv(origin)
        world = np.eye(4)
        world[:3, 3] = ref_pos
        goal_pos = T.pose_in_A_to_pose_in_B(world, origin_inv)[:3, 3] + delta[0:3]
        rot = T.quat2mat(T.axisangle2quat(delta[3:6]))
        current = T.pose_in_A_to_pose_in_B(T.make_pose(ref_pos, ref_mat), origin_inv)[:3, :3]
        self._goal[:3] = goal_pos
        self._goal[3:] = np.dot(rot, current).ravel()
        # PandaGripper.format_action integrates the sign of the command; SimpleGripController scales it.
        g = self._gripper_action + np.array([-1.0, 1.0]) * self._grip_speed * np.sign(action[6:7])
        self._gripper_action = np.clip(g, -1.0, 1.0)
        lo, hi, mid = self._grip_in
        self._gripper_goal = (np.clip(self._gripper_action, lo, hi) - mid) * self._grip_scale + self._grip_out

    def step(self, action: np.ndarray) -> None:
        """Advance one control step with the 7-D ``action``, as ``env.step(action)`` would (no observation)."""
        m, d = self.model, self.data
        action = np.asarray(action, dtype=float)
        jacp, jacr, M, tau, goal, prm, idx = self._jacp, self._jacr, self._M, self._tau, self._goal, self._prm, self._idx
        eef, base, arm_act = self.eef_site, self.base_site, self._arm_act
        for i in range(self.n_substeps):
            mujoco.mj_step1(m, d)
            c = self._cached
            if c is not None:
                self._cached = None
                if i == 0:
                    self._set_goal(action, c["ref_pos"], c["ref_ori_mat"])
                    self._write_gripper()
                vel = np.concatenate([c["ref_pos_vel"], c["ref_ori_vel"]])
                _osc_core(c["J_full"], vel, c["mass_matrix"], c["joint_pos"], c["joint_vel"], d.qfrc_bias[idx[1]],
                          c["ref_pos"], c["ref_ori_mat"].ravel(), d.site_xpos[base], d.site_xmat[base], goal, prm, tau)
            else:
                ref_pos, ref_mat = d.site_xpos[eef], d.site_xmat[eef]
                if i == 0:
                    self._set_goal(action, np.array(ref_pos), np.array(ref_mat.reshape(3, 3)))
                    self._write_gripper()
                mujoco.mj_jacSite(m, d, jacp, jacr, eef)
                mujoco.mj_fullM(m, M, d.qM)
                _osc_torques(M, jacp, jacr, d.qpos, d.qvel, d.qfrc_bias, ref_pos, ref_mat,
                             d.site_xpos[base], d.site_xmat[base], goal, prm, idx, tau)
            d.ctrl[arm_act] = tau
            mujoco.mj_step2(m, d)
        env = self.env
        env.timestep += 1
        env.cur_time += env.control_timestep

    def _write_gripper(self) -> None:
        v = self._grip_bias + self._grip_weight * self._gripper_goal
        self.data.ctrl[self._grip_act] = np.clip(v, *self._grip_range)

    def observations(self) -> dict[str, np.ndarray]:
        """Return robosuite's proprioceptive observations after :meth:`step`, by their observable names.

        ``{prefix}eef_pos`` (3,) m, ``{prefix}eef_quat`` (4,) xyzw and
        ``{prefix}gripper_qpos`` (2,) m. robosuite samples these at the control
        rate on the last substep, after ``mj_step2``: the site position and the
        hand body's quaternion from that substep's ``mj_step1`` kinematics, the
        finger joints from the integrated ``qpos``, which is what the MjData
        holds after :meth:`step` (and after ``env.reset()``), so they are read
        from there.
        """
        d, p = self.data, self._prefix
        return {
            f"{p}eef_pos": np.array(d.site_xpos[self.eef_site]),
            f"{p}eef_quat": np.array(d.xquat[self.eef_body])[[1, 2, 3, 0]],
            f"{p}gripper_qpos": np.array(d.qpos[self.gripper_qpos_index]),
        }
