"""The Workcell seam: the small interface the episode loop uses, over robosuite's environment.

:class:`Workcell` offers reset, step, observation, success, geometry and
state; :class:`Observation` is what a policy may read. The environment itself
(:mod:`.robosuite_env`) is built, and robosuite imported, only when a
Workcell is made. A stepping backend (``robosuite`` or ``lean``) computes
each control step without touching the filter or the store.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..errors import SimulationFailure
from ..providers.geometry import MujocoGeometry
from .payloads import half_extent_range
from .spec import WorkcellSpec


class SimulationError(SimulationFailure):
    """The physics became invalid (NaN or unstable); the episode cannot go on."""


@dataclass
class Observation:
    """What a policy may read: robot and payload state, the task target, optionally an image."""

    eef_pos: np.ndarray  # (3,) m, world
    eef_quat: np.ndarray  # (4,) xyzw
    gripper_qpos: np.ndarray  # (2,) finger joints, m
    payload_pos: np.ndarray  # (3,) m
    payload_quat: np.ndarray  # (4,) xyzw
    payload_half_height: float  # m
    place_pos: np.ndarray  # (3,) m: place target on the bench surface
    bench_z: float  # m
    t: int
    grasp_offset: np.ndarray | None = None  # (3,) m: where to grasp, relative to the payload centre
    welded: bool = False
    image: np.ndarray | None = None  # (H, W, 3) uint8 agentview, upright


class Workcell:
    """A workcell simulation: reset(seed), step(action), observation, success, geometry, state.

    ``backend`` chooses how a control step is computed: ``"robosuite"`` calls
    ``env.step``; ``"lean"`` runs the same OSC_POSE and gripper control law on
    the same MjData through :class:`~.lean.LeanStepper`, without robosuite's
    per-substep bookkeeping (state only: no camera). robosuite builds and
    resets the scene either way.
    """

    BACKENDS = ("robosuite", "lean")

    def __init__(self, spec: WorkcellSpec, camera: bool = False, backend: str = "robosuite"):
        if backend not in self.BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(self.BACKENDS)}")
        if backend == "lean" and camera:
            raise ValueError("the lean backend is state-only; a policy that needs images runs on backend 'robosuite'")
        self.spec = spec
        self.camera = camera
        self.backend = backend
        if spec.libero is not None:
            from .libero_scene import make_workcell_env  # a LIBERO task's scene with the modules added

            self.env = make_workcell_env(spec, camera=camera)
        else:
            from .robosuite_env import BatteryWorkcellEnv

            self.env = BatteryWorkcellEnv(spec, camera=camera)
        self.sim = self.env.sim
        self._geometry: MujocoGeometry | None = None
        self.lean = None  # the LeanStepper of the current episode (backend "lean"), built at reset
        self.t = 0
        self._saved: list = []  # one MjData per level of :meth:`restoring`, made at first use and kept
        self._depth = 0

    @property
    def action_dim(self) -> int:
        return int(self.env.action_dim)

    def reset(self, seed: int, layout_rng: np.random.Generator) -> Observation:
        """Reset to the start of an episode; per-episode scene variation comes from ``layout_rng``."""
        if self.spec.libero is not None:
            self._last_obs = self.env.reset(layout_rng=layout_rng, seed=seed)  # the seed picks the init state
        else:
            self._last_obs = self.env.reset(layout_rng=layout_rng)
        if self.backend == "lean":
            from .lean import LeanStepper

            self.lean = LeanStepper(self.env)
        self.t = 0
        m, d = self.sim.model._model, self.sim.data._data
        self._geometry = MujocoGeometry(m, d, self.env.payload_geoms, self.env.terminal_geoms, self.env.region_geoms,
                                        self.env.obstacle_geoms, point_radius=self.env.region_added_m)
        return self.observation()

    def step(self, action: np.ndarray) -> Observation:
        """Apply one control step (20 Hz) and return the new observation; raise SimulationError if physics failed."""
        if self.lean is not None:
            self.lean.step(np.asarray(action, dtype=float))
        else:
            self._last_obs, _, _, _ = self.env.step(np.asarray(action, dtype=float))
        self.t += 1
        d = self.sim.data._data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            raise SimulationError(f"non-finite state at step {self.t}")
        if np.abs(d.qvel).max() > 1e3:
            raise SimulationError(f"unstable physics at step {self.t}: joint speed {np.abs(d.qvel).max():.3g}")
        self._geometry.sync()
        return self.observation()

    def observation(self) -> Observation:
        o, e = self._last_obs, self.env
        if self.lean is not None:
            o = self.lean.observations()  # the same proprioceptive observables, read from the MjData
        if hasattr(e, "place_target"):
            place = e.place_target()  # a LIBERO scene: the goal object where it is now
        else:
            place = np.array([e.table_offset[0] + self.spec.place_m[0], e.table_offset[1] + self.spec.place_m[1], e.table_offset[2]])
        image = None
        if self.camera:
            # robosuite renders with the OpenGL convention: rows bottom to top.
            image = np.ascontiguousarray(o["agentview_image"][::-1])
        return Observation(
            eef_pos=np.array(o["robot0_eef_pos"]), eef_quat=np.array(o["robot0_eef_quat"]),
            gripper_qpos=np.array(o["robot0_gripper_qpos"]), payload_pos=e.payload_pos(), payload_quat=e.payload_quat(),
            payload_half_height=e.payload_bottom_offset(), place_pos=place, bench_z=float(e.table_offset[2]), t=self.t,
            grasp_offset=e.grasp_offset(), welded=e.welded, image=image,
        )

    def success(self) -> bool:
        return bool(self.env._check_success())

    @property
    def geometry(self) -> MujocoGeometry:
        """The geometry provider on the live state (synchronised after every step)."""
        return self._geometry

    def get_state(self) -> np.ndarray:
        """Return the full MuJoCo integration state (for snapshots and branching)."""
        import mujoco

        m, d = self.sim.model._model, self.sim.data._data
        state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        return state

    @property
    def can_restore(self) -> bool:
        """Whether :meth:`restoring` can put this workcell back exactly (the lean backend, after reset).

        On the lean backend everything a control step reads or writes is the
        MjData, the lean controller's state and two counters. robosuite's own
        ``env.step`` also updates its controllers, interpolators and
        observable buffers, which are not captured, so that backend branches
        by fork instead (:mod:`twoterm_cli.rollout.sharing`).
        """
        return self.lean is not None and self._geometry is not None

    @contextmanager
    def restoring(self) -> Iterator[None]:
        """Run the body, then put the simulation back exactly as it was on entry.

        Restored: every field of the MjData (``mj_copyData``: the integration
        state and warm start, and also the derived kinematics, contacts and
        constraint arrays that the next observation, success test and
        geometry read), the lean controller's goal and gripper state,
        robosuite's step counters, this workcell's step count, and the
        geometry's scratch poses. Levels nest (a branch of a branch); the
        policy's state is the caller's to save (:mod:`twoterm_cli.rollout.sharing` does).
        """
        import mujoco

        if not self.can_restore:
            raise RuntimeError("restoring needs the lean backend after reset; the robosuite backend branches by fork")
        m, d = self.sim.model._model, self.sim.data._data
        level = self._depth
        if level == len(self._saved):
            self._saved.append(mujoco.MjData(m))
        saved = self._saved[level]
        mujoco.mj_copyData(saved, m, d)
        lean, env = self.lean, self.env
        ctrl, counters = lean.get_state(), (self.t, env.timestep, env.cur_time)
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
            mujoco.mj_copyData(d, m, saved)
            lean.set_state(ctrl)
            self.t, env.timestep, env.cur_time = counters
            self._geometry.sync()

    def payload_half_extents(self) -> tuple[float, float]:
        """Return (min, max) over yaw of the payload's half-extent along a horizontal axis (metres).

        Measured from the built collision geoms (box corners, cylinder rims,
        mesh vertices) in the payload's own frame (the body's for a free
        payload, the bar's for the welded one; its z axis is the one it
        is carried upright about), rotated about that axis: the ``w`` of the
        span condition ``w + rho >= s``.
        """
        from .robosuite_env import _geom_points

        m, d = self.sim.model._model, self.sim.data._data
        e = self.env
        if e.welded:
            ref, centre = d.geom_xmat[e.payload_geoms[0]].reshape(3, 3), d.geom_xpos[e.payload_geoms[0]]
        else:
            ref, centre = d.xmat[e.payload_body].reshape(3, 3), d.xpos[e.payload_body]
        pts = []
        for g in e.payload_geoms:
            world = d.geom_xpos[g] + _geom_points(m, int(g)) @ d.geom_xmat[g].reshape(3, 3).T
            pts.append(((world - centre) @ ref)[:, :2])
        return half_extent_range(np.concatenate(pts))

    def close(self) -> None:
        self._saved.clear()
        self.env.close()
