import numpy as np
import pytest

from twoterm_cli.filter import Box, BoxWorld


def pair_world(payload_center, w=0.02, s=0.025, n_modules=1, spacing=0.2):
    """A payload box above n modules laid along y, each a pair of busbars split along x."""
    t = (0.004, 0.01, 0.005)
    modules = [
        (Box((-s - t[0], m * spacing, 0.0), t), Box((s + t[0], m * spacing, 0.0), t)) for m in range(n_modules)
    ]
    return BoxWorld(Box(tuple(payload_center), (w, 0.015, 0.04)), modules)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
