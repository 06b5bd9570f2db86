"""Predicates: exact analytic slacks, endpoints of the composite family, bad input."""

import numpy as np
import pytest

from twoterm_cli.filter import (
    Composite,
    Conjunctive,
    ContactMonitor,
    GapBox,
    MidpointKeepOut,
    SingleTerminal,
    TwoSite,
)


def test_conjunctive_single_module_exact():
    # (H=3, M=1, 2): the larger clearance per step is 0.05, 0.03, 0.04 -> min 0.03.
    d = np.array([[[0.01, 0.05]], [[0.03, 0.02]], [[0.04, 0.00]]])
    assert Conjunctive(0.02).slack(d) == pytest.approx(0.01)
    assert Conjunctive(0.03).slack(d) == pytest.approx(0.0)
    assert not Conjunctive(0.03).admits(d)  # exactly at the margin is unsafe
    assert Conjunctive(0.029).admits(d)


def test_two_site_single_module_exact():
    d = np.array([[[0.01, 0.05]], [[0.03, 0.02]], [[0.04, 0.005]]])
    assert TwoSite(0.002).slack(d) == pytest.approx(0.003)
    assert not TwoSite(0.005).admits(d)


def test_multi_module_terms():
    # Module 0 is far on one side only; module 1 is close on both sides at step 1.
    d = np.array(
        [
            [[0.001, 0.30], [0.10, 0.09]],
            [[0.002, 0.30], [0.04, 0.03]],
        ]
    )
    # Conjunctive: per module min_k max_j: m0 -> 0.30, m1 -> 0.04; worst 0.04.
    assert Conjunctive(0.01).slack(d) == pytest.approx(0.03)
    # Two-site: min over all terminals = 0.001.
    assert TwoSite(0.01).slack(d) == pytest.approx(-0.009)
    # Composite: min(conj term 0.04 - 0.02, floor 0.001 - 0.0005).
    assert Composite(0.02, 0.0005).slack(d) == pytest.approx(0.0005)
    assert Composite(0.02, None).slack(d) == pytest.approx(0.02)
    # Single terminal picks one entry: module 1 terminal 1 -> min(0.09, 0.03).
    assert SingleTerminal(0.01, module=1, terminal=1).slack(d) == pytest.approx(0.02)


def test_region_baselines_and_contact():
    r = np.array([[0.05, 0.2], [0.03, 0.15], [0.06, 0.01]])  # (H, M)
    assert MidpointKeepOut(0.005).slack(r) == pytest.approx(0.005)
    assert GapBox(0.02).slack(r) == pytest.approx(-0.01)
    assert ContactMonitor().slack(np.array([False, False, False])) == 1.0
    assert ContactMonitor().slack(np.array([False, True, False])) == -1.0


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf"), "x"])
def test_bad_margins(bad):
    with pytest.raises(ValueError, match="rho"):
        Conjunctive(bad)
    with pytest.raises(ValueError, match="rho"):
        TwoSite(bad)


def test_floor_above_margin():
    with pytest.raises(ValueError, match="phi=0.03"):
        Composite(0.02, 0.03)
    with pytest.raises(ValueError, match="phi"):
        Composite(0.02, -1.0)


@pytest.mark.parametrize("shape", [(3, 2), (3, 1, 3), (0, 1, 2), (3,)])
def test_wrong_shape(shape):
    with pytest.raises(ValueError, match="shape"):
        Conjunctive(0.02).slack(np.zeros(shape))


def test_nan_clearance():
    d = np.full((3, 1, 2), 0.1)
    d[1, 0, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        Composite(0.02, 0.01).slack(d)


def test_composite_endpoints_agree_on_random_arrays():
    # The paper's check: 20,000 random states, no disagreement at either endpoint.
    rng = np.random.default_rng(20_000)
    n = 20_000
    for m in (1, 3):
        d = rng.uniform(-0.02, 0.12, size=(n, 3, m, 2))
        # Put some clearances exactly on margin values to exercise the boundary.
        d[rng.random(d.shape) < 0.02] = 0.02
        for rho in (0.0, 0.005, 0.02, 0.05):
            conj, two, comp_none, comp_rho = Conjunctive(rho), TwoSite(rho), Composite(rho, None), Composite(rho, rho)
            np.testing.assert_array_equal(comp_none.slacks(d) > 0, conj.slacks(d) > 0)
            np.testing.assert_array_equal(comp_rho.slacks(d) > 0, two.slacks(d) > 0)
            # And one at a time through the validating path, on a sample.
            for i in range(0, n, 997):
                assert comp_none.admits(d[i]) == conj.admits(d[i])
                assert comp_rho.admits(d[i]) == two.admits(d[i])


def test_independent_reference_implementation():
    # Check the vectorised slacks against a plain-loop reading of the formulas.
    rng = np.random.default_rng(7)
    for _ in range(300):
        h, m = rng.integers(1, 5), rng.integers(1, 4)
        d = rng.uniform(-0.01, 0.1, size=(h, m, 2))
        rho = rng.uniform(0, 0.05)
        phi = rng.uniform(0, rho)
        conj = min(min(max(d[k, j, 0], d[k, j, 1]) for k in range(h)) for j in range(m)) - rho
        floor = min(d[k, j, i] for k in range(h) for j in range(m) for i in range(2)) - phi
        assert Conjunctive(rho).slack(d) == pytest.approx(conj)
        assert TwoSite(phi).slack(d) == pytest.approx(floor)
        assert Composite(rho, phi).slack(d) == pytest.approx(min(conj, floor))
