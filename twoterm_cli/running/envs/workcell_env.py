"""A Gymnasium environment over a twoterm workcell: the CLI's episode, one control step per ``step``.

``reset(seed=s)`` starts the very episode the CLI runs at seed ``s`` (the
same per-episode random streams, :mod:`twoterm_cli.seeds`; numpy's global
state is never touched), so a policy or a wrapper around this environment
meets the same scene, pick jitter, module layout and sensing bias as
``twoterm frontier --seed-start s``. See docs/library.md for the spaces.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ...control import CONTROL_FREQ
from ...rollout.episodes import seen_geometry
from ...providers.sensing import SensingNoise
from ...seeds import LAYOUT_STREAM, episode_rng
from ...workcells.env import SimulationError, Workcell
from ...workcells.spec import WorkcellSpec, load

#: Observation keys, their shapes, and what each holds (world frame, metres; quaternions xyzw).
#: Bounds are physical: positions within 5 m of the world origin (the bench is 1 x 1.2 m),
#: unit quaternions, finger joints within 0.1 m.
OBSERVATION_KEYS = {
    "eef_pos": (3, 5.0, "end-effector position"),
    "eef_quat": (4, 1.0, "end-effector orientation"),
    "gripper_qpos": (2, 0.1, "finger joint positions"),
    "payload_pos": (3, 5.0, "payload centre"),
    "payload_quat": (4, 1.0, "payload orientation"),
    "place_pos": (3, 5.0, "place target on the bench surface"),
}


class PolicyObservation(dict):
    """twoterm's :class:`~twoterm_cli.workcells.env.Observation` as a dict that also reads by attribute.

    twoterm's own policies read ``obs.eef_pos``; Gymnasium's checker compares
    infos as plain data (a dict of arrays compares, a dataclass of arrays does not).
    """

    __slots__ = ()

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def of(cls, obs) -> "PolicyObservation":
        return cls({f.name: getattr(obs, f.name) for f in fields(obs)})


def _vector(n: int, bound: float) -> spaces.Box:
    return spaces.Box(-bound, bound, shape=(n,), dtype=np.float64)


class WorkcellEnv(gym.Env):
    """One twoterm workcell as a Gymnasium environment (robot: Panda, OSC_POSE at 20 Hz).

    Action: Box([-1, 1]^7), float64: end-effector translation (3; a unit command moves
    the payload about 12 mm per step, ``control.FORECAST_GAIN_M``), rotation
    (3, axis-angle rate), gripper (1: -1 open, +1 close): the CLI's action exactly. Observation: a Dict of the
    :data:`OBSERVATION_KEYS` vectors (float64). Reward 1.0 on the step that
    completes the task, which terminates the episode; the episode is
    truncated at the step cap (the workcell's ``max_steps``, lowered by
    ``max_steps``). ``info`` holds the full :class:`~twoterm_cli.workcells.env.Observation`
    (``info["observation"]``, a :class:`PolicyObservation`: what twoterm's own policies read), the true
    terminal clearances of the new state (``"clearances"``, (M, 2) m), contact
    and the episode seed. ``render_mode="rgb_array"`` renders an offscreen
    view of the modules.

    ``noise`` sets the sensing bias of the geometry a filter sees
    (:attr:`seen_geometry`), drawn per episode from the seed as the CLI does;
    hazard is always measured on true geometry.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_FREQ}

    def __init__(self, workcell: str | WorkcellSpec = "frontier_bench", max_steps: int | None = None,
                 backend: str = "lean", noise: SensingNoise = SensingNoise(), settle_steps: int = 0,
                 render_mode: str | None = None, width: int = 320, height: int = 240):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        spec = workcell if isinstance(workcell, WorkcellSpec) else load(workcell)
        self.workcell_spec = spec  # (Gymnasium's own ``spec`` is the registration's EnvSpec)
        self.steps = spec.max_steps if max_steps is None else min(int(max_steps), spec.max_steps)
        self.noise = noise
        self.settle_steps = int(settle_steps)
        self.render_mode = render_mode
        self._size = (int(width), int(height))
        self.workcell = Workcell(spec, backend=backend)
        self.n_modules = len(spec.modules)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.workcell.action_dim,), dtype=np.float64)
        self.observation_space = spaces.Dict({
            k: _vector(n, bound) for k, (n, bound, _) in OBSERVATION_KEYS.items()
        })
        self.episode_seed: int | None = None
        self.seen_geometry = None  # the geometry a filter queries (true geometry plus the episode's sensing bias)
        self.bias = np.zeros((self.n_modules, 2))
        self._obs = None
        self._camera = None

    @property
    def instruction(self) -> str:
        return self.workcell_spec.instruction

    @property
    def geometry(self):
        """The geometry a filter queries this episode (set by :meth:`reset`)."""
        return self.seen_geometry

    def _observe(self, obs) -> dict[str, np.ndarray]:
        # Clipped to the space (a quaternion component can round past 1); info["observation"] keeps the raw values.
        return {k: np.clip(np.asarray(getattr(obs, k), dtype=np.float64), -b, b) for k, (_, b, _) in OBSERVATION_KEYS.items()}

    def _info(self, obs) -> dict[str, Any]:
        geo = self.workcell.geometry
        return {"observation": PolicyObservation.of(obs), "clearances": geo.true_terminal_clearances(), "contact": geo.in_contact(),
                "seed": self.episode_seed, "t": self.workcell.t}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start the episode of ``seed`` (the CLI's seed); without one, the seed after the previous episode's.

        An environment never seeded starts from a seed drawn from Gymnasium's
        ``np_random`` (itself unseeded), as Gymnasium expects.
        """
        super().reset(seed=seed)
        if seed is not None:
            s = int(seed)
        elif self.episode_seed is not None:
            s = self.episode_seed + 1
        else:
            s = int(self.np_random.integers(0, 2**31 - 1))
        if s < 0:
            raise ValueError(f"seed must be >= 0, got {seed!r}")
        self.episode_seed = s
        obs = self.workcell.reset(s, episode_rng(s, LAYOUT_STREAM))
        # The settle steps of run_episode's start_episode, for policies that ask for them.
        hold = np.zeros(self.workcell.action_dim)
        hold[-1] = -1.0
        for _ in range(self.settle_steps):
            obs = self.workcell.step(hold)
        self.seen_geometry, self.bias = seen_geometry(self.workcell, self.noise, s)
        self._t = 0
        self._obs = obs
        return self._observe(obs), self._info(obs)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape or not np.isfinite(a).all():
            raise ValueError(f"action must be a finite array of shape {self.action_space.shape}, got {action!r}")
        try:
            obs = self.workcell.step(a)
        except SimulationError as exc:
            # The CLI stores such an episode with status 'error'; here it ends.
            info = {"observation": PolicyObservation.of(self._obs), "clearances": np.full((self.n_modules, 2), np.nan), "contact": False,
                    "seed": self.episode_seed, "t": self.workcell.t, "simulation_error": str(exc)}
            return self._observe(self._obs), 0.0, True, False, info
        self._t += 1
        self._obs = obs
        success = self.workcell.success()
        info = self._info(obs)
        info["success"] = success
        return self._observe(obs), float(success), success, (not success) and self._t >= self.steps, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._camera is None:
            from ...workcells.camera import WorkcellCamera

            self._camera = WorkcellCamera(self.workcell, *self._size)
        return self._camera.frame()

    def close(self):
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        if self.workcell is not None:
            self.workcell.close()
            self.workcell = None
