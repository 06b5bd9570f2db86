"""Controller constants: what a unit of commanded translation does, and the simulation version.

Nothing imported at the top: policies, the filter factory and the executor read these
without loading the simulator, and :mod:`twoterm_cli.arms` (so every
workcell load, ``twoterm workcells show`` included) reads ``SIM_VERSION``
without loading numpy: the forecast gain table becomes a numpy array when it
is first read (``__getattr__`` below).
"""

from __future__ import annotations

#: Control steps per second (robosuite ``control_freq``).
CONTROL_FREQ = 20

#: Metres of end-effector travel per control step per unit of commanded
#: translation, with Panda + OSC_POSE at 20 Hz, under a command held at the
#: transport pose with the payload grasped (steady state). Row 0: positive
#: commands along x, y, z; row 1: negative ones. Measured by
#: ``benchmarks/calibrate_gain.py`` (mean of command magnitudes 1.0 and 0.6 on
#: the frontier bench; ``tests/test_sim.py::test_forecast_gain_matches_controller``
#: re-measures it). The filter's forecast uses it; travel differs by direction
#: because the arm's inertia and the controller's limits differ along each.
#: ``FORECAST_GAIN_M`` is this table as a read-only (2, 3) numpy array.
_FORECAST_GAIN_ROWS = (
    (0.01153, 0.01286, 0.01266),
    (0.01254, 0.01249, 0.01333),
)

#: One number for the travel per unit command: what the scripted policies
#: size their proportional gain with. A property of those policies, not of
#: the forecast (changing it would change the policies).
ACTION_GAIN_M = 0.0115

#: Version of everything that decides an episode's physics and scoring
#: (geometry conventions, controller constants, forecast, scoring rules). It is
#: part of every arm's identity, so results from an older simulation are never
#: reused as if they were current. Bump it with any change that alters episodes.
SIM_VERSION = "2"


def __getattr__(name: str):
    # FORECAST_GAIN_M, made on first use (PEP 562; ``from twoterm_cli.control import FORECAST_GAIN_M`` works as before).
    if name == "FORECAST_GAIN_M":
        import numpy as np

        table = np.array(_FORECAST_GAIN_ROWS)
        table.setflags(write=False)
        globals()[name] = table
        return table
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
