"""twoterm: runtime safety filtering around two-terminal hazards."""

import os as _os

__version__ = "0.1.0"

# MuJoCo picks its OpenGL backend once, when first imported. Its default (glfw)
# needs a display; offscreen rendering (twoterm render, Gymnasium's render())
# needs egl or osmesa. robosuite_env sets the same default, but the geometry
# provider imports MuJoCo first, so the default is set here, before any of it.
# MuJoCo accepts egl only on Linux (elsewhere it raises at import), so only there.
if __import__("sys").platform.startswith("linux"):
    _os.environ.setdefault("MUJOCO_GL", "egl")
