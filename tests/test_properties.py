"""Property tests of the filter core's invariants (hypothesis), on random clearances and box worlds."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from twoterm_cli.filter import BarrierProjection, Composite, Conjunctive, RuntimeFilter, SampledSearch, TwoSite
from twoterm_cli.filter.registry import FALLBACKS

from conftest import pair_world

clearance = st.floats(-0.05, 0.3, allow_nan=False, width=64)
margins = st.floats(0.0, 0.1, allow_nan=False)


def _batch(h=3, m=2):
    return arrays(np.float64, st.tuples(st.integers(1, 6), st.just(h), st.just(m), st.just(2)), elements=clearance)


@settings(max_examples=300, deadline=None)
@given(d=_batch(), rho=margins)
def test_composite_endpoints_are_conjunctive_and_two_site(d, rho):
    # The paper checked both endpoints on 20,000 random states; disabling the floor is
    # the conjunctive predicate and a floor equal to the margin is the two-site keep-out.
    np.testing.assert_array_equal(Composite(rho).slacks(d), Conjunctive(rho).slacks(d))
    np.testing.assert_array_equal(Composite(rho, rho).slacks(d), TwoSite(rho).slacks(d))


@settings(max_examples=300, deadline=None)
@given(d=_batch(), rho=margins, phi=margins, extra=st.floats(0.0, 0.05))
def test_restrictiveness_orders(d, rho, phi, extra):
    phi = min(phi, rho)
    conj, two, comp = Conjunctive(rho).slacks(d), TwoSite(rho).slacks(d), Composite(rho, phi).slacks(d)
    assert (two <= conj).all()  # two-site rejects whatever conjunctive rejects
    assert (comp <= conj).all() and (comp >= two).all()  # the composite lies between its endpoints
    assert (Conjunctive(rho + extra).slacks(d) <= conj).all()  # a larger margin is never less restrictive


@settings(max_examples=300, deadline=None)
@given(d=_batch(), rho=margins)
def test_unsafe_set_matches_the_definition(d, rho):
    # h <= 0 exactly when some forecast step has both terminals of some pair within rho.
    unsafe = ((d <= rho).all(axis=3)).any(axis=(1, 2))
    assert ((Conjunctive(rho).slacks(d) <= 0) == unsafe).all()


_state = st.tuples(st.floats(-0.06, 0.06), st.floats(-0.03, 0.03), st.floats(0.045, 0.09))
_dir = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))


@settings(max_examples=120, deadline=None)
@given(p=_state, u=_dir, rot=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       # Every registered fallback at its defaults (a new one cannot skip this property), and variants.
       fb=st.sampled_from([e.make() for e in FALLBACKS.values()] + [SampledSearch(True), BarrierProjection(0.9)]),
       pred=st.sampled_from([Conjunctive(0.02), TwoSite(0.01), Composite(0.02, 0.005)]))
def test_a_fallback_that_moves_executes_an_admissible_translation(p, u, rot, fb, pred):
    world = pair_world(p)
    f = RuntimeFilter(pred, fb, gain=0.0125)
    a = np.array([*u, *rot, 1.0])
    out, dec = f.step(a, world)
    np.testing.assert_array_equal(out[3:], a[3:])  # rotation and gripper pass through
    if not dec.rejected:
        np.testing.assert_array_equal(out, a)
        return
    executed_slack = f.oracle(world)(out[None, :3])[0]
    if not np.allclose(out[:3], 0.0):
        assert executed_slack > 0, (fb, dec)
    assert dec.record.slack_after == executed_slack or np.allclose(out[:3], 0.0)
    if dec.record.no_direction:
        assert dec.record.held
