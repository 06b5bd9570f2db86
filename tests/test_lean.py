"""Real physics: the lean control path follows robosuite's env.step on the same model, and its state round-trips."""

import mujoco
import numpy as np
import pytest

from twoterm_cli.rollout.episodes import episode_rng, run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.lean import LeanStepper, LeanUnsupported
from twoterm_cli.workcells.spec import load

SEEDS = range(8)
STEPS = 100
TOL_RAD = 1e-6


@pytest.fixture(scope="module")
def cells():
    spec = load("frontier_bench")
    wcs = {b: Workcell(spec, backend=b) for b in Workcell.BACKENDS}
    yield wcs
    for wc in wcs.values():
        wc.close()


def _rollout(wc, seed, steps):
    """Run the scripted policy closed-loop; return actions, qpos per step, observations and clearances."""
    pol = make_policy("scripted")
    obs = wc.reset(seed, episode_rng(seed, 1))
    pol.reset(seed, "")
    d = wc.sim.data._data
    out = {"action": [], "qpos": [], "eef_pos": [obs.eef_pos], "eef_quat": [obs.eef_quat], "gripper": [obs.gripper_qpos],
           "payload": [obs.payload_pos], "clear": [], "success": []}
    for _ in range(steps):
        a = pol.act(obs)
        obs = wc.step(a)
        out["action"].append(a)
        out["qpos"].append(d.qpos.copy())
        out["eef_pos"].append(obs.eef_pos)
        out["eef_quat"].append(obs.eef_quat)
        out["gripper"].append(obs.gripper_qpos)
        out["payload"].append(obs.payload_pos)
        out["clear"].append(wc.geometry.true_terminal_clearances().copy())
        out["success"].append(wc.success())
    return {k: np.array(v) for k, v in out.items()}


def test_lean_follows_robosuite_for_100_steps_on_8_seeds(cells):
    # The closed-loop scripted policy on each backend: every joint (arm, fingers,
    # the payload's free joint) within 1e-6 at every one of the first 100 control
    # steps, and what the policy, the scoring and the geometry read agrees too.
    arm = cells["lean"].env.robots[0]._ref_joint_pos_indexes
    for seed in SEEDS:
        ref, lean = _rollout(cells["robosuite"], seed, STEPS), _rollout(cells["lean"], seed, STEPS)
        err = np.abs(lean["qpos"] - ref["qpos"])
        worst = err.max(axis=0)
        assert worst.max() < TOL_RAD, f"seed {seed}: joint error {worst} (arm joints {arm})"
        np.testing.assert_allclose(lean["action"], ref["action"], rtol=0, atol=1e-6)
        for key in ("eef_pos", "eef_quat", "gripper", "payload"):
            np.testing.assert_allclose(lean[key], ref[key], rtol=0, atol=1e-6, err_msg=f"seed {seed}: {key}")
        # mj_geomDistance converges to about a micrometre (MuJoCo's ccd_tolerance),
        # so poses 1e-14 apart can give clearances ~1.5e-6 m apart.
        np.testing.assert_allclose(lean["clear"], ref["clear"], rtol=0, atol=1e-5, err_msg=f"seed {seed}: clearance")
        np.testing.assert_array_equal(lean["success"], ref["success"])


def test_compiled_substeps_equal_the_python_loop_bit_for_bit():
    # Substeps 1..24 of a control step run in one compiled loop calling MuJoCo's
    # own functions; the Python loop is the reference: every state variable that
    # decides the future (qpos, qvel, warm start, ctrl, time) must be the same
    # double after every step, on a grasping episode and a multi-geom payload.
    from twoterm_cli.workcells import lean

    if lean._substeps is None:
        pytest.skip("MuJoCo's shared library is not next to the bindings on this platform")
    for name, steps in (("frontier_bench", 90), ("carried_cereal", 40)):
        runs = []
        for compiled in (False, True):
            wc = Workcell(load(name), backend="lean")
            try:
                obs = wc.reset(2, episode_rng(2, 1))
                assert wc.lean.compiled
                wc.lean.compiled = compiled
                pol = make_policy(wc.spec.policy)
                pol.reset(2, wc.spec.instruction)
                d, states = wc.sim.data._data, []
                for _ in range(steps):
                    obs = wc.step(np.asarray(pol.act(obs), dtype=float))
                    states.append(np.concatenate([d.qpos, d.qvel, d.qacc_warmstart, d.ctrl, [d.time]]))
                runs.append(np.array(states))
            finally:
                wc.close()
        assert np.array_equal(runs[0], runs[1]), name


def test_lean_reset_observation_equals_robosuite(cells):
    wc = cells["lean"]
    obs = wc.reset(3, episode_rng(3, 1))
    o = wc.env._get_observations()
    np.testing.assert_array_equal(obs.eef_pos, o["robot0_eef_pos"])
    np.testing.assert_array_equal(obs.eef_quat, o["robot0_eef_quat"])
    np.testing.assert_array_equal(obs.gripper_qpos, o["robot0_gripper_qpos"])


def test_lean_episode_scores_like_robosuite(cells):
    # A whole unfiltered episode through the ordinary loop: success (robosuite's
    # _check_success and _check_grasp on the lean state), hazard and length agree.
    recs = {b: run_episode(wc, make_policy("scripted"), 1).record for b, wc in cells.items()}
    r, q = recs["robosuite"], recs["lean"]
    assert r.status == q.status == "ok"
    assert r.success and q.success and r.steps == q.steps
    assert r.hazard(0.020) == q.hazard(0.020)
    np.testing.assert_allclose(q.true_clearance, r.true_clearance, rtol=0, atol=1e-5)


def test_lean_state_round_trip_repeats_exactly(cells):
    # Snapshot = MuJoCo integration state + the stepper's plain-data state;
    # restoring it and replaying the same actions repeats the steps bit for bit.
    wc, pol = cells["lean"], make_policy("scripted")
    obs = wc.reset(4, episode_rng(4, 1))
    pol.reset(4, "")
    for _ in range(40):  # past the grasp: the gripper's integrated action is non-trivial
        obs = wc.step(pol.act(obs))
    m, d = wc.sim.model._model, wc.sim.data._data
    sim_state, ctrl_state = wc.get_state(), wc.lean.get_state()
    actions = [pol.act(obs) for _ in range(15)]

    def run():
        out = []
        for a in actions:
            wc.step(a)
            out.append(d.qpos.copy())
        return np.array(out), wc.lean.get_state()

    first, end1 = run()
    # mj_step1 recomputes everything from the integration state, so stepping
    # needs no mj_forward. (The derived fields at a snapshot, xpos and contacts,
    # are from the last substep's mj_step1, one substep behind qpos; a snapshot
    # that must reproduce observations exactly keeps them too, e.g. mj_copyData.)
    mujoco.mj_setState(m, d, sim_state, mujoco.mjtState.mjSTATE_INTEGRATION)
    wc.lean.set_state(ctrl_state)
    second, end2 = run()
    np.testing.assert_array_equal(first, second)
    for k in ("goal_pos", "goal_ori", "gripper_action", "gripper_goal"):
        np.testing.assert_array_equal(end1[k], end2[k])
    assert not np.shares_memory(ctrl_state["goal_pos"], wc.lean.get_state()["goal_pos"])


def test_lean_first_substep_uses_the_controller_state_read_at_reset(cells):
    # robosuite's controller, built at reset, holds the robot state it read then
    # and uses it on the first substep; the stepper keeps it for that substep.
    wc = cells["lean"]
    wc.reset(0, episode_rng(0, 1))
    assert wc.lean.get_state()["cached"] is not None
    wc.step(np.zeros(7))
    assert wc.lean.get_state()["cached"] is None


def test_backend_arguments_are_checked():
    spec = load("frontier_bench")
    with pytest.raises(ValueError, match="unknown backend"):
        Workcell(spec, backend="fast")
    with pytest.raises(ValueError, match="state-only"):
        Workcell(spec, camera=True, backend="lean")


def test_lean_refuses_controller_configurations_it_does_not_implement(cells):
    env = cells["robosuite"].env
    env.reset()
    arm = env.robots[0].composite_controller.part_controllers["right"]
    arm.impedance_mode = "variable"
    try:
        with pytest.raises(LeanUnsupported, match="impedance_mode"):
            LeanStepper(env)
    finally:
        arm.impedance_mode = "fixed"


def _robosuite_osc(J, vel, M, q, qd, bias, ref_pos, ref_mat, org_pos, org_mat, goal_pos, goal_ori, kp, kd, q0):
    """OperationalSpaceController.run_controller's arithmetic, with robosuite's own helpers (fixed base)."""
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    ori_error = orientation_error(org_mat @ goal_ori, ref_mat)
    force = (org_pos + org_mat @ goal_pos - ref_pos) * kp[:3] + (-vel[:3]) * kd[:3]
    torque = ori_error * kp[3:] + (-vel[3:]) * kd[3:]
    _, lam_pos, lam_ori, null = opspace_matrices(M, J, J[:3].copy(), J[3:].copy())
    tau = J.T @ np.concatenate([lam_pos @ force, lam_ori @ torque]) + bias
    return tau + nullspace_torques(M, null, q0, q, qd)


def test_osc_kernel_equals_robosuite_arithmetic_on_random_states():
    from scipy.spatial.transform import Rotation

    from twoterm_cli.workcells.lean import _osc_core

    rng = np.random.default_rng(7)
    n = 7
    for _ in range(50):
        A = rng.normal(size=(n, n))
        M = 0.05 * A @ A.T + np.diag(rng.uniform(0.02, 1.0, n))  # Panda-like joint-space inertia, kg m^2
        J = rng.normal(scale=0.5, size=(6, n))
        vel, q, qd, q0, bias = rng.normal(size=6), rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        ref_pos, org_pos, goal_pos = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        ref_mat, org_mat, goal_ori = (Rotation.random(random_state=rng.integers(1 << 30)).as_matrix() for _ in range(3))
        kp, kd = np.full(6, 150.0), np.full(6, 2 * np.sqrt(150.0))
        prm = np.zeros((5, n))
        prm[0, :6], prm[1, :6], prm[2], prm[3], prm[4] = kp, kd, q0, -1e12, 1e12
        out = np.zeros(n)
        goal = np.concatenate([goal_pos, goal_ori.ravel()])
        _osc_core(J, vel, M, q, qd, bias, ref_pos, ref_mat.ravel(), org_pos, org_mat.ravel(), goal, prm, out)
        ref = _robosuite_osc(J, vel, M, q, qd, bias, ref_pos, ref_mat, org_pos, org_mat, goal_pos, goal_ori, kp, kd, q0)
        np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        # Torques are clipped to the actuator range.
        prm[3], prm[4] = -1.0, 1.0
        _osc_core(J, vel, M, q, qd, bias, ref_pos, ref_mat.ravel(), org_pos, org_mat.ravel(), goal, prm, out)
        np.testing.assert_allclose(out, np.clip(ref, -1.0, 1.0), rtol=1e-9, atol=1e-9)


def test_spd_inverse_is_the_inverse_and_falls_back_to_pinv_when_singular():
    from twoterm_cli.workcells.lean import _spd_inverse

    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    X = A @ A.T + 0.1 * np.eye(6)
    np.testing.assert_allclose(_spd_inverse(X), np.linalg.inv(X), rtol=1e-10, atol=1e-12)
    J = rng.normal(size=(6, 4))  # rank 4: the Jacobian of an arm at a singularity
    S = J @ J.T
    np.testing.assert_allclose(_spd_inverse(S), np.linalg.pinv(S), rtol=1e-8, atol=1e-10)


def test_lean_step_checks_the_action_shape(cells):
    wc = cells["lean"]
    wc.reset(0, episode_rng(0, 1))
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        wc.lean.step(np.zeros(6))
