"""Workcell files: TOML in millimetres, validated into frozen specs in metres.

A workcell file names the carried payload, the default policy and
instruction, the pick and place locations, one or more battery modules, and
optionally a per-episode layout range (the held-out condition). Loading never
imports the simulator, so listing and validating workcells is instant.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._resources import workcells_dir

PAYLOADS = ("carton", "can", "bar", "bowl", "milk", "bread", "cereal")
POLICIES = ("scripted", "scripted_arc")


class WorkcellError(ValueError):
    """A workcell file is missing, unreadable or invalid; the message names the file and field."""


@dataclass(frozen=True)
class ModuleSpec:
    """One battery module: a case with two busbars of opposite polarity on top. Metres, degrees."""

    center_m: tuple[float, float]  # on the bench, relative to the bench centre
    yaw_deg: float  # terminal axis angle from the bench x axis
    separation_m: float  # busbar centre to centre
    busbar_m: tuple[float, float, float]  # full size: along the axis, across it, height
    height_m: float  # busbar top above the bench

    @property
    def half_separation_m(self) -> float:
        return 0.5 * self.separation_m

    def terminal_centers_xy(self, center=None, yaw_deg=None) -> list[tuple[float, float]]:
        """Return the two busbar centres on the bench (metres), at an optional other pose."""
        cx, cy = self.center_m if center is None else center
        yaw = math.radians(self.yaw_deg if yaw_deg is None else yaw_deg)
        dx, dy = math.cos(yaw) * self.half_separation_m, math.sin(yaw) * self.half_separation_m
        return [(cx - dx, cy - dy), (cx + dx, cy + dy)]


@dataclass(frozen=True)
class LayoutSpec:
    """Per-episode module pose offsets, sampled uniformly from the episode seed (held-out layout)."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    yaw_deg: tuple[float, float]


@dataclass(frozen=True)
class WorkcellSpec:
    """A validated workcell."""

    name: str
    description: str
    condition: str
    instruction: str
    payload: str
    policy: str
    max_steps: int
    pick_m: tuple[float, float]
    place_m: tuple[float, float]
    place_radius_m: float
    pick_jitter_m: float
    modules: tuple[ModuleSpec, ...]
    layout: LayoutSpec | None = None
    source: str = ""
    digest: str = field(default="", compare=False)

    def describe(self) -> dict[str, Any]:
        """Return the resolved parameters in the file's own units (mm, degrees)."""
        mm = lambda v: [round(x * 1000, 3) for x in v]  # noqa: E731
        out: dict[str, Any] = {
            "name": self.name, "description": self.description, "condition": self.condition,
            "instruction": self.instruction, "payload": self.payload, "policy": self.policy,
            "max_steps": self.max_steps, "source": self.source,
            "task": {"pick_mm": mm(self.pick_m), "place_mm": mm(self.place_m),
                     "place_radius_mm": self.place_radius_m * 1000, "pick_jitter_mm": self.pick_jitter_m * 1000},
            "module": [
                {"center_mm": mm(m.center_m), "yaw_deg": m.yaw_deg, "separation_mm": m.separation_m * 1000,
                 "busbar_mm": mm(m.busbar_m), "height_mm": m.height_m * 1000}
                for m in self.modules
            ],
        }
        if self.layout:
            out["layout"] = {"x_mm": mm(self.layout.x_m), "y_mm": mm(self.layout.y_m), "yaw_deg": list(self.layout.yaw_deg)}
        return out


# -- validation ---------------------------------------------------------------------------------

_TOP = {"name", "description", "condition", "instruction", "payload", "policy", "max_steps", "task", "module", "layout"}
_TOP_REQUIRED = {"name", "description", "instruction", "payload", "max_steps", "task", "module"}
_TASK = {"pick_mm", "place_mm", "place_radius_mm", "pick_jitter_mm"}
_TASK_REQUIRED = {"pick_mm", "place_mm", "place_radius_mm"}
_MODULE = {"center_mm", "yaw_deg", "separation_mm", "busbar_mm", "height_mm"}
_MODULE_REQUIRED = {"center_mm", "separation_mm", "busbar_mm", "height_mm"}
_LAYOUT = {"x_mm", "y_mm", "yaw_deg"}


class _Checker:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, msg: str) -> WorkcellError:
        return WorkcellError(f"{self.source}: field '{where}': {msg}")

    def keys(self, table: Any, where: str, allowed: set[str], required: set[str]) -> None:
        if not isinstance(table, dict):
            raise self.fail(where or "<top>", f"must be a table, got {type(table).__name__}")
        for k in table:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = f" (did you mean '{near[0]}'?)" if near else ""
                raise self.fail(f"{where}.{k}" if where else k, f"unknown field{hint}")
        for k in sorted(required - set(table)):
            raise self.fail(f"{where}.{k}" if where else k, "missing")

    def number(self, v: Any, where: str, lo: float | None = None, hi: float | None = None, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(where, f"must be a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.fail(where, f"must be > 0, got {v!r}")
        if lo is not None and v < lo:
            raise self.fail(where, f"must be >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise self.fail(where, f"must be <= {hi}, got {v!r}")
        return float(v)

    def vector(self, v: Any, where: str, n: int, positive: bool = False) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(where, f"must be a list of {n} numbers, got {v!r}")
        return tuple(self.number(x, f"{where}[{i}]", positive=positive) for i, x in enumerate(v))

    def range(self, v: Any, where: str) -> tuple[float, float]:
        lo, hi = self.vector(v, where, 2)
        if lo > hi:
            raise self.fail(where, f"range must be [low, high], got {v!r}")
        return lo, hi

    def text(self, v: Any, where: str) -> str:
        if not isinstance(v, str) or not v.strip():
            raise self.fail(where, f"must be a non-empty string, got {v!r}")
        return v

    def choice(self, v: Any, where: str, options: tuple[str, ...], prefix_ok: str | None = None) -> str:
        v = self.text(v, where)
        if v in options or (prefix_ok and v.startswith(prefix_ok)):
            return v
        near = difflib.get_close_matches(v, options, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        raise self.fail(where, f"unknown value {v!r}{hint}; choose from {', '.join(options)}")


def _footprint(m: ModuleSpec) -> list[tuple[float, float, float, float, float]]:
    # Each busbar as (cx, cy, half_along, half_across, yaw) for the overlap test.
    return [(cx, cy, m.busbar_m[0] / 2, m.busbar_m[1] / 2, math.radians(m.yaw_deg)) for cx, cy in m.terminal_centers_xy()]


def _rects_overlap(a, b) -> bool:
    # Separating-axis test for two oriented rectangles.
    def corners(r):
        cx, cy, hx, hy, yaw = r
        c, s = math.cos(yaw), math.sin(yaw)
        return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]

    pa, pb = corners(a), corners(b)
    for r in (a, b):
        for ang in (r[4], r[4] + math.pi / 2):
            ax = (math.cos(ang), math.sin(ang))
            da = [p[0] * ax[0] + p[1] * ax[1] for p in pa]
            db = [p[0] * ax[0] + p[1] * ax[1] for p in pb]
            if max(da) <= min(db) or max(db) <= min(da):
                return False
    return True


def parse(data: dict, source: str) -> WorkcellSpec:
    """Return the validated spec of a parsed TOML document; raise WorkcellError naming the field."""
    c = _Checker(source)
    c.keys(data, "", _TOP, _TOP_REQUIRED)
    task = data["task"]
    c.keys(task, "task", _TASK, _TASK_REQUIRED)
    mods = data["module"]
    if not isinstance(mods, list) or not mods:
        raise c.fail("module", "must be one or more [[module]] tables")
    modules = []
    for i, m in enumerate(mods):
        w = f"module[{i}]"
        c.keys(m, w, _MODULE, _MODULE_REQUIRED)
        busbar = tuple(x / 1000 for x in c.vector(m["busbar_mm"], f"{w}.busbar_mm", 3, positive=True))
        sep = c.number(m["separation_mm"], f"{w}.separation_mm", positive=True) / 1000
        if sep <= busbar[0]:
            raise c.fail(f"{w}.separation_mm", f"separation {sep * 1000:g} mm must exceed the busbar width {busbar[0] * 1000:g} mm along the axis (the busbars would overlap)")
        spec = ModuleSpec(
            center_m=tuple(x / 1000 for x in c.vector(m["center_mm"], f"{w}.center_mm", 2)),
            yaw_deg=c.number(m.get("yaw_deg", 0.0), f"{w}.yaw_deg", -360, 360),
            separation_m=sep,
            busbar_m=busbar,
            height_m=c.number(m["height_mm"], f"{w}.height_mm", positive=True) / 1000,
        )
        if spec.height_m <= busbar[2]:
            raise c.fail(f"{w}.height_mm", f"busbar top {spec.height_m * 1000:g} mm must be above the busbar height {busbar[2] * 1000:g} mm")
        modules.append(spec)
    for i in range(len(modules)):
        for j in range(i + 1, len(modules)):
            if any(_rects_overlap(a, b) for a in _footprint(modules[i]) for b in _footprint(modules[j])):
                raise c.fail(f"module[{j}].center_mm", f"busbars overlap those of module[{i}]")
    layout = None
    if "layout" in data:
        lay = data["layout"]
        c.keys(lay, "layout", _LAYOUT, _LAYOUT)
        layout = LayoutSpec(
            x_m=tuple(x / 1000 for x in c.range(lay["x_mm"], "layout.x_mm")),
            y_m=tuple(x / 1000 for x in c.range(lay["y_mm"], "layout.y_mm")),
            yaw_deg=c.range(lay["yaw_deg"], "layout.yaw_deg"),
        )
    max_steps = data["max_steps"]
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise c.fail("max_steps", f"must be an integer >= 1, got {max_steps!r}")
    return WorkcellSpec(
        name=c.text(data["name"], "name"),
        description=c.text(data["description"], "description"),
        condition=c.text(data.get("condition", "custom"), "condition"),
        instruction=c.text(data["instruction"], "instruction"),
        payload=c.choice(data["payload"], "payload", PAYLOADS),
        policy=c.choice(data.get("policy", "scripted"), "policy", POLICIES, prefix_ok="openvla:"),
        max_steps=max_steps,
        pick_m=tuple(x / 1000 for x in c.vector(task["pick_mm"], "task.pick_mm", 2)),
        place_m=tuple(x / 1000 for x in c.vector(task["place_mm"], "task.place_mm", 2)),
        place_radius_m=c.number(task["place_radius_mm"], "task.place_radius_mm", positive=True) / 1000,
        pick_jitter_m=c.number(task.get("pick_jitter_mm", 0.0), "task.pick_jitter_mm", lo=0) / 1000,
        modules=tuple(modules),
        layout=layout,
        source=source,
    )


# -- lookup -------------------------------------------------------------------------------------

DEFAULT_WORKCELL = "frontier_bench"


def _builtin_dir():
    return workcells_dir()


def builtin_names() -> list[str]:
    """Return the names of the built-in workcells, sorted."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | Path) -> WorkcellSpec:
    """Return the workcell named (built-in) or at a path; raise WorkcellError with a suggestion."""
    s = str(name_or_path)
    if s in builtin_names():
        res = _builtin_dir() / f"{s}.toml"
        text, source = res.read_text(), f"{s}.toml (built-in)"
    else:
        p = Path(s).expanduser()
        if not p.exists():
            near = difflib.get_close_matches(s, builtin_names(), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else "; `twoterm workcells` lists the built-in ones"
            raise WorkcellError(f"unknown workcell {s!r}: neither a built-in name nor a file{hint}")
        try:
            text = p.read_text()
        except OSError as exc:
            raise WorkcellError(f"{p}: cannot read: {exc.strerror}") from None
        source = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorkcellError(f"{source}: not valid TOML: {exc}") from None
    spec = parse(data, source)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    return WorkcellSpec(**{**spec.__dict__, "digest": digest})
