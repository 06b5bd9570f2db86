"""The lean backend on LIBERO workcells: LIBERO's own env.step to rounding, and prefix sharing bit for bit.

Real LIBERO scenes (rpent-libero on robosuite 1.5.2 with the libero-pro
assets), real physics, small step caps.
"""

import numpy as np
import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.running.build import make_filter, make_noise
from twoterm_cli.rollout.episodes import run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng
from twoterm_cli.rollout.sharing import ArmRun, branch_mode, run_shared
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.lean import LeanStepper
from twoterm_cli.workcells.spec import load

from test_sharing import _same  # every recorded column equal, as the home-built sharing tests check

W = "libero_frontier_bench"
# Arms that reject on this bench within the cap (the scripted policy's tightest clearance there
# is about 66 mm, so the margins are wide) and that part from one another at different steps.
ARMS = {
    "none": ArmConfig(W, "scripted"),
    "retreat": ArmConfig(W, "scripted", "two_site", 0.07, None, "retreat"),
    "hold": ArmConfig(W, "scripted", "two_site", 0.07, None, "hold"),
    "search": ArmConfig(W, "scripted", "two_site", 0.08, None, "sampled_search"),
    "barrier": ArmConfig(W, "scripted", "composite", 0.08, 0.005, "barrier_projection"),
    "noise": ArmConfig(W, "scripted", "two_site", 0.07, None, "retreat", noise_kind="terminal", noise_sigma_m=0.01),
}
#: As tests/test_lean.py: rounding differences (the kernel's Cholesky inverse against robosuite's
#: LU and pinv) grow through contacts, here to about 1e-8 by the grasp.
TOL = 1e-6


@pytest.fixture(scope="module")
def cells():
    spec = load(W)
    out = {b: Workcell(spec, backend=b) for b in Workcell.BACKENDS}
    yield out
    for wc in out.values():
        wc.close()


def test_the_lean_stepper_reads_libero_s_controller(cells):
    wc = cells["lean"]
    wc.reset(0, episode_rng(0, LAYOUT_STREAM))
    env, lean = wc.env, wc.lean
    from libero.libero.envs.bddl_base_domain import BDDLBaseDomain

    assert isinstance(env, BDDLBaseDomain)  # LIBERO's own problem class (subclassed to add the modules)
    arm = env.robots[0].composite_controller.part_controllers["right"]
    assert env.control_freq == 20 and lean.n_substeps == 25 and arm.lite_physics
    np.testing.assert_array_equal(lean._prm[0, :6], arm.kp)  # LIBERO's controller's gains, read, not assumed
    np.testing.assert_array_equal(lean._prm[1, :6], arm.kd)
    assert lean.compiled


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_lean_replays_libero_env_step_to_rounding(cells, seed):
    """Open loop: the scripted policy's actions from a LIBERO env.step run, replayed on lean steps.

    The observations too: robosuite samples LIBERO's at the 24th substep of 25
    (one forced update more at the init state than the home-built reset), and
    the lean step samples at the same one; reading the last substep instead
    would differ by up to a third of a millimetre.
    """
    ref, lean = cells["robosuite"], cells["lean"]
    pol = make_policy("scripted")
    obs = ref.reset(seed, episode_rng(seed, LAYOUT_STREAM))
    pol.reset(seed, ref.spec.instruction)
    actions, qpos = [], []
    for _ in range(80):
        a = np.asarray(pol.act(obs), dtype=float)
        actions.append(a)
        obs = ref.step(a)  # LIBERO's own env.step
        qpos.append(np.array(ref.sim.data._data.qpos))
    end_ref = obs
    lean.reset(seed, episode_rng(seed, LAYOUT_STREAM))
    assert isinstance(lean.lean, LeanStepper)
    for t, a in enumerate(actions):
        obs = lean.step(a)
        err = np.abs(np.array(lean.sim.data._data.qpos) - qpos[t]).max()
        assert err < TOL, f"seed {seed} step {t}: qpos differs by {err:.3g}"
    for f in ("eef_pos", "eef_quat", "gripper_qpos", "payload_pos", "place_pos"):
        np.testing.assert_allclose(getattr(obs, f), getattr(end_ref, f), rtol=0, atol=TOL, err_msg=f)
    assert lean.success() == ref.success()


@pytest.mark.slow
def test_lean_episode_scores_like_libero_env_step(cells):
    """Closed loop, a whole episode: the same outcome; rounding moves the trajectory by well under a millimetre."""
    pol = make_policy("scripted")
    r = run_episode(cells["robosuite"], pol, 1, max_steps=240).record
    q = run_episode(cells["lean"], pol, 1, max_steps=240).record
    assert r.status == q.status == "ok" and r.success and q.success
    assert abs(r.steps - q.steps) <= 2
    for allowance in (0.010, 0.020):
        assert r.hazard(allowance) == q.hazard(allowance)
    assert abs(r.tightest_clearance_m - q.tightest_clearance_m) < 1e-3


@pytest.mark.slow
def test_shared_equals_from_scratch_on_the_libero_frontier_bench(cells):
    """Prefix sharing (restored in process) gives every arm exactly its --no-share episode."""
    wc, pol = cells["lean"], make_policy("scripted")
    alone = {k: run_episode(wc, pol, 1, make_filter(a), make_noise(a), max_steps=150).record for k, a in ARMS.items()}
    assert branch_mode(wc, pol) == "restore"  # the lean backend's, once reset
    assert sum(alone[k].rejected.any() for k in ARMS if k != "none") >= 4  # the filters act within the cap
    runs = [ArmRun(k, make_filter(a), make_noise(a)) for k, a in ARMS.items()]
    shared = run_shared(wc, pol, 1, runs, max_steps=150)
    for k in ARMS:
        _same(shared[k].record, alone[k], k)
    led = [k for k in ARMS if ARMS[k].filtered and shared[k].record.inherited_steps < shared[k].record.steps]
    assert len(led) >= 2  # arms branched from the trunk's state, restored in process
