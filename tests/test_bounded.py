"""Every answer in bounded time (issue 28, item 1): `twoterm power` for any valid input, and the loops a user sizes."""

import time

import pytest
from hypothesis import given, settings, strategies as st
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.results.stats import (EXACT_SCAN_MAX, SAMPLE_SIZE_CAP, matched_episodes_needed, mcnemar_power, normal_sample_size,
                               sample_size)

#: The issue's cases (each printed nothing in 15 s, or took 7.7 s, before).
ISSUE = [(0.5, 0.001), (0.3, 1e-9), (1e-300, 1e-300), (0.3, 0.01)]


@pytest.mark.parametrize("p,d", ISSUE)
def test_power_answers_the_issue_cases_at_once(p, d):
    runner = CliRunner()
    runner.invoke(app, ["power", "--p-discordant", "0.3", "--difference", "0.15"])  # imports done before the clock starts
    t0 = time.perf_counter()
    r = runner.invoke(app, ["power", "--p-discordant", str(p), "--difference", str(d)])
    took = time.perf_counter() - t0
    assert r.exit_code == 0, (r.output, r.exception)
    assert took < 1.0, took
    assert "matched episodes" in r.output
    if normal_sample_size(p, d) > SAMPLE_SIZE_CAP:
        assert r.output.startswith("more than 10^12 matched episodes")
    else:
        assert r.output.startswith("about ") and "normal approximation" in r.output


def test_power_keeps_the_exact_first_n_where_it_is_cheap():
    r = CliRunner().invoke(app, ["power", "--p-discordant", "0.3", "--difference", "0.15"])
    assert r.exit_code == 0 and r.output.startswith(f"{matched_episodes_needed(0.3, 0.15)} matched episodes")
    assert "exact test" in r.output
    s = sample_size(0.02, 0.01)
    assert s.exact and mcnemar_power(s.n, 0.02, 0.01) >= 0.8 > mcnemar_power(s.n - 1, 0.02, 0.01)


def test_the_walk_finds_the_same_first_n_as_the_direct_sum():
    # The first n by direct summation at every n (slow, so small cases), against the carried distribution's walk.
    for p, d, power in [(0.3, 0.15, 0.8), (0.5, 0.3, 0.9), (0.2, 0.2, 0.8), (0.6, 0.1, 0.5), (1.0, 1.0, 0.8)]:
        n = next(m for m in range(1, 5000) if mcnemar_power(m, p, d) >= power)
        assert matched_episodes_needed(p, d, power) == n


def test_the_approximation_is_close_where_the_exact_test_is_not_searched():
    s = sample_size(0.3, 0.01)
    assert not s.exact and s.n > EXACT_SCAN_MAX
    # The exact test's power at the approximation's n is the target to within the sawtooth of the discrete test.
    assert abs(mcnemar_power(s.n, 0.3, 0.01) - 0.8) < 0.01


@settings(max_examples=60, deadline=None)
@given(p=st.floats(min_value=1e-300, max_value=1.0),
       frac=st.floats(min_value=1e-300, max_value=1.0),
       power=st.floats(min_value=0.01, max_value=0.999999),
       alpha=st.floats(min_value=1e-12, max_value=0.5))
def test_sample_size_is_bounded_for_any_valid_input(p, frac, power, alpha):
    d = p * frac
    if d <= 0:
        return
    t0 = time.perf_counter()
    s = sample_size(p, d, power, alpha)
    assert time.perf_counter() - t0 < 1.0
    assert s.n is None or s.n >= 1
    if s.exact:
        assert s.n <= 3 * EXACT_SCAN_MAX + 200 and mcnemar_power(s.n, p, d, alpha) >= power - 1e-9
