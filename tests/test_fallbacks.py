"""Fallbacks and the runtime filter on analytic box geometry."""

import numpy as np
import pytest

from twoterm_cli.filter import (
    BarrierProjection,
    Composite,
    Conjunctive,
    Retreat,
    RuntimeFilter,
    SampledSearch,
    TwoSite,
    barrier_projection,
    hold,
    retreat,
    sampled_search,
)

from conftest import pair_world

PREDICATES = [Conjunctive(0.02), TwoSite(0.01), Composite(0.02, 0.005)]


def _states(rng, n):
    # Payload centres above and around the pair, commands pointing at the pair.
    for _ in range(n):
        p = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.03, 0.03), rng.uniform(0.045, 0.09)])
        u = np.concatenate([-p / np.linalg.norm(p) * rng.uniform(0.3, 1.0), rng.uniform(-0.2, 0.2, 3), [1.0]])
        yield pair_world(p), u


def _rejected_cases(rng, predicate, n=400):
    f = RuntimeFilter(predicate, hold())
    for world, u in _states(rng, n):
        o = f.oracle(world)
        s = o(u[None, :3])[0]
        if s <= 0:
            yield world, u, o, s


def test_hold_removes_translation_only(rng):
    f = RuntimeFilter(Conjunctive(0.02), hold())
    world = pair_world((0.0, 0.0, 0.05))
    a = np.array([0.0, 0.0, -1.0, 0.1, -0.2, 0.3, -1.0])
    out, dec = f.step(a, world)
    assert dec.rejected and dec.fallback == "hold" and dec.record.held
    np.testing.assert_array_equal(out[:3], 0.0)
    np.testing.assert_array_equal(out[3:], a[3:])


def test_admitted_command_passes_unchanged():
    f = RuntimeFilter(Conjunctive(0.02), retreat())
    world = pair_world((0.0, 0.0, 0.3))
    a = np.array([0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])
    out, dec = f.step(a, world)
    assert not dec.rejected and dec.fallback is None
    np.testing.assert_array_equal(out, a)
    assert dec.queries == 3 * 1 * 2  # H x modules x terminals: six distance queries per step


@pytest.mark.parametrize("predicate", PREDICATES, ids=lambda p: p.name)
def test_retreat_maximises_slack_among_admissible(predicate, rng):
    fb = Retreat()
    n = 0
    for world, u, o, s in _rejected_cases(rng, predicate):
        cands = fb.candidates(u[:3], o)
        cs = o(cands)
        out, rec = fb(u, o, s)
        if (cs > 0).any():
            n += 1
            assert not rec.held
            got = o(out[None, :3])[0]
            assert got > 0 and got == pytest.approx(cs[cs > 0].max())
            assert rec.slack_after == pytest.approx(got)
        else:
            assert rec.held
            np.testing.assert_array_equal(out[:3], 0.0)
        np.testing.assert_array_equal(out[3:], u[3:])
    assert n > 20


class FnOracle:
    """An oracle over an analytic slack function of the translation (clipped to [-1, 1] first)."""

    def __init__(self, f):
        self.f = f
        self.queries = 0

    def clip(self, translations):
        return np.clip(translations, -1.0, 1.0)

    def __call__(self, translations):
        u = self.clip(np.asarray(translations, dtype=float))
        self.queries += len(u)
        return np.array([self.f(x) for x in u])

    def current(self):
        return float(self.f(np.zeros(3)))


@pytest.mark.parametrize("to_boundary", [False, True])
@pytest.mark.parametrize("predicate", PREDICATES, ids=lambda p: p.name)
def test_sampled_search_sorts_by_deviation_and_takes_first_admissible(predicate, to_boundary, rng):
    fb = SampledSearch(to_boundary=to_boundary)
    n = 0
    for world, u, o, s in _rejected_cases(rng, predicate):
        cands = fb.candidates(u[:3], o, s)
        dev = np.linalg.norm(cands - u[:3], axis=1)
        assert (np.diff(dev) >= -1e-12).all()  # ordered by deviation from the command
        cs = o(cands)
        out, rec = fb(u, o, s)
        ok = np.flatnonzero(cs > 0)
        if ok.size:
            n += 1
            np.testing.assert_allclose(out[:3], cands[ok[0]])
            # Nothing admissible deviates less than the executed candidate.
            assert not (cs[dev < dev[ok[0]] - 1e-12] > 0).any()
        else:
            assert rec.held
    assert n > 20


def test_sampled_search_prefers_a_small_blend_to_a_near_zero_step():
    # Slack falls along +x (the command) and rises along +y (the escape): right at the
    # boundary every scaled command is tiny, while a blend keeps most of u.
    o = FnOracle(lambda x: 0.001 - 0.02 * x[0] + 0.02 * x[1])
    u = np.array([1.0, 0.0, 0.0, 0, 0, 0, 1.0])
    s = o(u[None, :3])[0]
    assert s < 0
    fb = SampledSearch()
    cands = fb.candidates(u[:3], o, s)
    out, rec = fb(u, o, s)
    ok = cands[o(cands) > 0]
    assert np.linalg.norm(out[:3] - u[:3]) == pytest.approx(np.linalg.norm(ok - u[:3], axis=1).min())
    # A blend toward the escape, which deviates less than the near-zero scaled commands.
    assert out[1] > 0 and out[0] > 0.1 and np.linalg.norm(out[:3] - u[:3]) < 0.95
    assert not rec.held


def test_almost_zero_translation_counts_as_held():
    # Only tiny multiples of u are admissible and the escape blends are not: the executed
    # step is under 5% of |u|, which the filter records as held whatever the fallback.
    def h(x):
        return 0.0005 - 0.02 * abs(x[0]) - 0.05 * abs(x[1]) - 0.05 * abs(x[2])

    world_free = FnOracle(h)
    u = np.array([1.0, 0.0, 0.0, 0, 0, 0, 1.0])
    s = world_free(u[None, :3])[0]
    out, rec = SampledSearch()(u, world_free, s)
    assert not rec.held and 0 < np.linalg.norm(out[:3]) < 0.05  # the fallback itself says it moved

    class Geo:  # one module whose slack is h(first offset / gain)
        n_modules = 1

        def clearances(self, query, offsets):
            assert query == "terminals"
            d = np.array([h(o / 0.01 / k) + 0.02 for o, k in zip(offsets, np.tile([1.0, 2.0, 3.0], len(offsets) // 3))])
            return np.repeat(d[:, None, None], 2, axis=2)

    f = RuntimeFilter(Conjunctive(0.02), SampledSearch(), horizon=3, gain=0.01)
    executed, dec = f.step(u, Geo())
    assert dec.rejected and np.linalg.norm(executed[:3]) < 0.05 * np.linalg.norm(u[:3])
    assert dec.record.held


def test_search_to_boundary_goes_further_along_u():
    # Straight down onto the pair from above: the boundary variant keeps more of u.
    world = pair_world((0.0, 0.0, 0.07))
    o = RuntimeFilter(Conjunctive(0.02), hold()).oracle(world)
    u = np.array([0.0, 0.0, -1.0, 0, 0, 0, 1.0])
    s = o(u[None, :3])[0]
    half, _ = SampledSearch(False)(u, o, s)
    edge, _ = SampledSearch(True)(u, o, s)
    assert 0 > edge[2] and edge[2] < half[2] < 0  # both move down; the boundary one moves more


@pytest.mark.parametrize("alpha", [0.5, 0.9])
def test_barrier_projection_returns_the_bisected_point_on_its_projection_segment(alpha):
    # A linear slack: one linearisation is exact, so the projected point is
    # u + (r - h(u)) / |a|^2 a, and bisection moves back toward u along that segment.
    a, b = np.array([0.01, 0.02, -0.015]), 0.004
    o = FnOracle(lambda x: float(a @ x + b))
    u = np.array([-0.5, -0.6, 0.4, 0.1, 0.2, 0.3, 1.0])
    s = o(u[None, :3])[0]
    assert s < 0
    fb = BarrierProjection(alpha=alpha)
    out, rec = fb(u, o, s)
    h0, r = b, (1 - alpha) * b
    p = u[:3] + ((r + fb.target_floor - s) / (a @ a)) * a
    d = out[:3] - u[:3]
    t = (d @ (p - u[:3])) / ((p - u[:3]) @ (p - u[:3]))
    np.testing.assert_allclose(d, t * (p - u[:3]), atol=1e-12)  # on the segment u -> p
    assert 0 < t <= 1 + 1e-12
    h = o(out[None, :3])[0]
    assert h >= r and h > 0 and rec.slack_after == pytest.approx(h)
    # The closest point on the bisection grid: one grid step back toward u fails.
    back = u[:3] + (t - 1 / 16 ** fb.bisections) * (p - u[:3])
    assert o(back[None])[0] < r
    assert not rec.held and not rec.no_direction
    np.testing.assert_array_equal(out[3:], u[3:])


def test_barrier_projection_reports_no_direction_and_holds():
    u = np.array([0.3, -0.2, 0.1, 0, 0, 0, 1.0])
    # Flat: the linearisation has no gradient.
    o = FnOracle(lambda x: -0.01)
    out, rec = BarrierProjection()(u, o, -0.01)
    assert rec.held and rec.no_direction
    np.testing.assert_array_equal(out[:3], 0.0)
    # Curved so that every linearisation overshoots into the unsafe side: never admissible.
    o = FnOracle(lambda x: -0.01 - 0.05 * abs(x[0] - 0.1))
    out, rec = BarrierProjection(iterations=3)(u, o, o(u[None, :3])[0])
    assert rec.held and rec.no_direction


def test_barrier_projection_relinearises():
    # Two faces: linearised at u only the first is active, and the point projected
    # onto it violates the second; re-linearising there finds a correction.
    def h(x):
        return min(0.02 * x[1] + 0.002, 0.004 - 0.02 * x[0])

    u = np.array([0.3, -0.5, 0.0, 0, 0, 0, 1.0])
    o = FnOracle(h)
    s = o(u[None, :3])[0]
    _, once = BarrierProjection(iterations=1)(u, o, s)
    assert once.held and once.no_direction
    out, rec = BarrierProjection(iterations=3)(u, o, s)
    assert not rec.held and not rec.no_direction
    assert o(out[None, :3])[0] >= 0.5 * h(np.zeros(3))


@pytest.mark.parametrize("alpha", [0.5, 0.9, 1.0])
@pytest.mark.parametrize("predicate", PREDICATES, ids=lambda p: p.name)
def test_barrier_projection_meets_required_slack(predicate, alpha, rng):
    fb = BarrierProjection(alpha=alpha)
    found = 0
    for world, u, o, s in _rejected_cases(rng, predicate):
        out, rec = fb(u, o, s)
        h0 = o.current()
        if rec.held:
            assert rec.no_direction
            np.testing.assert_array_equal(out[:3], 0.0)
            continue
        found += 1
        h = o(out[None, :3])[0]
        assert h >= (1 - alpha) * h0 - 1e-12 and h > 0
    assert found > 10


def test_fallback_records_and_queries():
    world = pair_world((0.0, 0.0, 0.06))
    a = np.array([0.0, 0.0, -1.0, 0, 0, 0, 1.0])
    for fb in (hold(), retreat(), sampled_search(), barrier_projection(0.5)):
        out, dec = RuntimeFilter(Composite(0.02, 0.005), fb).step(a, world)
        assert dec.rejected and dec.slack <= 0
        assert dec.record.slack_before == dec.slack
        assert dec.record.fallback == fb.name
        assert dec.queries >= 12 and dec.queries % 2 == 0


def test_filter_bad_input():
    with pytest.raises(ValueError, match="horizon"):
        RuntimeFilter(Conjunctive(0.02), hold(), horizon=0)
    with pytest.raises(ValueError, match="alpha"):
        barrier_projection(0.0)
    with pytest.raises(ValueError, match="alpha"):
        barrier_projection(1.5)
    with pytest.raises(ValueError, match="gain"):
        RuntimeFilter(Conjunctive(0.02), hold(), gain=-1)
    f = RuntimeFilter(Conjunctive(0.02), hold())
    with pytest.raises(ValueError, match="action"):
        f.step(np.array([np.nan, 0, 0, 0, 0, 0, 1.0]), pair_world((0, 0, 0.2)))
    with pytest.raises(ValueError, match="action"):
        f.step(np.array([0.0, 1.0]), pair_world((0, 0, 0.2)))


def test_multi_module_floor_catches_other_pair():
    # The payload slides toward one busbar of the second module only: conjunctive
    # admits it, the composite floor rejects it.
    world = pair_world((0.09, 0.2, 0.0), n_modules=2)
    a = np.array([-0.3, 0.0, 0.0, 0, 0, 0, 1.0])
    _, conj = RuntimeFilter(Conjunctive(0.02), hold()).step(a, world)
    _, comp = RuntimeFilter(Composite(0.02, 0.01), hold()).step(a, world)
    assert not conj.rejected and comp.rejected
    assert comp.queries == 2 * (3 * 2 * 2)  # the forecast, then hold's forecast of the zero command


def test_filters_with_one_forecast_share_it_and_get_their_own_slack():
    """The trunk computes one forecast per step for arms whose oracles have one key (tests/test_sharing.py uses it)."""
    from conftest import pair_world

    from twoterm_cli.filter import RuntimeFilter, hold
    from twoterm_cli.filter.predicates import Composite, Conjunctive, TwoSite

    world = pair_world((0.0, 0.0, 0.06))
    filters = [RuntimeFilter(p, hold()) for p in (Conjunctive(0.01), Conjunctive(0.03), TwoSite(0.02), Composite(0.02, 0.005))]
    other = RuntimeFilter(Conjunctive(0.01), hold(), horizon=5)
    oracles = [f.oracle(world) for f in filters]
    assert len({o.forecast_key for o in oracles}) == 1
    assert other.oracle(world).forecast_key != oracles[0].forecast_key
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.uniform(-1, 1, 7)
        values = oracles[0].forecast(a[None, :3])
        got = [float(o.slacks_of(values)[0]) for o in oracles]
        assert got == [f.slack(a, world) for f in filters]
        assert len(set(got)) > 1  # the margins differ, so do the slacks


def test_slow_down_keeps_the_direction_and_takes_the_first_admissible_speed(rng):
    from twoterm_cli.filter import SlowDown

    fb = SlowDown(factor=0.5)
    for predicate in PREDICATES:
        for world, u, o, s in _rejected_cases(rng, predicate, 200):
            out, rec = fb(u, o, s)
            np.testing.assert_array_equal(out[3:], u[3:])
            tries = o(0.5 ** np.arange(1, 5)[:, None] * u[None, :3])
            ok = np.flatnonzero(tries > 0)
            if ok.size:
                # The executed translation is u slowed down, the fastest admissible of the four tries.
                np.testing.assert_allclose(out[:3], 0.5 ** (ok[0] + 1) * u[:3])
                assert not rec.held and rec.slack_after == tries[ok[0]] > 0
            else:
                np.testing.assert_array_equal(out[:3], 0.0)
                assert rec.held and rec.candidates == 5


def test_slow_down_factor_is_declared_and_reaches_cli_study_and_labels(tmp_path):
    import tomllib

    from typer.testing import CliRunner

    from twoterm_cli.cli import app
    from twoterm_cli.running.experiments import Settings, fallback
    from twoterm_cli.running.experiments.study import ProtocolError, parse_protocol, plan_study
    from twoterm_cli.filter import SlowDown, registry

    with pytest.raises(ValueError, match=r"factor must be a number in \(0, 1\), got 1.0"):
        SlowDown(factor=1.0)
    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1)
    arm = fallback(s, "conjunctive", 0.02, ["slow"], None, {"factor": 0.25}).arms[1]
    assert arm.fallback == "slow_down" and arm.fallback_params == {"factor": 0.25}
    assert registry.fallback("slow_down").label_for(arm.fallback_params) == "slow down (factor 0.25)"
    text = ('[[experiment]]\nname = "x"\nkind = "fallback"\nworkcells = ["frontier_bench"]\npredicate = "conjunctive"\n'
            'margin_mm = 20\nfallbacks = ["slow_down"]\nfallback_params = { factor = 0.25 }\n')
    study = plan_study(parse_protocol(tomllib.loads(text), "t.toml"), s)
    assert [a.config_hash for a in study.arms] == [a.config_hash for a in fallback(s, "conjunctive", 0.02, ["slow"], None, {"factor": 0.25}).arms]
    with pytest.raises(ProtocolError, match="fallback_params.factor: factor must be a number in"):
        plan_study(parse_protocol(tomllib.loads(text.replace("0.25", "2")), "t.toml"), s)
    r = CliRunner().invoke(app, ["fallback", "--fallbacks", "slow", "--fallback-param", "factor=0", "-n", "1", "--db", str(tmp_path / "x.db")])
    assert r.exit_code == 2 and "--fallback-param factor: factor must be a number in (0, 1), got '0'" in r.output
