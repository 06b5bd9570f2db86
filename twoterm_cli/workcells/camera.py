"""Offscreen frames of a workcell's live MuJoCo state, for videos and Gymnasium's ``render()``.

A free camera aimed at the workcell's battery modules, rendered with MuJoCo's
own offscreen renderer on the simulation's model and data. Rendering only
reads the state, so a rendered episode is the same episode as an unrendered
one, on either stepping backend (the lean stepper shares robosuite's MjData).

The GL backend is MuJoCo's, chosen by ``MUJOCO_GL`` before MuJoCo is first
imported: ``egl`` by default (twoterm sets it when unset), ``osmesa`` for a
pure-software renderer (Debian: ``libosmesa6``). A renderer that cannot start
raises :class:`RenderUnavailable` naming both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import TwotermError

#: MuJoCo's default offscreen buffer; robosuite's models keep it.
MAX_WIDTH, MAX_HEIGHT = 640, 480


class RenderUnavailable(TwotermError):
    """No offscreen OpenGL context could be made (the message names MUJOCO_GL's choices)."""


@dataclass(frozen=True)
class View:
    """Where the free camera looks: a point above the modules, from a distance, azimuth and elevation (degrees).

    ``frame`` chooses what the point and distance are: ``modules`` (the
    modules' centroid, ``lookat_above_m`` above the bench, at ``distance_m``),
    ``busbars`` (the midpoint of module ``module``'s two busbars, from a
    distance that makes the pair span ``pair_share`` of the frame's width,
    looking across the terminal axis), or ``fixed`` (the model's own camera
    ``camera_name``, e.g. robosuite's agentview).
    """

    distance_m: float = 0.85
    azimuth_deg: float = 150.0
    elevation_deg: float = -22.0
    lookat_above_m: float = 0.17  # above the bench, at the modules' centroid
    frame: str = "modules"  # modules | busbars | fixed
    module: int = 0  # busbars: which module
    pair_share: float = 0.3  # busbars: the pair's outer extent over the frame's width
    camera_name: str = ""  # fixed: a camera of the model


#: The views ``twoterm render --camera`` names. overview: the whole scene around the modules (the default);
#: top: straight down on the bench; close: framed on one module, so its busbars (8 mm along the terminal
#: axis on the built-in modules) are about 10 pixels wide at 320 pixels; agentview: robosuite's front camera,
#: the view OpenVLA's policies see.
CAMERAS = ("overview", "top", "close", "agentview")


def camera_view(name: str, module: int = 0) -> View:
    """Return the :class:`View` of a ``--camera`` name (``close`` framed on ``module``)."""
    if name == "overview":
        return View()
    if name == "top":
        return View(distance_m=1.25, azimuth_deg=180.0, elevation_deg=-89.9, lookat_above_m=0.0)
    if name == "close":
        return View(azimuth_deg=0.0, elevation_deg=-28.0, frame="busbars", module=int(module))
    if name == "agentview":
        return View(frame="fixed", camera_name="agentview")
    from ..errors import InputError

    raise InputError(f"--camera must be one of {', '.join(CAMERAS)}, got {name!r}")


def gl_backend() -> str:
    """Return the GL backend MuJoCo loaded in this process (egl, osmesa, glfw), or what ``MUJOCO_GL`` says."""
    import mujoco

    module = getattr(getattr(mujoco, "GLContext", None), "__module__", "") or ""
    return module.rsplit(".", 1)[-1] if module.startswith("mujoco.") else os.environ.get("MUJOCO_GL", "egl")


class WorkcellCamera:
    """Render (height, width, 3) uint8 frames of a :class:`~.env.Workcell`'s current state."""

    def __init__(self, workcell, width: int = 320, height: int = 240, view: View = View()):
        if not (16 <= width <= MAX_WIDTH and 16 <= height <= MAX_HEIGHT):
            raise ValueError(f"frame size must be 16..{MAX_WIDTH} x 16..{MAX_HEIGHT} pixels, got {width}x{height}")
        import mujoco

        self.workcell = workcell
        self.width, self.height = int(width), int(height)
        model = workcell.sim.model._model
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width)
        except Exception as exc:  # the GL stack's own error types differ per backend
            raise RenderUnavailable(
                f"cannot render offscreen with MUJOCO_GL={gl_backend()} ({str(exc).strip() or type(exc).__name__}); "
                "set MUJOCO_GL=egl (a GPU or Mesa's EGL) or MUJOCO_GL=osmesa (software; Debian package libosmesa6) "
                "before starting twoterm") from None
        # The bench's mirror reflection costs a second pass and shows nothing of the hazard.
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.view = view
        self._aim()

    def _aim(self) -> None:
        import mujoco

        env, v = self.workcell.env, self.view
        d = self.workcell.sim.data._data
        if v.frame == "fixed":
            model = self.workcell.sim.model._model
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, v.camera_name)
            if cid < 0:
                raise ValueError(f"the workcell's model has no camera {v.camera_name!r}")
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = cid
            return
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        if v.frame == "busbars" and len(env.terminal_geoms):
            pair = np.asarray(env.terminal_geoms[min(v.module, len(env.terminal_geoms) - 1)], dtype=int)
            a, b = (np.array(d.geom_xpos[g]) for g in pair)
            axis = b - a
            half_along = float(np.abs(self.workcell.sim.model._model.geom_size[pair[0]][0]))
            extent = float(np.linalg.norm(axis[:2])) + 2 * half_along  # outer faces of the two busbars
            fovy = float(self.workcell.sim.model._model.vis.global_.fovy)
            visible = 2 * np.tan(np.radians(fovy) / 2) * self.width / self.height  # frame width per metre of distance
            self.camera.lookat[:] = (a + b) / 2
            self.camera.distance = max(0.08, extent / v.pair_share / visible)
            # Look across the terminal axis, so the two busbars and the gap between them face the camera.
            self.camera.azimuth = float(np.degrees(np.arctan2(axis[1], axis[0]))) - 90.0 + v.azimuth_deg
            self.camera.elevation = v.elevation_deg
            return
        centres = np.array([d.xpos[b] for b in env.module_bodies]) if env.module_bodies else np.zeros((1, 3))
        look = centres.mean(axis=0)
        look[2] = env.table_offset[2] + v.lookat_above_m
        self.camera.lookat[:] = look
        self.camera.distance = v.distance_m
        self.camera.azimuth = v.azimuth_deg
        self.camera.elevation = v.elevation_deg

    def frame(self) -> np.ndarray:
        """Return the current state as an upright (height, width, 3) uint8 image."""
        self._aim()  # held-out layouts move the modules at reset
        self._renderer.update_scene(self.workcell.sim.data._data, camera=self.camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()
