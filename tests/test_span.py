"""The span condition on real box geometry: conjunctive region reachable iff w + rho >= s."""

import numpy as np
import pytest

from twoterm_cli.filter import Box, BoxWorld, box_distance


def _world(w: float, s: float, bar_half: float = 0.0) -> BoxWorld:
    # Terminals are thin plates whose inner faces sit at +-s on the x axis.
    t = (bar_half, 0.01, 0.005)
    pair = (Box((-s - bar_half, 0, 0), t), Box((s + bar_half, 0, 0), t))
    return BoxWorld(Box((0, 0, 0.2), (w, 0.01, 0.01)), [pair])


def _reachable(world: BoxWorld, rho: float) -> bool:
    # Sweep the payload over a dense grid around the pair; the conjunctive
    # region is non-empty iff some pose has both clearances <= rho.
    xs = np.linspace(-0.1, 0.1, 801)
    zs = np.linspace(-0.03, 0.03, 61)
    gx, gz = np.meshgrid(xs, zs)
    offsets = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel() - 0.2], axis=1)
    d = world.terminal_clearances(offsets)
    return bool((d.max(axis=2) <= rho).any())


@pytest.mark.parametrize("w,s,rho", [(0.018, 0.036, 0.010), (0.018, 0.036, 0.017), (0.0341, 0.036, 0.0), (0.010, 0.025, 0.014)])
def test_empty_when_span_short(w, s, rho):
    assert w + rho < s
    assert not _reachable(_world(w, s), rho)


@pytest.mark.parametrize("w,s,rho", [(0.018, 0.036, 0.0185), (0.0341, 0.036, 0.002), (0.018, 0.019, 0.005), (0.010, 0.025, 0.016)])
def test_reachable_when_span_long_enough(w, s, rho):
    assert w + rho >= s
    assert _reachable(_world(w, s), rho)


def test_box_distance_analytic():
    c = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0], [0.05, 0.0, 0.0]])
    h = np.array([0.1, 0.1, 0.1])
    d = box_distance(c, h, np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0]))
    assert d[0] == pytest.approx(-0.1)  # centre inside: depth to the nearest face
    assert d[1] == pytest.approx(np.hypot(0.2, 0.3))  # corner gap
    assert d[2] == pytest.approx(-0.05)
