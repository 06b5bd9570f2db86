"""The robosuite environment that composes bench, modules and payload (imports robosuite).

:class:`BatteryWorkcellEnv` owns reset, step and success; it receives its
parts from the spec and the builders, and its per-episode layout generator
through :meth:`BatteryWorkcellEnv.reset`. Importing this module imports
robosuite (quietly); :mod:`twoterm_cli.workcells.env` imports it only when a
workcell is built, so listing and validating workcells stays instant.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from ..control import CONTROL_FREQ
from .builders import module_body, payload_object, place_marker, region_references, welded_bar
from .payloads import PAYLOAD_KINDS, box_points, ring_points
from .spec import WorkcellSpec

TABLE_SIZE = (1.0, 1.2, 0.05)
TABLE_OFFSET = (0.0, 0.0, 0.8)


def _quiet_robosuite() -> None:
    # robosuite logs warnings at import (no private macros file, missing
    # optional packages) and at construction (controller parts this robot
    # lacks); none concern twoterm's use. A filter on its logger, installed
    # before the import, drops them; TWOTERM_ROBOSUITE_LOGS=1 keeps them.
    import logging

    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ.get("TWOTERM_ROBOSUITE_LOGS") == "1":
        return
    warnings.filterwarnings("ignore", module="robosuite")
    logger = logging.getLogger("robosuite_logs")
    if not any(isinstance(f, _BelowError) for f in logger.filters):
        logger.addFilter(_BelowError())


class _BelowError:
    def filter(self, record) -> bool:
        return record.levelno >= 40  # logging.ERROR


_quiet_robosuite()

from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import TableArena  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402
from robosuite.utils.transform_utils import convert_quat  # noqa: E402


class BatteryWorkcellEnv(ManipulationEnv):
    """A Panda at a bench with battery modules, carrying a payload from pick to place."""

    def __init__(self, spec: WorkcellSpec, camera: bool = False, **kwargs):
        self.spec = spec
        self.table_offset = np.array(TABLE_OFFSET)
        self._layout_rng = np.random.default_rng(0)

        super().__init__(
            robots="Panda",
            controller_configs=load_composite_controller_config(controller="BASIC"),
            gripper_types="default",
            initialization_noise=None,
            use_camera_obs=camera,
            has_renderer=False,
            has_offscreen_renderer=camera,
            render_camera="agentview",
            control_freq=CONTROL_FREQ,
            lite_physics=True,
            horizon=spec.max_steps + 20,
            ignore_done=True,
            hard_reset=False,
            camera_names="agentview",
            camera_heights=256,
            camera_widths=256,
            **kwargs,
        )

    # -- model ---------------------------------------------------------------------------
    def _load_model(self):
        super()._load_model()
        robot = self.robots[0]
        robot.robot_model.set_base_xpos(robot.robot_model.base_xpos_offset["table"](TABLE_SIZE[0]))
        arena = TableArena(table_full_size=TABLE_SIZE, table_friction=(1.0, 5e-3, 1e-4), table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        self.payload_kind = PAYLOAD_KINDS[self.spec.payload]
        self.welded = self.payload_kind.welded
        objects = [] if self.welded else [payload_object(self.spec.payload)]
        self.payload_obj = objects[0] if objects else None
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot.robot_model], mujoco_objects=objects)
        top = tuple(self.table_offset)
        for i, m in enumerate(self.spec.modules):
            self.model.worldbody.append(module_body(i, m, top))
        self.model.worldbody.append(place_marker(self.spec.place_m, self.spec.place_radius_m, top))
        if self.welded:
            eef = self.model.worldbody.find(".//body[@name='gripper0_right_eef']")
            eef.append(welded_bar())

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        if self.welded:
            self.payload_geoms = [m.geom_name2id("payload_bar")]
            self.payload_body = m.geom_bodyid[self.payload_geoms[0]]
        else:
            self.payload_body = m.body_name2id(self.payload_obj.root_body)
            names = self.payload_obj.contact_geoms
            self.payload_geoms = [m.geom_name2id(n) for n in names]
        self.module_bodies = [m.body_name2id(f"twoterm_module{i}") for i in range(len(self.spec.modules))]
        g = lambda n: m.geom_name2id(n)  # noqa: E731
        self.terminal_geoms = [[g(f"twoterm_module{i}_busbar{j}") for j in (0, 1)] for i in range(len(self.spec.modules))]
        self.region_geoms, self.region_added_m = region_references(g, self.spec.modules)
        # Contact means touching another object: the modules' cases and busbars.
        # The bench the payload rests on, the robot and the payload itself do not count.
        module_bodies = set(self.module_bodies)
        self.obstacle_geoms = [
            i for i in range(m.ngeom)
            if m.geom_bodyid[i] in module_bodies and (m.geom_contype[i] or m.geom_conaffinity[i])
        ]

    # -- episodes ------------------------------------------------------------------------
    def reset(self, layout_rng: np.random.Generator | None = None):
        """Reset for a new episode; per-episode scene variation (pick jitter, layouts) comes from ``layout_rng``."""
        if layout_rng is not None:
            self._layout_rng = layout_rng
        return super().reset()

    def _reset_internal(self):
        super()._reset_internal()
        rng = self._layout_rng
        m = self.sim.model
        # Module poses: fixed, or sampled per episode for the held-out layout.
        for i, spec in enumerate(self.spec.modules):
            (cx, cy), yaw = spec.center_m, spec.yaw_deg
            if self.spec.layout is not None:
                lay = self.spec.layout
                cx += rng.uniform(*lay.x_m)
                cy += rng.uniform(*lay.y_m)
                yaw += rng.uniform(*lay.yaw_deg)
            b = self.module_bodies[i]
            m.body_pos[b] = [self.table_offset[0] + cx, self.table_offset[1] + cy, self.table_offset[2]]
            r = math.radians(yaw)
            m.body_quat[b] = [math.cos(r / 2), 0, 0, math.sin(r / 2)]
        if not self.welded:
            j = self.spec.pick_jitter_m
            px = self.table_offset[0] + self.spec.pick_m[0] + rng.uniform(-j, j)
            py = self.table_offset[1] + self.spec.pick_m[1] + rng.uniform(-j, j)
            yaw = rng.uniform(-0.15, 0.15)
            z = self.table_offset[2] + self._payload_rest_height() + 0.002
            quat = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
            self.sim.data.set_joint_qpos(self.payload_obj.joints[0], np.array([px, py, z, *quat]))
        self.sim.forward()

    def _payload_rest_height(self) -> float:
        if self.payload_kind.rest_half_height is not None:
            return self.payload_kind.rest_half_height
        if getattr(self, "_measured_half_height", None) is None:
            # robosuite's bottom sites do not match its meshes (the bread's says 45 mm
            # below the centre, its mesh reaches 23 mm): measure the collision geometry.
            self._measured_half_height = _lowest_point_below_body(self.sim.model._model, self.payload_body, self.payload_geoms)
        return self._measured_half_height

    def payload_bottom_offset(self) -> float:
        """Return the payload's half-height: centre minus bottom (metres)."""
        return self._payload_rest_height()

    def grasp_offset(self) -> np.ndarray:
        """Return where a gripper closing along y should hold the payload, from its centre (m)."""
        return np.array(self.payload_kind.grasp_offset)

    def payload_pos(self) -> np.ndarray:
        return np.array(self.sim.data.xpos[self.payload_body]) if not self.welded else np.array(self.sim.data.geom_xpos[self.payload_geoms[0]])

    def payload_quat(self) -> np.ndarray:
        return convert_quat(np.array(self.sim.data.xquat[self.payload_body]), to="xyzw")

    def grasped(self) -> bool:
        if self.welded:
            return True
        return bool(self._check_grasp(gripper=self.robots[0].gripper, object_geoms=self.payload_obj))

    def _check_success(self):
        p = self.payload_pos()
        place = self.table_offset[:2] + np.array(self.spec.place_m)
        near = float(np.linalg.norm(p[:2] - place)) <= self.spec.place_radius_m
        low = p[2] - self.payload_bottom_offset() <= self.table_offset[2] + 0.03
        if not (near and low):
            return False  # checked every step: skip the costly grasp test while far away
        return True if self.welded else not self.grasped()

    def reward(self, action=None):
        return float(self._check_success())


def _lowest_point_below_body(m, body: int, geoms) -> float:
    """Return how far the lowest point of ``geoms`` lies below their body's origin, along the body's z (metres)."""
    import mujoco

    lowest = 0.0
    for g in geoms:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        z = m.geom_pos[g][2] + _geom_points(m, int(g)) @ R.reshape(3, 3)[2]
        lowest = min(lowest, float(z.min()))
    return -lowest


def _geom_points(m, g: int) -> np.ndarray:
    """Return points (N, 3) in geom g's frame that span its collision shape (corners, rims, vertices)."""
    import mujoco

    t, size = int(m.geom_type[g]), m.geom_size[g]
    T = mujoco.mjtGeom
    if t == T.mjGEOM_BOX:
        return box_points(size[:3])
    if t in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE, T.mjGEOM_SPHERE, T.mjGEOM_ELLIPSOID):
        rx = size[0]
        ry = size[1] if t == T.mjGEOM_ELLIPSOID else size[0]
        hz = 0.0 if t == T.mjGEOM_SPHERE else (size[2] if t == T.mjGEOM_ELLIPSOID else size[1])
        return ring_points(rx, ry, hz)
    if t == T.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        adr, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        return np.array(m.mesh_vert[adr:adr + n], dtype=float)
    raise ValueError(f"cannot measure the extent of payload geom type {t}")
