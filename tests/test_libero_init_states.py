"""LIBERO workcells with ``init_state = "per_seed"``: episode seed s starts from the suite's init state s mod N.

As openvla's LIBERO evaluation runs episode k from init state k. Real LIBERO
scenes, real physics (resets, a few steps); the modules stay where the
reference init state (0) puts them.
"""

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng
from twoterm_cli.workcells import libero_scene as ls
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import (PER_SEED, REFERENCE_INIT_STATE, WorkcellError, WorkcellSpec, builtin_names,
                                        load)
from twoterm_cli.workcells.template import template

LIBERO = [n for n in builtin_names() if n.startswith("libero_")]


@pytest.fixture(scope="module")
def frontier():
    wc = Workcell(load("libero_frontier_bench"))
    yield wc
    wc.close()


def _states(spec):
    return ls.resolve_task(spec.libero.suite, spec.libero.task).init_states()


def _object_qpos(wc, name):
    m = wc.sim.model
    jid = m.joint_name2id(wc.env.objects_dict[name].joints[-1])
    a = int(m._model.jnt_qposadr[jid])
    return np.array(wc.sim.data._data.qpos[a:a + 7])


def test_every_builtin_libero_workcell_is_per_seed():
    for name in LIBERO:
        assert load(name).libero.init_state == PER_SEED, name


def test_two_seeds_start_at_their_own_init_states_and_the_modules_stay(frontier):
    wc, spec = frontier, frontier.spec
    states = _states(spec)
    n = states.shape[0]
    assert n == 50
    starts, bodies = {}, {}
    for seed in (3, 17):
        wc.reset(seed, episode_rng(seed, LAYOUT_STREAM))
        assert wc.env.init_index == seed % n
        want = states[seed % n]
        qpos = np.array(wc.sim.data._data.qpos)
        # Every joint the suite's init state sets, but the distractor the module replaces (parked out of the scene).
        assert np.array_equal(qpos[:ls.ROBOT_NQ], want[1:1 + ls.ROBOT_NQ])
        for k, name in enumerate(wc.env.facts.objects):
            a = 1 + ls.ROBOT_NQ + 7 * k
            if name not in spec.libero.replaces:
                assert np.array_equal(_object_qpos(wc, name), want[a:a + 7]), (seed, name)
        starts[seed] = _object_qpos(wc, spec.payload)
        bodies[seed] = np.array(wc.sim.model._model.body_pos[wc.env.module_bodies])
    # Different init states put the payload at different spots; the modules did not move with it,
    # and stand where the file (derived from the reference init state) says.
    assert np.linalg.norm(starts[3][:2] - starts[17][:2]) > 1e-3
    assert np.array_equal(bodies[3], bodies[17])
    top = wc.env.surface_top()
    assert bodies[3][0][:2] == pytest.approx(np.add(spec.modules[0].center_m, top[:2]), abs=1e-9)
    ref = states[REFERENCE_INIT_STATE]
    a = 1 + ls.ROBOT_NQ + 7 * wc.env.facts.objects.index(spec.payload)
    assert spec.pick_m == pytest.approx(tuple(ref[a:a + 2]), abs=1e-12)  # the spec's pick: the reference init state's


def test_seeds_s_and_s_plus_n_start_identically(frontier):
    wc = frontier
    n = _states(wc.spec).shape[0]
    wc.reset(3, episode_rng(3, LAYOUT_STREAM))
    a, body_a = wc.get_state(), np.array(wc.sim.model._model.body_pos)
    obs_a = wc.step(np.array([0.2, -0.1, 0.1, 0, 0, 0, -1]))
    wc.reset(3 + n, episode_rng(3 + n, LAYOUT_STREAM))
    assert wc.env.init_index == 3
    assert np.array_equal(wc.get_state(), a) and np.array_equal(wc.sim.model._model.body_pos, body_a)
    obs_b = wc.step(np.array([0.2, -0.1, 0.1, 0, 0, 0, -1]))
    assert np.array_equal(obs_a.payload_pos, obs_b.payload_pos) and np.array_equal(obs_a.eef_pos, obs_b.eef_pos)


def test_a_fixed_index_keeps_every_seed_on_it(frontier):
    spec = frontier.spec
    fixed = dataclasses.replace(spec.libero, init_state=7)
    assert [fixed.init_index(s, 50) for s in (0, 3, 49, 50)] == [7, 7, 7, 7]
    assert [spec.libero.init_index(s, 50) for s in (0, 3, 49, 50, 191)] == [0, 3, 49, 0, 41]


@pytest.mark.slow
def test_the_start_is_libero_s_own_set_init_state(frontier):
    """The payload and goal stand where LIBERO's own ControlEnv puts them after ``set_init_state(states[k])``."""
    from libero.libero.envs.env_wrapper import ControlEnv

    wc, spec = frontier, frontier.spec
    task = ls.resolve_task(spec.libero.suite, spec.libero.task)
    theirs = ControlEnv(task.bddl_file, use_camera_obs=False, has_offscreen_renderer=False)
    try:
        theirs.reset()
        for seed in (3, 17, 53):
            theirs.set_init_state(task.init_states()[seed % 50])
            wc.reset(seed, episode_rng(seed, LAYOUT_STREAM))
            for name in (spec.payload, wc.env.facts.goal):
                got = wc.sim.data.xpos[wc.env.obj_body_id[name]]
                want = theirs.env.sim.data.xpos[theirs.env.obj_body_id[name]]
                assert np.allclose(got, want, atol=1e-12), (seed, name)
    finally:
        theirs.close()


def test_the_arm_identity_names_the_init_state_mode():
    spec = load("libero_frontier_bench")
    fixed = dataclasses.replace(spec, libero=dataclasses.replace(spec.libero, init_state=0)).with_digest()
    assert spec.to_data()["libero"]["init_state"] == PER_SEED and fixed.to_data()["libero"]["init_state"] == 0
    assert spec.digest != fixed.digest
    arm = lambda s: ArmConfig(workcell=s.name, policy="scripted", workcell_spec=s.to_data(), max_steps=s.max_steps)  # noqa: E731
    assert arm(spec).config_hash != arm(fixed).config_hash
    assert arm(spec).identity()["workcell_spec"]["libero"]["init_state"] == PER_SEED
    back = WorkcellSpec.from_data(spec.to_data())
    assert back.libero == spec.libero and back.digest == spec.digest
    assert WorkcellSpec.from_data(fixed.to_data()).libero.init_state == 0


def test_init_template_keeps_per_seed(tmp_path):
    spec = load("libero_frontier_bench")
    text = template(spec, name="mine")
    assert 'init_state = "per_seed"' in text
    p = tmp_path / "mine.toml"
    p.write_text(text)
    assert load(str(p)).libero == spec.libero


@pytest.mark.parametrize("value,says", [
    ('"per-seed"', "did you mean 'per_seed'"),
    ('"random"', 'or "per_seed"'),
    ("-1", "init states 0..49"),
    ("1.5", 'or "per_seed"'),
])
def test_a_bad_init_state_is_one_line_naming_file_and_field(tmp_path, value, says):
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\ndescription = "d"\nmax_steps = 50\n\n[libero]\nsuite = "libero_object"\ntask = 3\n'
                 f'init_state = {value}\n\n[[module]]\ncenter_mm = [40, 80]\nseparation_mm = 50\n'
                 'busbar_mm = [8, 24, 6]\nheight_mm = 196\n')
    with pytest.raises(WorkcellError) as e:
        load(str(p))
    assert "field 'libero.init_state'" in str(e.value) and says in str(e.value) and str(p) in str(e.value)
    r = CliRunner().invoke(app, ["workcells", "show", str(p)])
    lines = [ln for ln in r.output.strip().splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "field 'libero.init_state'" in lines[0] and "mine.toml" in lines[0]


def test_an_episode_does_not_depend_on_which_seed_a_process_ran_first(frontier):
    """The payload's geometry is measured at the reference init state, whatever the first seed (workers differ)."""
    frontier.reset(0, episode_rng(0, LAYOUT_STREAM))
    fresh = Workcell(load("libero_frontier_bench"))
    try:
        out = []
        for wc in (fresh, frontier):  # the fresh one's first reset is seed 17
            obs = wc.reset(17, episode_rng(17, LAYOUT_STREAM))
            obs = wc.step(np.array([0.2, -0.1, 0.1, 0, 0, 0, -1]))
            out.append((obs.payload_pos, obs.payload_half_height, obs.grasp_offset, wc.get_state()))
        for a, b in zip(*out):
            assert np.array_equal(a, b)
    finally:
        fresh.close()
