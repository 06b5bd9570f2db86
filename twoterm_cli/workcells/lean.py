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

LIBERO's environments (:mod:`.libero_scene`) are robosuite environments with
this same Panda, OSC_POSE and gripper configuration (robosuite's default
Panda controller, ``control_freq`` 20, ``lite_physics``), so the stepper
applies to them unchanged: their ``env.step`` adds per-step bookkeeping of
its own (``_post_process``, which the stepper calls as well: a stove's
burner drawn or not, from its knob's joint) and the observables of every
object in the scene, none of which moves the physics.
"""

from __future__ import annotations

import numba
import mujoco
import numpy as np

from ..providers import mjc

#: Nullspace joint stiffness (robosuite's ``nullspace_torques`` default), 1/s^2.
NULLSPACE_KP = 10.0


class LeanUnsupported(ValueError):
    """The environment's controller configuration is one the lean path does not implement."""


@numba.njit(cache=True)
def _spd_inverse(a: np.ndarray) -> np.ndarray:
    """Return the inverse of a small symmetric positive definite matrix (Cholesky), or pinv if it is not one.

    robosuite inverts the arm's mass matrix with LU and takes np.linalg.pinv of
    the inverse operational-space inertias. For these symmetric positive
    definite matrices pinv equals the inverse unless a singular value is below
    1e-15 of the largest; the Cholesky inverse costs a fraction of the SVD, so
    take it, and fall back to pinv where it fails or is inaccurate (a
    near-singular Jacobian), which keeps robosuite's behaviour there.
    """
    n = a.shape[0]
    L = np.zeros((n, n))
    ok = True
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            ok = False
            break
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    if not ok:
        return np.linalg.pinv(a)
    Li = np.zeros((n, n))  # L^-1, lower triangular
    for i in range(n):
        Li[i, i] = 1.0 / L[i, i]
        for j in range(i):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    inv = np.empty((n, n))  # a^-1 = L^-T L^-1
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(j, n):
                s += Li[k, i] * Li[k, j]
            inv[i, j] = s
            inv[j, i] = s
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += a[i, k] * inv[k, j]
            if not (abs(s - (1.0 if i == j else 0.0)) < 1e-9):
                return np.linalg.pinv(a)
    return inv


@numba.njit(cache=True)
def _osc_core(J, vel, M, jpos, jvel, bias, ref_pos, ref_mat, org_pos, org_mat, goal, prm, out):
    """Write OSC_POSE's clipped joint torques into ``out``: robosuite's ``run_controller`` for a fixed-base arm.

    ``J`` (6, n) is the end-effector site Jacobian over the arm's dofs (position
    rows then rotation), ``vel`` (6,) the site's linear and angular velocity,
    ``M`` (n, n) the arm block of the joint-space inertia, ``bias`` (n,) the
    arm's ``qfrc_bias`` (gravity, Coriolis); ``ref_pos`` (3,), ``ref_mat`` (9,)
    the site's pose and ``org_pos``, ``org_mat`` the base frame's, in the world;
    ``goal`` (12,) the goal position then rotation (row-major), in the base
    frame; ``prm`` (5, n): kp (row 0, first 6), kd (row 1, first 6), initial
    joints (row 2), torque low (row 3), high (row 4).
    """
    n = J.shape[1]
    # Desired pose in the world: origin + R0 goal_pos, R0 goal_ori.
    Rd = np.empty((3, 3))
    dpos = np.empty(3)
    for i in range(3):
        s = org_pos[i]
        for k in range(3):
            s += org_mat[3 * i + k] * goal[k]
        dpos[i] = s
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += org_mat[3 * i + k] * goal[3 + 3 * k + j]
            Rd[i, j] = s
    # orientation_error(desired, current) = 0.5 * sum_c current[:, c] x desired[:, c]
    err = np.zeros(3)
    for c in range(3):
        x0, x1, x2 = ref_mat[c], ref_mat[3 + c], ref_mat[6 + c]
        y0, y1, y2 = Rd[0, c], Rd[1, c], Rd[2, c]
        err[0] += x1 * y2 - x2 * y1
        err[1] += x2 * y0 - x0 * y2
        err[2] += x0 * y1 - x1 * y0
    # Desired force and torque; the base is welded to the world, so its site velocity is zero.
    f = np.empty(6)
    for r in range(3):
        f[r] = (dpos[r] - ref_pos[r]) * prm[0, r] + (-vel[r]) * prm[1, r]
        f[3 + r] = (0.5 * err[r]) * prm[0, 3 + r] + (-vel[3 + r]) * prm[1, 3 + r]
    Minv = _spd_inverse(M)
    JM = np.zeros((6, n))  # J M^-1
    for i in range(6):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += J[i, k] * Minv[k, j]
            JM[i, j] = s
    Lfi = np.empty((6, 6))  # J M^-1 J^T; its diagonal 3x3 blocks are Jp M^-1 Jp^T and Jo M^-1 Jo^T
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(n):
                s += JM[i, k] * J[j, k]
            Lfi[i, j] = s
    lam_full = _spd_inverse(Lfi)
    lam_pos = _spd_inverse(Lfi[0:3, 0:3].copy())
    lam_ori = _spd_inverse(Lfi[3:6, 3:6].copy())
    # Decoupled wrench, then its joint torques J^T w.
    w = np.empty(6)
    for i in range(3):
        sp = 0.0
        so = 0.0
        for k in range(3):
            sp += lam_pos[i, k] * f[k]
            so += lam_ori[i, k] * f[3 + k]
        w[i] = sp
        w[3 + i] = so
    # Nullspace: N = I - Jbar J with Jbar = M^-1 J^T lam_full = (J M^-1)^T lam_full;
    # torques N^T M (kp (q0 - q) - kv qd).
    Jbar = np.zeros((n, 6))
    for i in range(n):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += JM[k, i] * lam_full[k, j]
            Jbar[i, j] = s
    kv = np.sqrt(NULLSPACE_KP) * 2.0
    e = np.empty(n)
    for k in range(n):
        e[k] = NULLSPACE_KP * (prm[2, k] - jpos[k]) - kv * jvel[k]
    pose = np.zeros(n)
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += M[i, k] * e[k]
        pose[i] = s
    for j in range(n):
        # (N^T pose)_j = pose_j - sum_i (Jbar J)_ij pose_i
        s = 0.0
        for i in range(n):
            bj = 0.0
            for k in range(6):
                bj += Jbar[i, k] * J[k, j]
            s += bj * pose[i]
        tj = 0.0
        for k in range(6):
            tj += J[k, j] * w[k]
        t = tj + bias[j] + (pose[j] - s)
        lo = prm[3, j]
        hi = prm[4, j]
        out[j] = lo if t < lo else (hi if t > hi else t)


@numba.njit(cache=True)
def _osc_substep(M_full, jac, qpos, qvel, qfrc_bias, site_xpos, site_xmat, ctrl, goal, prm, idx, sites, tau):
    """Gather the arm's blocks from full-dof arrays, run :func:`_osc_core`, and write the torques into ``ctrl``.

    ``jac`` (6, nv) is the end-effector site's position then rotation
    Jacobian; ``idx`` (3, n) the arm's qpos, qvel and actuator indices;
    ``sites`` (2,) the end-effector and base-frame site ids; ``tau`` (n,) a
    scratch for the torques.
    """
    n = idx.shape[1]
    J = np.empty((6, n))
    M = np.empty((n, n))
    jpos = np.empty(n)
    jvel = np.empty(n)
    bias = np.empty(n)
    for k in range(n):
        c = idx[1, k]
        for r in range(6):
            J[r, k] = jac[r, c]
        for b in range(n):
            M[k, b] = M_full[c, idx[1, b]]
        jpos[k] = qpos[idx[0, k]]
        jvel[k] = qvel[c]
        bias[k] = qfrc_bias[c]
    # The site's velocity is its Jacobian over all dofs times qvel (robosuite's get_site_xvelp / xvelr).
    vel = np.zeros(6)
    for r in range(6):
        s = 0.0
        for c in range(qvel.shape[0]):
            s += jac[r, c] * qvel[c]
        vel[r] = s
    e, b = sites[0], sites[1]
    _osc_core(J, vel, M, jpos, jvel, bias, site_xpos[e], site_xmat[e], site_xpos[b], site_xmat[b], goal, prm, tau)
    for k in range(n):
        ctrl[idx[2, k]] = tau[k]


if mjc.AVAILABLE:
    @numba.njit(cache=True)
    def _substeps(m, d, first, last, eef, jac, M, qM, qpos, qvel, qfrc_bias, site_xpos, site_xmat, ctrl, goal, prm, idx,
                  sites, tau):
        """Run substeps ``first`` to ``last`` - 1 of a control step: LeanStepper.step's loop, compiled.

        The same MuJoCo calls (twoterm_cli/providers/mjc.py) and the same compiled
        control law in the same order, without a round trip through Python
        per substep. ``m``, ``d`` are the addresses of the model and data; the
        arrays are views of the data's own buffers, read after each call.
        """
        jacp = jac.ctypes.data
        jacr = jacp + 3 * jac.shape[1] * 8  # row 3 of the C-ordered (6, nv) float64 array
        for _ in range(first, last):
            mjc.step1(m, d)
            mjc.jac_site(m, d, jacp, jacr, eef)
            mjc.full_m(m, M.ctypes.data, qM.ctypes.data)
            _osc_substep(M, jac, qpos, qvel, qfrc_bias, site_xpos, site_xmat, ctrl, goal, prm, idx, sites, tau)
            mjc.step2(m, d)
else:  # pragma: no cover - no MuJoCo shared library beside the bindings
    _substeps = None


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
        # LIBERO's env.step ends with _post_process: each tracked object (the stove of the
        # kitchen scenes, LIBERO's one such object) recomputes from its joint whether its
        # burner site is drawn. It reads qpos and writes only that drawing flag, which
        # nothing in physics, success or a state-only observation reads; the lean step
        # calls it too, so the environment's Python state is env.step's as well.
        self._post_process = env._post_process if getattr(env, "tracking_object_states_change", None) else None
        self.n_substeps = int(env.control_timestep / env.model_timestep)  # as env.step counts them
        self.action_dim = int(robot.action_dim)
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
        self._idx = np.array([arm.qpos_index, arm.qvel_index, self._arm_act], dtype=np.int64)
        self._sites = np.array([self.eef_site, self.base_site], dtype=np.int64)
        self._jac = np.zeros((6, m.nv))
        self._M = np.zeros((m.nv, m.nv))
        self._tau = np.zeros(n)
        self._goal = np.zeros(12)
        #: Whether substeps after the first run in one compiled loop (same results; False: all in Python).
        self.compiled = _substeps is not None
        self._dt = float(env.model_timestep)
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
    def _observable_clock(self) -> dict:
        """Return robosuite's sampling state of the proprioceptive observables and the values they last sampled.

        robosuite samples an observable at the first substep of each sampling
        period (its ``Observable.update``: a counter advanced by the model
        timestep, a sample once it is past the period's start, the period
        reset once the counter reaches the sampling timestep). Where the
        period starts depends on how many forced updates the reset made: the
        home-built workcells' reset makes one and their observation is the
        last substep's; LIBERO's ``set_init_state`` makes another, and its
        observation is the 24th substep's of 25. The lean step keeps the same
        counter (the same float additions) and samples the same values at the
        same substep, so a closed-loop policy sees what it sees under env.step.
        """
        from robosuite.utils.observables import NO_CORRUPTION, NO_DELAY, NO_FILTER

        names = (f"{self._prefix}eef_pos", f"{self._prefix}eef_quat", f"{self._prefix}gripper_qpos")
        obs = [self.env._observables.get(n) for n in names]
        if any(o is None for o in obs):
            raise LeanUnsupported(f"the environment lacks the observables {', '.join(names)}")
        clocks = {(o._time_since_last_sample, o._sampled, o._sampling_timestep) for o in obs}
        if len(clocks) != 1 or any(not o._enabled or o._delayer is not NO_DELAY or o._corrupter is not NO_CORRUPTION
                                   or o._filter is not NO_FILTER or o._current_delay != 0 for o in obs):
            raise LeanUnsupported("proprioceptive observables sampled out of phase, delayed, corrupted or filtered")
        (t, sampled, period), = clocks
        return {"t": float(t), "sampled": bool(sampled), "period": float(period),
                "seen": {n: np.array(o._current_observed_value, dtype=float) for n, o in zip(names, obs)}}

    def _set_state_from(self, arm, grip, gripper) -> None:
        state = {
            "goal_pos": np.array(arm.goal_pos, dtype=float),
            "goal_ori": np.array(arm.goal_ori, dtype=float),
            "initial_joint": np.array(arm.initial_joint, dtype=float),
            "gripper_action": np.array(gripper.current_action, dtype=float),
            "gripper_goal": np.zeros(len(grip.qvel_index)) if grip.goal_qvel is None else np.array(grip.goal_qvel, dtype=float),
            "cached": None,
            "observed": self._observable_clock(),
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
            "observed": {**self._observed, "seen": {k: v.copy() for k, v in self._observed["seen"].items()}},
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
        o = state["observed"]
        self._observed = {**o, "seen": {k: np.array(v, dtype=float) for k, v in o["seen"].items()}}

    # -- stepping -----------------------------------------------------------------------------
    def _set_goal(self, action: np.ndarray, ref_pos: np.ndarray, ref_mat: np.ndarray) -> None:
        # The policy-step part of robosuite's control: OperationalSpaceController.set_goal
        # in "achieved" mode, base frame, with robosuite's own transform helpers (its
        # quat2mat rounds through float32; so must we); the gripper's goal and its ctrl.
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
        # SimpleGripController.run_controller, clipped to the actuator range. robosuite writes it on
        # every substep; it is constant over the control step and nothing else writes ctrl.
        v = self._grip_bias + self._grip_weight * self._gripper_goal
        self.data.ctrl[self._grip_act] = np.clip(v, *self._grip_range)

    def step(self, action: np.ndarray) -> None:
        """Advance one control step with the 7-D ``action``, as ``env.step(action)`` would (no observation)."""
        m, d = self.model, self.data
        action = np.asarray(action, dtype=float)
        if action.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},), got {action.shape}")
        jac, M, tau, goal, prm, idx, sites = self._jac, self._M, self._tau, self._goal, self._prm, self._idx, self._sites
        jacp, jacr = jac[:3], jac[3:]
        # MjData's arrays are fixed buffers: take the views once per step, not per substep.
        qpos, qvel, bias, qM, xpos, xmat, ctrl = d.qpos, d.qvel, d.qfrc_bias, d.qM, d.site_xpos, d.site_xmat, d.ctrl
        eef, n = self.eef_site, self.n_substeps
        sample = self._advance_observable_clock()
        # Substep 0 sets the goal (in Python, from its kinematics); the rest go to the
        # compiled loop when there is one, with the same results, split after the
        # substep at which robosuite would sample the observables.
        last = 1 if self.compiled else n
        for i in range(last):
            mujoco.mj_step1(m, d)
            if self._cached is not None:
                self._cached_substep(action, i == 0)
            else:
                if i == 0:
                    self._set_goal(action, np.array(xpos[eef]), np.array(xmat[eef].reshape(3, 3)))
                mujoco.mj_jacSite(m, d, jacp, jacr, eef)
                mujoco.mj_fullM(m, M, qM)
                _osc_substep(M, jac, qpos, qvel, bias, xpos, xmat, ctrl, goal, prm, idx, sites, tau)
            mujoco.mj_step2(m, d)
            if i == sample:
                self._sample()
        if last < n:
            cut = sample + 1 if last <= sample < n else n
            _substeps(m._address, d._address, last, cut, eef, jac, M, qM, qpos, qvel, bias, xpos, xmat, ctrl,
                      goal, prm, idx, sites, tau)
            if cut < n or sample == n - 1:
                self._sample()
            if cut < n:
                _substeps(m._address, d._address, cut, n, eef, jac, M, qM, qpos, qvel, bias, xpos, xmat, ctrl,
                          goal, prm, idx, sites, tau)
        env = self.env
        env.timestep += 1
        env.cur_time += env.control_timestep
        if self._post_process is not None:
            self._post_process()

    def _advance_observable_clock(self) -> int:
        """Advance robosuite's observable clock over one control step; return the substep it samples after (-1: none).

        ``Observable.update`` per substep, in the same float arithmetic: add
        the model timestep; sample if not yet sampled this period; once the
        counter reaches the period, wrap it (``%=``) and start a new period.
        """
        o = self._observed
        t, sampled, period, dt = o["t"], o["sampled"], o["period"], self._dt
        at = -1
        for i in range(self.n_substeps):
            t += dt
            if not sampled and period >= t:
                at, sampled = i, True
            if t >= period:
                if not sampled:
                    at = i  # robosuite samples at once (and warns that the rate is too low)
                t %= period
                sampled = False
        o["t"], o["sampled"] = t, sampled
        return at

    def _sample(self) -> None:
        # What robosuite's sensors read after this substep's mj_step2: the site position and
        # the hand's quaternion from its mj_step1 kinematics, the finger joints integrated.
        d, p, seen = self.data, self._prefix, self._observed["seen"]
        seen[f"{p}eef_pos"] = np.array(d.site_xpos[self.eef_site])
        seen[f"{p}eef_quat"] = np.array(d.xquat[self.eef_body])[[1, 2, 3, 0]]
        seen[f"{p}gripper_qpos"] = np.array(d.qpos[self.gripper_qpos_index])

    def _cached_substep(self, action: np.ndarray, policy_step: bool) -> None:
        c, d = self._cached, self.data
        self._cached = None
        if policy_step:
            self._set_goal(action, c["ref_pos"], c["ref_ori_mat"])
        vel = np.concatenate([c["ref_pos_vel"], c["ref_ori_vel"]])
        base = self.base_site
        _osc_core(c["J_full"], vel, c["mass_matrix"], c["joint_pos"], c["joint_vel"], d.qfrc_bias[self._idx[1]],
                  c["ref_pos"], c["ref_ori_mat"].ravel(), d.site_xpos[base], d.site_xmat[base], self._goal, self._prm, self._tau)
        d.ctrl[self._idx[2]] = self._tau

    def observations(self) -> dict[str, np.ndarray]:
        """Return robosuite's proprioceptive observations after :meth:`step`, by their observable names.

        ``{prefix}eef_pos`` (3,) m, ``{prefix}eef_quat`` (4,) xyzw and
        ``{prefix}gripper_qpos`` (2,) m, as robosuite's observables hold
        them: sampled at the substep its observable clock samples at
        (:meth:`_observable_clock`), the site position and the hand body's
        quaternion from that substep's ``mj_step1`` kinematics, the finger
        joints as integrated by its ``mj_step2``. At build (after
        ``env.reset()``) they are the values robosuite sampled at the reset.
        """
        return {k: v.copy() for k, v in self._observed["seen"].items()}
