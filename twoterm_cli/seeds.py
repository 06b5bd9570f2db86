"""Random streams derived from an episode seed: every random draw of an episode comes from one of these.

A stream is ``numpy.random.default_rng([seed, stream])`` (SeedSequence
entropy), so the same seed gives the same draws in any process, in any
order, and streams never overlap.
"""

from __future__ import annotations

import numpy as np

#: The per-episode scene variation (pick jitter, held-out module poses).
LAYOUT_STREAM = 1
#: The per-episode sensing bias.
NOISE_STREAM = 2


def episode_rng(seed: int, stream: int) -> np.random.Generator:
    """Return the generator of one named random stream of an episode."""
    return np.random.default_rng([int(seed), int(stream)])
