"""Counterfactual prefix sharing gives exactly the episodes of running every arm from scratch."""

import numpy as np
import pytest

from twoterm_cli.arms import ArmConfig
from twoterm_cli.episodes import run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.build import make_filter, make_noise
from twoterm_cli.sharing import ArmRun, run_shared
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load

ARMS = {
    "none": ArmConfig("frontier_bench", "scripted"),
    "hold": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.03, None, "hold"),
    "retreat": ArmConfig("frontier_bench", "scripted", "two_site", 0.02, None, "retreat"),
    "search": ArmConfig("frontier_bench", "scripted", "two_site", 0.01, None, "sampled_search"),
    "barrier": ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, "barrier_projection"),
    "composite": ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.01, "retreat"),
    "noise": ArmConfig("frontier_bench", "scripted", "two_site", 0.01, None, "retreat", noise_kind="terminal", noise_sigma_m=0.01),
    "never": ArmConfig("frontier_bench", "scripted", "conjunctive", 0.001, None, "retreat"),
}
FIELDS = ("payload_pos", "true_clearance", "seen_clearance", "rejected", "fallback", "slack", "contact", "cmd", "exec",
          "held", "no_direction")


def _same(a, b, where):
    assert a.status == b.status and a.success == b.success and a.steps == b.steps, where
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if x is None or y is None:
            assert x is None and y is None, (where, f)
            continue
        if x.dtype == object:
            assert list(x) == list(y), (where, f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{where} {f}")
    assert (a.forecast_err_median_m, a.forecast_err_p90_m) == (b.forecast_err_median_m, b.forecast_err_p90_m), where


@pytest.mark.slow
def test_shared_equals_from_scratch():
    wc = Workcell(load("frontier_bench"))
    pol = make_policy("scripted")
    branched = inherited_all = 0
    try:
        for seed in (0, 1, 2):
            runs = [ArmRun(k, make_filter(a), make_noise(a)) for k, a in ARMS.items()]
            shared = run_shared(wc, pol, seed, runs, max_steps=220)
            for k, a in ARMS.items():
                alone = run_episode(wc, pol, seed, make_filter(a), make_noise(a), max_steps=220).record
                got = shared[k].record
                _same(got, alone, (seed, k))
                if a.filtered:
                    if got.inherited_steps == got.steps:
                        inherited_all += 1
                        assert not got.rejected.any()
                    else:
                        branched += 1
                        assert got.rejected[got.inherited_steps] and not got.rejected[:got.inherited_steps].any()
                else:
                    assert got.inherited_steps == 0
    finally:
        wc.close()
    assert branched >= 4 and inherited_all >= 2  # both paths were exercised
