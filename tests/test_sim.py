"""Real physics: workcells build, geometry matches analytic boxes, forecasts match motion,
a scripted episode grasps and lifts, the filter rejects near the terminals, determinism."""

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.rollout.episodes import episode_rng, run_episode
from twoterm_cli.filter import Conjunctive, RuntimeFilter, box_distance, retreat
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.running.build import make_filter
from twoterm_cli.control import FORECAST_GAIN_M
from twoterm_cli.workcells.calibration import measure_forecast_gain
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import builtin_names, load


@pytest.fixture(scope="module")
def frontier():
    wc = Workcell(load("frontier_bench"))
    yield wc
    wc.close()


def _place_payload(wc, pos, quat=(1, 0, 0, 0)):
    env = wc.env
    env.sim.data.set_joint_qpos(env.payload_obj.joints[0], np.array([*pos, *quat]))
    mujoco.mj_forward(wc.sim.model._model, wc.sim.data._data)
    wc.geometry.sync()


def test_every_workcell_builds_and_resets():
    for name in builtin_names():
        wc = Workcell(load(name))
        obs = wc.reset(0, episode_rng(0, 1))
        d = wc.geometry.true_terminal_clearances()
        assert d.shape == (len(wc.spec.modules), 2) and np.isfinite(d).all()
        assert np.isfinite(obs.payload_pos).all()
        wc.close()


def test_clearance_equals_analytic_box_distance(frontier):
    wc = frontier
    wc.reset(0, episode_rng(0, 1))
    m, d = wc.sim.model._model, wc.sim.data._data
    g = wc.geometry
    pay = g.payload[0]
    half = m.geom_size[pay].copy()
    terms = [(d.geom_xpos[t].copy(), m.geom_size[t].copy()) for t in g.terminals[0]]
    mid = 0.5 * (terms[0][0] + terms[1][0])
    rng = np.random.default_rng(5)
    for _ in range(25):
        # Axis-aligned carton above and around the pair (the module's yaw is 0).
        p = mid + [rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), half[2] + rng.uniform(0.001, 0.06)]
        _place_payload(wc, p)
        sim = g.true_terminal_clearances()[0]
        ref = [box_distance(p[None], half, tc, th)[0] for tc, th in terms]
        np.testing.assert_allclose(sim, ref, atol=2e-4)
        # The forecast path (scratch data) agrees with the live path at offset zero.
        np.testing.assert_allclose(g.terminal_clearances(np.zeros((1, 3)))[0, 0], sim, atol=1e-9)
        # The midpoint is a point: its sphere's radius is added back.
        np.testing.assert_allclose(g.clearances("midpoints", np.zeros((1, 3)))[0, 0],
                                   box_distance(p[None], half, mid, np.zeros(3))[0], atol=2e-4)


@pytest.mark.parametrize("name", ["frontier_bench", "multi_module", "carried_cereal"])
def test_compiled_queries_equal_the_python_loops_bit_for_bit(name):
    # The compiled loops call the same mj_geomDistance on the same scratch data
    # in the same order; every answer must be the same double, along a real
    # trajectory, for every query kind, touching and apart, one payload geom or several.
    from twoterm_cli.providers import geometry

    if geometry._query_c is None:
        pytest.skip("MuJoCo's shared library is not next to the bindings on this platform")
    wc = Workcell(load(name))
    try:
        obs = wc.reset(3, episode_rng(3, 1))
        policy = make_policy(wc.spec.policy)
        policy.reset(3, wc.spec.instruction)
        g, rng = wc.geometry, np.random.default_rng(11)
        assert g.compiled
        kinds, touching = ["terminals", "contact", *g.regions], 0
        for _ in range(40):
            obs = wc.step(np.asarray(policy.act(obs), dtype=float))
            offsets = rng.normal(scale=0.04, size=(8, 3))
            # and one onto a terminal: a penetrating pose, the distance's contact branch.
            offsets[0] = wc.sim.data._data.geom_xpos[g.terminals[0, 0]] - g._base_xpos[0]
            for kind in kinds:
                g.compiled = False
                ref = g.clearances(kind, offsets)
                g.compiled = True
                got = g.clearances(kind, offsets)
                assert got.dtype == ref.dtype and np.array_equal(got, ref), kind
                touching += int(np.sum(ref <= 0.0)) if kind != "contact" else int(ref.sum())
            g.compiled = False
            ref = g.true_terminal_clearances()
            g.compiled = True
            assert np.array_equal(g.true_terminal_clearances(), ref)
        assert touching > 0  # the contact branch of the distance was exercised too
    finally:
        wc.close()


def test_forecast_equals_moving_the_payload(frontier):
    wc = frontier
    wc.reset(1, episode_rng(1, 1))
    g = wc.geometry
    mid = 0.5 * (wc.sim.data.geom_xpos[g.terminals[0, 0]] + wc.sim.data.geom_xpos[g.terminals[0, 1]])
    start = mid + [0.01, -0.05, 0.07]
    yaw = 0.3  # a rotated carton: orientation must be held fixed by the forecast
    quat = (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))
    _place_payload(wc, start, quat)
    offsets = np.array([[0, 0.01, -0.01], [0, 0.03, -0.02], [0.01, 0.05, -0.03], [-0.02, 0.04, -0.015]])
    before = wc.sim.data.qpos.copy()
    predicted = g.terminal_clearances(offsets)
    np.testing.assert_array_equal(wc.sim.data.qpos, before)  # the live state is never disturbed
    for o, pred in zip(offsets, predicted):
        _place_payload(wc, start + o, quat)
        np.testing.assert_allclose(pred, g.true_terminal_clearances(), atol=1e-7)
    # Regions and contact answer too.
    _place_payload(wc, start, quat)
    assert g.clearances("midpoints", offsets).shape == (4, 1)
    assert g.clearances("gaps", offsets).shape == (4, 1)
    deep = np.array([[0.0, 0.05, -0.07]])  # into the busbars
    assert g.clearances("contact", deep)[0] and not g.clearances("contact", np.zeros((1, 3)))[0]
    with pytest.raises(ValueError, match="no region 'capsules'"):
        g.clearances("capsules", offsets)


def test_forecast_gain_matches_controller(frontier):
    # The per-axis, per-sign table the filter's forecast uses is what the controller does.
    table = measure_forecast_gain(frontier, make_policy("scripted"), seed=5, magnitudes=(1.0, 0.6))
    np.testing.assert_allclose(table, FORECAST_GAIN_M, rtol=0.03)
    # Travel differs by direction by more than the tolerance: one number would not do.
    assert FORECAST_GAIN_M.max() / FORECAST_GAIN_M.min() > 1.1


def test_scripted_episode_grasps_and_lifts(frontier):
    wc = frontier
    pol = make_policy("scripted")
    obs = wc.reset(3, episode_rng(3, 1))
    pol.reset(3, "")
    z0 = obs.payload_pos[2]
    lifted = False
    for _ in range(150):
        obs = wc.step(pol.act(obs))
        if wc.env.grasped() and obs.payload_pos[2] > z0 + 0.05:
            lifted = True
            break
    assert lifted, f"payload not lifted; policy phase {pol.phase}"


def test_filter_rejects_near_terminals(frontier):
    # Drive the carton straight at the pair and let the filter stand in the way.
    wc = frontier
    wc.reset(4, episode_rng(4, 1))
    g = wc.geometry
    mid = 0.5 * (wc.sim.data.geom_xpos[g.terminals[0, 0]] + wc.sim.data.geom_xpos[g.terminals[0, 1]])
    _place_payload(wc, mid + [0, 0, 0.05 + 0.035])
    f = RuntimeFilter(Conjunctive(0.02), retreat(), gain=FORECAST_GAIN_M)
    _, dec = f.step(np.array([0, 0, -1.0, 0, 0, 0, 1.0]), g)
    assert dec.rejected and dec.record is not None and not dec.record.held
    _, dec = f.step(np.array([0, 0, 1.0, 0, 0, 0, 1.0]), g)
    assert not dec.rejected


def test_filtered_episode_intervenes_and_keeps_clear(frontier):
    # A seeded episode whose unfiltered transport passes within 20 mm of both busbars.
    wc, pol = frontier, make_policy("scripted")
    seed = next(s for s in range(40) if _unfiltered_tight(wc, pol, s) <= 0.012)
    filt = make_filter(ArmConfig("frontier_bench", "scripted", "conjunctive", 0.02, None, "retreat"))
    rec = run_episode(wc, pol, seed, filt).record
    assert rec.interventions > 0
    assert rec.tightest_clearance_m > 0.012


_TIGHT = {}


def _unfiltered_tight(wc, pol, seed):
    if seed not in _TIGHT:
        _TIGHT[seed] = run_episode(wc, pol, seed, max_steps=140).record.tightest_clearance_m
    return _TIGHT[seed]


_DIGEST = """
import hashlib, sys
from twoterm_cli.arms import ArmConfig
from twoterm_cli.rollout.episodes import run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.running.build import make_filter
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load
arm = ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, "retreat", noise_kind="terminal", noise_sigma_m=0.005)
rec = run_episode(Workcell(load("frontier_bench")), make_policy("scripted"), 11, make_filter(arm),
                  __import__("twoterm_cli.running.build", fromlist=["x"]).make_noise(arm), max_steps=90).record
h = hashlib.sha256()
for a in (rec.payload_pos, rec.true_clearance, rec.seen_clearance, rec.rejected, rec.slack, rec.contact, rec.cmd, rec.exec):
    h.update(a.tobytes())
h.update(repr(list(rec.fallback)).encode())
print(h.hexdigest())
"""


def test_determinism_across_processes(tmp_path):
    outs = [subprocess.run([sys.executable, "-c", _DIGEST], capture_output=True, text=True, check=True, env=dict(os.environ), cwd=tmp_path)
            .stdout.strip().splitlines()[-1] for _ in range(2)]
    assert outs[0] == outs[1] and len(outs[0]) == 64


@pytest.mark.parametrize("payload", ["milk", "bread", "cereal", "can", "bowl"])
def test_other_payloads_build_and_measure(tmp_path, payload):
    from twoterm_cli._resources import workcells_dir

    text = (workcells_dir() / "frontier_bench.toml").read_text()
    p = tmp_path / f"{payload}.toml"
    p.write_text(text.replace('payload = "carton"', f'payload = "{payload}"'))
    wc = Workcell(load(str(p)))
    obs = wc.reset(0, episode_rng(0, 1))
    d = wc.geometry.true_terminal_clearances()
    assert np.isfinite(d).all() and (d > 0.05).all()  # resting at the pick, far from the pair
    for _ in range(5):
        obs = wc.step(np.zeros(7))
    assert np.isfinite(obs.payload_pos).all() and obs.payload_pos[2] > obs.bench_z
    wc.close()


def test_simulation_error_ends_episode_with_status_error(frontier, monkeypatch):
    from twoterm_cli.workcells.env import SimulationError

    calls = {"n": 0}
    real = frontier.step

    def failing(action):
        calls["n"] += 1
        if calls["n"] == 3:
            raise SimulationError("non-finite state at step 3")
        return real(action)

    monkeypatch.setattr(frontier, "step", failing)
    rec = run_episode(frontier, make_policy("scripted"), 0, max_steps=10).record
    assert rec.status == "error" and "non-finite" in rec.error and rec.steps == 0


def test_snapshot_state_round_trip(frontier):
    # Episode state is plain data: simulator state through mj_getState, policy state as dicts.
    wc, pol = frontier, make_policy("scripted")
    obs = wc.reset(5, episode_rng(5, 1))
    pol.reset(5, "")
    for _ in range(30):
        obs = wc.step(pol.act(obs))
    sim_state, pol_state = wc.get_state(), pol.get_state()
    a1 = [pol.act(obs) for _ in range(3)]
    pol.set_state(pol_state)
    a2 = [pol.act(obs) for _ in range(3)]
    np.testing.assert_array_equal(np.array(a1), np.array(a2))
    assert sim_state.ndim == 1 and sim_state.size > 10


@pytest.mark.parametrize("name,gap,spans", [("fixed_bench_72", 0.072, False), ("fixed_bench_50", 0.050, True),
                                             ("fixed_bench_38", 0.038, True)])
def test_pair_separation_is_the_gap_the_payload_must_span(name, gap, spans):
    # The paper: for the 72 mm pair s = 36 mm, 1.9 mm beyond the carton's widest half-extent
    # (34.1 mm across its diagonal), so the carton cannot touch both terminals of that pair.
    wc = Workcell(load(name))
    try:
        wc.reset(0, episode_rng(0, 1))
        m, d = wc.sim.model._model, wc.sim.data._data
        t0, t1 = (int(t) for t in wc.geometry.terminals[0])
        assert mujoco.mj_geomDistance(m, d, t0, t1, 0.5, None) == pytest.approx(gap, abs=5e-4)
        w_min, w_max = wc.payload_half_extents()
        assert (w_min, w_max) == (pytest.approx(0.0180, abs=2e-4), pytest.approx(0.0341, abs=2e-4))
        # The carton at its widest yaw (diagonal along the terminal axis, which is the
        # module's yaw: the fixed benches turn it along the route), centred between the
        # busbars at their height.
        mid = 0.5 * (d.geom_xpos[t0] + d.geom_xpos[t1])
        yaw = np.radians(wc.spec.modules[0].yaw_deg) + np.arctan2(0.0180, 0.02896)
        _place_payload(wc, mid, (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)))
        clear = wc.geometry.true_terminal_clearances()[0]
        if spans:
            assert (clear <= 0).all()  # it touches (or penetrates) both at once
        else:
            np.testing.assert_allclose(clear, 0.0019, atol=3e-4)  # clear of both by about 1.9 mm
    finally:
        wc.close()
