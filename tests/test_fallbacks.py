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


@pytest.mark.parametrize("to_boundary", [False, True])
@pytest.mark.parametrize("predicate", PREDICATES, ids=lambda p: p.name)
def test_sampled_search_takes_first_admissible(predicate, to_boundary, rng):
    fb = SampledSearch(to_boundary=to_boundary)
    n = 0
    for world, u, o, s in _rejected_cases(rng, predicate):
        cands = fb.candidates(u[:3], o, s)
        cs = o(cands)
        out, rec = fb(u, o, s)
        ok = np.flatnonzero(cs > 0)
        if ok.size:
            n += 1
            np.testing.assert_allclose(out[:3], cands[ok[0]])
        else:
            assert rec.held
    assert n > 20


def test_search_to_boundary_goes_further_along_u():
    # Straight down onto the pair from above: the boundary variant keeps more of u.
    world = pair_world((0.0, 0.0, 0.07))
    o = RuntimeFilter(Conjunctive(0.02), hold()).oracle(world)
    u = np.array([0.0, 0.0, -1.0, 0, 0, 0, 1.0])
    s = o(u[None, :3])[0]
    half, _ = SampledSearch(False)(u, o, s)
    edge, _ = SampledSearch(True)(u, o, s)
    assert 0 > edge[2] and edge[2] < half[2] < 0  # both move down; the boundary one moves more


@pytest.mark.parametrize("alpha", [0.5, 0.9, 1.0])
@pytest.mark.parametrize("predicate", PREDICATES, ids=lambda p: p.name)
def test_barrier_projection_meets_required_slack_and_stays_close(predicate, alpha, rng):
    fb, ret = BarrierProjection(alpha=alpha), Retreat()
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
        r_out, r_rec = ret(u, o, s)
        # Retreat's action is a point of the projection problem only if it meets its slack.
        if not r_rec.held and r_rec.slack_after >= (1 - alpha) * h0:
            assert np.linalg.norm(out[:3] - u[:3]) <= np.linalg.norm(r_out[:3] - u[:3]) + 1e-9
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
