"""Calibration of the forecast gain: how far the payload travels per control step per unit command.

The filter's forecast propagates the commanded translation as
``k * gain(u)``; the gain is a property of the controller, measured here by
holding a constant command along each axis, in each direction, with the
payload grasped at the transport pose, and timing the steady-state travel.
The constants in :mod:`twoterm_cli.control` come from this procedure
(``benchmarks/calibrate_gain.py`` prints it; a test re-measures it).
"""

from __future__ import annotations

import numpy as np

from ..seeds import LAYOUT_STREAM, episode_rng
from .env import Workcell

WARMUP_STEPS = 6  # to steady state under a held command
MEASURE_STEPS = 6


def _to_transport(wc: Workcell, policy, seed: int, max_steps: int = 300):
    obs = wc.reset(seed, episode_rng(seed, LAYOUT_STREAM))
    policy.reset(seed, wc.spec.instruction)
    for _ in range(max_steps):
        if getattr(policy, "phase", "transport") == "transport":
            return obs
        obs = wc.step(policy.act(obs))
    raise RuntimeError(f"seed {seed}: the policy never reached its transport phase")


def measure_forecast_gain(wc: Workcell, policy, seed: int = 5, magnitudes=(1.0, 0.6)) -> np.ndarray:
    """Return the (2, 3) gain table in metres per unit command per step: rows positive, negative commands.

    For each axis and sign, the episode is rerun from ``seed`` to the start of
    the policy's transport phase (payload held), then a constant command of
    each magnitude (gripper closed) is held for ``WARMUP_STEPS`` and the
    end effector's travel over the next ``MEASURE_STEPS`` is divided by the
    steps and the magnitude; magnitudes are averaged.
    """
    table = np.zeros((2, 3))
    for axis in range(3):
        for row, sign in enumerate((1.0, -1.0)):
            rates = []
            for mag in magnitudes:
                obs = _to_transport(wc, policy, seed)
                a = np.zeros(wc.action_dim)
                a[axis], a[-1] = sign * mag, 1.0
                for _ in range(WARMUP_STEPS):
                    obs = wc.step(a)
                start = obs.eef_pos[axis]
                for _ in range(MEASURE_STEPS):
                    obs = wc.step(a)
                rates.append(abs(obs.eef_pos[axis] - start) / MEASURE_STEPS / mag)
            table[row, axis] = float(np.mean(rates))
    return table
