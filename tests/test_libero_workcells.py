"""LIBERO workcells: the task's scene with battery modules added, measured and scored as the home-built ones.

Real LIBERO scenes (rpent-libero on robosuite 1.5 with the libero-pro
assets), real physics, small step budgets.
"""

import math
import textwrap

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from twoterm_cli.arms import ArmConfig
from twoterm_cli.cli import app
from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng
from twoterm_cli.workcells import libero_scene as ls
from twoterm_cli.workcells.derived import module_geometry
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import WorkcellError, WorkcellSpec, builtin_names, load

LIBERO = [n for n in builtin_names() if n.startswith("libero_")]


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


@pytest.fixture(scope="module")
def frontier():
    wc = Workcell(load("libero_frontier_bench"))
    yield wc
    wc.close()


def _module_in_model(wc: Workcell) -> None:
    m = wc.sim.model._model
    spec = wc.spec
    for i, mod in enumerate(spec.modules):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"twoterm_module{i}")
        assert b >= 0 and m.body_jntnum[b] == 0  # static: no joints of its own
        for part in ("case", "busbar0", "busbar1"):
            g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"twoterm_module{i}_{part}")
            assert g >= 0 and m.geom_bodyid[g] == b
            assert m.geom_contype[g] and m.geom_conaffinity[g]  # collides
            # Drawn by robosuite's cameras, which show geom group 1 only: a visual twin in the same place.
            v = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"twoterm_module{i}_{part}_visual")
            assert v >= 0 and m.geom_group[v] == 1 and not m.geom_contype[v] and m.geom_rgba[v][3] == 1
            assert np.array_equal(m.geom_pos[v], m.geom_pos[g]) and np.array_equal(m.geom_size[v], m.geom_size[g])
        # Where the spec says: the busbar centres at the derived positions, tops at the height above the surface.
        d = wc.sim.data._data
        top = wc.env.surface_top()
        geo = module_geometry(spec)[i]
        if spec.layout is None:
            for j in (0, 1):
                g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"twoterm_module{i}_busbar{j}")
                assert d.geom_xpos[g][:2] == pytest.approx(np.add(geo.terminal_centers[j], top[:2]), abs=1e-6)
                assert d.geom_xpos[g][2] + m.geom_size[g][2] == pytest.approx(top[2] + mod.height_m, abs=1e-6)
    # The suite's init states still fit: the modules added no degrees of freedom.
    lib = spec.libero
    state = ls.resolve_task(lib.suite, lib.task).init_states()[lib.reference_init_state]
    assert state.shape[0] == 1 + m.nq + m.nv


def test_frontier_bench_loads_with_its_module_in_the_model(frontier):
    wc = frontier
    obs = wc.reset(0, episode_rng(0, LAYOUT_STREAM))
    _module_in_model(wc)
    assert wc.spec.payload == "bbq_sauce_1" and wc.spec.libero.suite == "libero_object"
    # The payload starts where the init state puts it, the goal is the basket.
    assert obs.payload_pos[:2] == pytest.approx(wc.spec.pick_m, abs=2e-3)  # its geometric centre
    assert obs.place_pos[:2] == pytest.approx(wc.spec.place_m, abs=1e-3)
    # The distractor the module replaces is out of the scene; the others are where the init state has them.
    e = wc.env
    assert wc.sim.data.xpos[e.obj_body_id["alphabet_soup_1"]][2] > 5.0
    assert not wc.success()


@pytest.mark.slow
@pytest.mark.parametrize("name", LIBERO)
def test_every_libero_workcell_loads_and_its_modules_stand_free(name):
    wc = Workcell(load(name))
    try:
        wc.reset(0, episode_rng(0, LAYOUT_STREAM))
        _module_in_model(wc)
        m, d = wc.sim.model._model, wc.sim.data._data
        mods = set(wc.env.module_bodies)
        for _ in range(10):
            wc.step(np.zeros(7))
        # No module stands in another object of the scene (the derivation's check, docs/workcells.md).
        touching = [i for i in range(d.ncon) if (m.geom_bodyid[d.contact[i].geom1] in mods)
                    != (m.geom_bodyid[d.contact[i].geom2] in mods)]
        assert not touching
    finally:
        wc.close()


@pytest.mark.slow
def test_the_module_is_in_the_camera_image():
    wc = Workcell(load("libero_frontier_bench"), camera=True)
    try:
        obs = wc.reset(0, episode_rng(0, LAYOUT_STREAM))
        m = wc.sim.model._model
        shown = wc.sim.render(camera_name="agentview", width=256, height=256)[::-1]
        assert np.array_equal(shown, obs.image)  # the policy's observation is this render
        ids = [g for g in range(m.ngeom) if m.geom_bodyid[g] in set(wc.env.module_bodies)]
        rgba = m.geom_rgba[ids].copy()
        m.geom_rgba[ids, 3] = 0.0
        hidden = wc.sim.render(camera_name="agentview", width=256, height=256)[::-1]
        m.geom_rgba[ids] = rgba
        changed = (np.abs(shown.astype(int) - hidden.astype(int)).sum(-1) > 30).sum()
        assert changed > 300  # the module covers part of the agentview image
    finally:
        wc.close()


def test_resets_are_deterministic_per_seed(frontier):
    wc = frontier
    wc.reset(3, episode_rng(3, LAYOUT_STREAM))
    a = [wc.step(np.array([0.3, -0.2, 0.1, 0, 0, 0, -1])).payload_pos for _ in range(3)]
    s1, bp1 = wc.get_state(), wc.sim.model._model.body_pos.copy()
    wc.reset(3, episode_rng(3, LAYOUT_STREAM))
    b = [wc.step(np.array([0.3, -0.2, 0.1, 0, 0, 0, -1])).payload_pos for _ in range(3)]
    assert np.array_equal(wc.get_state(), s1) and np.array_equal(wc.sim.model._model.body_pos, bp1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_clearance_to_a_terminal_equals_mj_geom_distance_on_the_named_geoms(frontier):
    wc = frontier
    wc.reset(0, episode_rng(0, LAYOUT_STREAM))
    m, d = wc.sim.model._model, wc.sim.data._data
    e = wc.env
    name = mujoco.mj_id2name
    # Independently of the environment's lists: the payload's colliding geoms found by body name,
    # the busbars by their geom names.
    root = e.objects_dict[wc.spec.payload].root_body
    bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, root)}
    for b in range(1, m.nbody):
        if m.body_parentid[b] in bodies:
            bodies.add(b)
    payload = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies and m.geom_contype[g]]
    assert sorted(payload) == sorted(int(g) for g in wc.geometry.payload)
    bus = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"twoterm_module0_busbar{j}") for j in (0, 1)]
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, e.objects_dict[wc.spec.payload].joints[-1])
    qa = m.jnt_qposadr[jid]
    mod = wc.spec.modules[0]
    top = e.surface_top()
    rng = np.random.default_rng(11)
    checked = 0
    below = wc.sim.data.xpos[e.payload_body][2] - (e.payload_pos()[2] - e.payload_bottom_offset())  # origin above bottom
    for _ in range(12):
        # The bottle held upright between and above the busbars, at random offsets and yaws.
        yaw = rng.uniform(-math.pi, math.pi)
        d.qpos[qa:qa + 7] = [top[0] + mod.center_m[0] + rng.uniform(-0.05, 0.05),
                             top[1] + mod.center_m[1] + rng.uniform(-0.05, 0.05),
                             top[2] + mod.height_m + below + rng.uniform(0.002, 0.05),
                             math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
        mujoco.mj_forward(m, d)
        wc.geometry.sync()
        got = wc.geometry.true_terminal_clearances()[0]
        for j in (0, 1):
            want = min(_box_distance(m, d, int(p), int(bus[j])) for p in payload)
            assert got[j] == pytest.approx(want, abs=2e-6), (name(m, mujoco.mjtObj.mjOBJ_GEOM, bus[j]), j)
            checked += 0 < want < 0.25
    assert checked >= 12  # apart and inside the measurement window, not clamped
    # Box arithmetic for the busbars' own placement: their facing surfaces are 2s apart.
    gap = np.linalg.norm(d.geom_xpos[bus[1]][:2] - d.geom_xpos[bus[0]][:2]) - 2 * m.geom_size[bus[0]][0]
    assert gap == pytest.approx(mod.separation_m, abs=1e-9)


def _box_distance(m, d, g1: int, g2: int) -> float:
    """Return the distance between two apart box geoms by box arithmetic: the closest pair of points.

    Each point is the box centre plus its rotation times its half-sizes
    scaled by a in [-1, 1]^3; the squared distance is convex in both, so a
    bound-constrained minimiser finds the global minimum (independent of
    MuJoCo's colliders, whose box-box answer can be 0.0 for apart boxes).
    """
    from scipy.optimize import minimize

    assert m.geom_type[g1] == m.geom_type[g2] == mujoco.mjtGeom.mjGEOM_BOX
    c1, c2 = d.geom_xpos[g1], d.geom_xpos[g2]
    R1, R2 = d.geom_xmat[g1].reshape(3, 3) * m.geom_size[g1], d.geom_xmat[g2].reshape(3, 3) * m.geom_size[g2]

    def f(x):
        r = c1 + R1 @ x[:3] - c2 - R2 @ x[3:]
        return r @ r, np.concatenate([2 * R1.T @ r, -2 * R2.T @ r])

    res = minimize(f, np.zeros(6), jac=True, method="L-BFGS-B", bounds=[(-1, 1)] * 6,
                   options={"ftol": 1e-20, "gtol": 1e-14, "maxiter": 1000})
    return float(np.sqrt(res.fun))


@pytest.mark.slow
def test_scripted_policy_completes_the_frontier_bench_task_on_most_of_seeds_0_to_15():
    """LIBERO's own success on seeds 0-15, the range of the first (16-episode) calibration: a majority, >= 9 of 16.

    The seeds were fixed before this assertion was written (the first
    calibration's); measured 11 of 16 on the lean backend and on LIBERO's own
    `env.step` alike, 147 of seeds 0-191 (0.766), and 9 to 15 in each of the
    twelve blocks of 16 seeds there (docs/workcells.md, "Calibration of the
    LIBERO workcells"). Seeds 0-5 alone give 3 of 6, so a six-seed window
    would not show the policy's majority. Failures are grasps of
    the tall bottle on the floor (the fingers tip it over, or the hand stops
    short of it); the scene was not changed to pass. Lean backend (agreeing
    with `env.step` on success, docs/backends.md), the workcell's own
    300-step budget; a success ends its episode early.
    """
    from twoterm_cli.rollout.episodes import run_episode
    from twoterm_cli.policies.registry import make_policy

    wc = Workcell(load("libero_frontier_bench"), backend="lean")
    try:
        pol = make_policy("scripted")
        wins = [bool(run_episode(wc, pol, seed).record.success) for seed in range(16)]
    finally:
        wc.close()
    assert sum(wins) >= 9, wins


def _write(tmp_path, libero: str) -> str:
    p = tmp_path / "mine.toml"
    p.write_text(textwrap.dedent('''
        name = "mine"
        description = "d"
        max_steps = 50

        [libero]
        ''') + libero + textwrap.dedent('''

        [[module]]
        center_mm = [40, 80]
        separation_mm = 50
        busbar_mm = [8, 24, 6]
        height_mm = 196
        '''))
    return str(p)


@pytest.mark.parametrize("libero,field,says", [
    ('suite = "libero_objekt"\ntask = 0', "libero.suite", "did you mean 'libero_object'"),
    ('suite = "libero_object"\ntask = 10', "libero.task", "tasks 0..9"),
    ('suite = "libero_object"\ntask = "pick_up_the_bbq_sauce"', "libero.task", "unknown task"),
    ('suite = "libero_object"\ntask = 3\ninit_state = 50', "libero.init_state", "init states 0..49"),
    ('suite = "libero_object"\ntask = 3\ninit_state = "0"', "libero.init_state", "integer"),
    ('suite = "libero_object"\ntask = 3\nreplaces = ["basket_1"]', "libero.replaces", "task's own object"),
])
def test_bad_suite_task_or_init_state_is_one_line_naming_file_and_field(tmp_path, libero, field, says):
    path = _write(tmp_path, libero)
    with pytest.raises(WorkcellError) as e:
        load(path)
    assert f"field '{field}'" in str(e.value) and says in str(e.value) and path in str(e.value)
    code, out = _cli("workcells", "show", path)
    assert code == 2
    lines = [ln for ln in out.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and f"field '{field}'" in lines[0] and "mine.toml" in lines[0]


def test_a_task_and_payload_table_are_refused_with_libero(tmp_path):
    p = _write(tmp_path, 'suite = "libero_object"\ntask = 3')
    text = open(p).read().replace('max_steps = 50', 'max_steps = 50\npayload = "carton"')
    open(p, "w").write(text)
    with pytest.raises(WorkcellError, match="field 'payload': not allowed with \\[libero\\]"):
        load(p)


def test_task_by_name_or_index_is_one_workcell(tmp_path):
    a = load(_write(tmp_path, 'suite = "libero_object"\ntask = 3'))
    b = load(_write(tmp_path, 'suite = "libero_object"\ntask = "pick_up_the_bbq_sauce_and_place_it_in_the_basket"'))
    assert a.to_data() == b.to_data() and a.digest == b.digest
    assert a.instruction == "pick up the bbq sauce and place it in the basket"  # LIBERO's task language


def test_a_libero_arm_names_its_scene_source_and_versions_and_differs_from_a_home_built_one():
    lib, home = load("libero_frontier_bench"), load("frontier_bench")
    a = ArmConfig(workcell=lib.name, policy="scripted", workcell_spec=lib.to_data(), max_steps=lib.max_steps)
    b = ArmConfig(workcell=home.name, policy="scripted", workcell_spec=home.to_data(), max_steps=home.max_steps)
    assert a.config_hash != b.config_hash
    src = a.identity()["workcell_spec"]["libero"]
    assert src["source"] == "libero" and src["suite"] == "libero_object" and src["task_index"] == 3
    assert set(src["versions"]) == set(ls.PACKAGES) and "missing" not in src["versions"].values()
    assert "libero" not in b.identity()["workcell_spec"]  # home-built content (and hashes) unchanged
    # Another LIBERO build is another arm, and its stored spec is refused here rather than rerun.
    other = {**lib.to_data(), "libero": {**lib.to_data()["libero"],
                                         "versions": {**lib.to_data()["libero"]["versions"], "robosuite": "1.4.0"}}}
    c = ArmConfig(workcell=lib.name, policy="scripted", workcell_spec=other, max_steps=lib.max_steps)
    assert c.config_hash != a.config_hash
    stored = WorkcellSpec.from_data(other)
    assert stored.digest != lib.digest
    with pytest.raises(WorkcellError, match="another LIBERO build: robosuite 1.4.0 \\(installed 1.5.2\\)"):
        Workcell(stored)


def test_stored_spec_round_trips():
    lib = load("libero_multi_module")
    back = WorkcellSpec.from_data(lib.to_data())
    assert back.to_data() == lib.to_data() and back.digest == lib.digest and back.libero == lib.libero


def test_init_state_reader_matches_what_libero_loads():
    torch = pytest.importorskip("torch")
    t = ls.resolve_task("libero_spatial", 1)
    want = torch.load(t.init_file, weights_only=False)
    assert np.array_equal(np.asarray(want, dtype=float), t.init_states())


def test_builtin_libero_workcells_are_their_derivation():
    """Every built-in LIBERO workcell file is what benchmarks/libero_workcells.py derives from its scene."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location("libero_workcells", root / "benchmarks" / "libero_workcells.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    derived = mod.workcells()
    assert sorted(derived) == sorted(LIBERO)
    for name, text in derived.items():
        assert (root / "workcells" / f"{name}.toml").read_text() == text, name
