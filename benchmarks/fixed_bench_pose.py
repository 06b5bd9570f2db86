"""The fixed benches' module pose, derived: tightest simultaneous clearance of the resting carton beside a pair.

    python benchmarks/fixed_bench_pose.py 50 51 52     # module centre x (mm) to evaluate

For a module beside the pick spot (terminal axis along y, centred on the
spot in y), the tightest clearance over every start pose the workcell can
draw (x, y jitter within +-pick_jitter_mm, yaw within +-0.15 rad, as
robosuite_env.py draws them) of the larger of the two busbar clearances. 2-D:
the carton (0-100 mm tall) and the busbars (39-45 mm, raised 113-119 mm)
overlap in height, so the 3-D distance is the horizontal one. No simulation:
geometry only (docs/workcells.md, "The fixed benches").
"""

import sys

import numpy as np

from twoterm_cli.workcells.payloads import CARTON_HALF
from twoterm_cli.workcells.spec import load

YAW_JITTER = 0.15  # rad, robosuite_env.py's start yaw range


def carton_outline(centre, yaw, n=60):
    a, b = CARTON_HALF[0] * 1000, CARTON_HALF[1] * 1000
    corners = np.array([[a, b], [a, -b], [-a, -b], [-a, b], [a, b]])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    t = np.linspace(0, 1, n)[:, None]
    edges = np.concatenate([p + t * (q - p) for p, q in zip(corners[:-1], corners[1:])])
    return np.asarray(centre) + edges @ rot.T


def rect_distance(points, lo, hi):
    d = np.maximum(np.maximum(lo - points, points - hi), 0.0)
    return float(np.sqrt((d ** 2).sum(1)).min())


def tightest(module_x, separation, spec):
    pick = np.array(spec.pick_m) * 1000
    jitter = spec.pick_jitter_m * 1000
    along, across, _ = (v * 1000 for v in spec.modules[0].busbar_m)
    s = separation / 2
    y0 = pick[1]
    bars = [(np.array([module_x - across / 2, y0 + s]), np.array([module_x + across / 2, y0 + s + along])),
            (np.array([module_x - across / 2, y0 - s - along]), np.array([module_x + across / 2, y0 - s]))]
    best = np.inf
    for dx in np.linspace(-jitter, jitter, 9):
        for dy in np.linspace(-jitter, jitter, 21):
            for yaw in np.linspace(-YAW_JITTER, YAW_JITTER, 31):
                pts = carton_outline(pick + [dx, dy], yaw)
                best = min(best, max(rect_distance(pts, *b) for b in bars))
    return best


if __name__ == "__main__":
    spec = load("fixed_bench_38")
    for x in [float(v) for v in sys.argv[1:]] or [spec.modules[0].center_m[0] * 1000]:
        print(f"module x = {x:g} mm:", ", ".join(f"{sep} mm pair {tightest(x, sep, spec):.2f} mm" for sep in (72, 50, 38)))
