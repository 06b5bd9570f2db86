"""Workcell files: TOML in millimetres, validated into frozen specs in metres.

A workcell file names the carried payload, the default policy and
instruction, the pick and place locations, one or more battery modules, and
optionally a per-episode layout range (the held-out condition). Loading never
imports the simulator, so listing and validating workcells is instant.
"""

from __future__ import annotations

import math
import pickle
import stat
import zipfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError, suggest
from .._resources import workcells_dir
from .payloads import PAYLOAD_KINDS

PAYLOADS = tuple(PAYLOAD_KINDS)

#: The bench (robosuite's table): its top's half-size in metres, x away from
#: the robot, y to its left, origin at the centre of the top.
BENCH_HALF_M = (0.50, 0.60)
#: Where the robot's base stands in bench coordinates, and how far from it
#: (horizontally) the Panda can usefully place the payload.
ROBOT_BASE_M = (-0.56, 0.0)
REACH_M = 0.80
#: Largest values a workcell may ask for (millimetres or steps), beyond which
#: nothing the simulation does means anything.
LIMITS = {"separation_mm": 400.0, "busbar_mm": 100.0, "height_mm": 400.0, "place_radius_mm": 300.0,
          "pick_jitter_mm": 100.0, "max_steps": 5000, "layout_mm": 300.0, "text": 2000}
#: A workcell file is small; anything larger (or endless, as /dev/zero) is refused unread.
MAX_FILE_BYTES = 1 << 20


class WorkcellError(InputError):
    """A workcell file is missing, unreadable or invalid; the message names the file and field."""


@dataclass(frozen=True)
class ModuleSpec:
    """One battery module: a case with two busbars of opposite polarity on top. Metres, degrees."""

    center_m: tuple[float, float]  # on the bench, relative to the bench centre
    yaw_deg: float  # terminal axis angle from the bench x axis
    separation_m: float  # 2s: the gap between the busbars' facing surfaces along the terminal axis
    busbar_m: tuple[float, float, float]  # full size: along the axis, across it, height
    height_m: float  # busbar top above the bench

    @property
    def half_separation_m(self) -> float:
        """Return s: half the gap between the facing surfaces (the span condition's s)."""
        return 0.5 * self.separation_m

    @property
    def centre_offset_m(self) -> float:
        """Return the distance from the module centre to each busbar's centre along the axis."""
        return self.half_separation_m + 0.5 * self.busbar_m[0]

    def terminal_centers_xy(self) -> list[tuple[float, float]]:
        """Return the two busbar centres on the bench (metres, bench frame)."""
        cx, cy = self.center_m
        yaw = math.radians(self.yaw_deg)
        r = self.centre_offset_m
        dx, dy = math.cos(yaw) * r, math.sin(yaw) * r
        return [(cx - dx, cy - dy), (cx + dx, cy + dy)]

    def to_data(self) -> dict:
        return {"center_m": list(self.center_m), "yaw_deg": self.yaw_deg, "separation_m": self.separation_m,
                "busbar_m": list(self.busbar_m), "height_m": self.height_m}


@dataclass(frozen=True)
class LayoutSpec:
    """Per-episode module pose offsets, sampled uniformly from the episode seed (held-out layout)."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    yaw_deg: tuple[float, float]


#: ``[libero] init_state = "per_seed"``: episode seed s starts from the suite's init state s mod N (N: the
#: task's count, 50), as openvla's LIBERO evaluation runs episode k from init state k.
PER_SEED = "per_seed"
#: The init state a ``per_seed`` workcell's scene facts are read from: the pick and place spots, and so the
#: module placement derived from them, stay where this one has them while the objects' starts vary per seed.
REFERENCE_INIT_STATE = 0


@dataclass(frozen=True)
class LiberoSpec:
    """A LIBERO task the workcell's modules are added to (``[libero]``; docs/workcells.md).

    ``versions`` are the installed versions of the packages that decide the
    scene (rpent-libero, its assets, bddl, robosuite, mujoco) when the file
    was read: part of the workcell's content, so an arm's identity names the
    LIBERO build its episodes came from.
    """

    suite: str
    task: str  # the task's name in LIBERO's task map
    task_index: int  # its index in the suite's default order
    init_state: int | str  # the init state every episode starts from, or PER_SEED (seed s: s mod N)
    versions: tuple[tuple[str, str], ...] = ()
    replaces: tuple[str, ...] = ()  # distractors the modules replace: taken out of the scene (the paper's method)

    @property
    def reference_init_state(self) -> int:
        """Return the init state the scene facts (pick, place, module placement) come from."""
        return REFERENCE_INIT_STATE if self.init_state == PER_SEED else int(self.init_state)

    def init_index(self, seed: int, count: int) -> int:
        """Return the init state episode ``seed`` starts from, of the task's ``count``."""
        return int(seed) % count if self.init_state == PER_SEED else int(self.init_state)

    def facts(self):
        """Return the scene's facts (:class:`~.libero_tasks.SceneFacts`) at the reference init state, from LIBERO's files."""
        from . import libero_tasks as ls

        return ls.scene_facts(ls.resolve_task(self.suite, self.task), self.reference_init_state)

    def to_data(self) -> dict:
        return {"source": "libero", "suite": self.suite, "task": self.task, "task_index": self.task_index,
                "init_state": self.init_state, "versions": dict(self.versions), "replaces": list(self.replaces)}


@dataclass(frozen=True)
class WorkcellSpec:
    """A validated workcell (home-built, or a LIBERO task's scene when ``libero`` is set)."""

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
    digest: str = field(default="", compare=False)  # of to_data(): the content, not the file's bytes or path
    libero: LiberoSpec | None = None  # of to_data(): the content, not the file's bytes or path

    def to_data(self) -> dict:
        """Return the resolved content as plain data in SI units: what decides an episode.

        The description and the source path are left out: they are labels.
        This is what an arm stores and what its identity covers.
        """
        out = {
            "name": self.name, "condition": self.condition, "instruction": self.instruction, "payload": self.payload,
            "policy": self.policy, "max_steps": self.max_steps, "pick_m": list(self.pick_m), "place_m": list(self.place_m),
            "place_radius_m": self.place_radius_m, "pick_jitter_m": self.pick_jitter_m,
            "modules": [m.to_data() for m in self.modules], "layout": None,
        }
        if self.layout is not None:
            out["layout"] = {"x_m": list(self.layout.x_m), "y_m": list(self.layout.y_m), "yaw_deg": list(self.layout.yaw_deg)}
        if self.libero is not None:
            out["libero"] = self.libero.to_data()  # absent for home-built workcells: their content is unchanged
        return out

    @classmethod
    def from_data(cls, data: dict, source: str = "stored arm", description: str = "") -> "WorkcellSpec":
        """Return the spec stored by :meth:`to_data` (as an arm holds it)."""
        lay, lib = data.get("layout"), data.get("libero")
        spec = cls(
            name=data["name"], description=description, condition=data["condition"], instruction=data["instruction"],
            payload=data["payload"], policy=data["policy"], max_steps=int(data["max_steps"]),
            pick_m=tuple(data["pick_m"]), place_m=tuple(data["place_m"]), place_radius_m=float(data["place_radius_m"]),
            pick_jitter_m=float(data["pick_jitter_m"]),
            modules=tuple(ModuleSpec(tuple(m["center_m"]), float(m["yaw_deg"]), float(m["separation_m"]),
                                     tuple(m["busbar_m"]), float(m["height_m"])) for m in data["modules"]),
            layout=None if lay is None else LayoutSpec(tuple(lay["x_m"]), tuple(lay["y_m"]), tuple(lay["yaw_deg"])),
            source=source,
            libero=None if lib is None else LiberoSpec(lib["suite"], lib["task"], int(lib["task_index"]),
                                                      PER_SEED if lib["init_state"] == PER_SEED else int(lib["init_state"]),
                                                      tuple(sorted(lib["versions"].items())), tuple(lib.get("replaces", ()))),
        )
        return spec.with_digest()

    def robot_base_m(self) -> tuple[float, float]:
        """Return where the robot's base stands in this workcell's frame (the LIBERO scene's, or the bench's)."""
        return tuple(self.libero.facts().robot_base_xy) if self.libero is not None else ROBOT_BASE_M

    def with_digest(self) -> "WorkcellSpec":
        """Return this spec with ``digest`` set from its content."""
        from ..arms import digest

        return WorkcellSpec(**{**self.__dict__, "digest": digest(self.to_data(), 16)})

    def describe(self) -> dict[str, Any]:
        """Return the resolved parameters in the file's own units (mm, degrees)."""
        mm = lambda v: [round(x * 1000, 3) for x in v]  # noqa: E731
        out: dict[str, Any] = {
            "name": self.name, "description": self.description, "condition": self.condition,
            "instruction": self.instruction, "payload": self.payload, "policy": self.policy,
            "max_steps": self.max_steps, "source": self.source, "digest": self.digest,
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
        if self.libero:
            out["libero"] = self.libero.to_data()
        return out


# -- validation ---------------------------------------------------------------------------------

_TOP = {"name", "description", "condition", "instruction", "payload", "policy", "max_steps", "task", "module", "layout"}
_TOP_REQUIRED = {"name", "description", "instruction", "payload", "max_steps", "task", "module"}
_TASK = {"pick_mm", "place_mm", "place_radius_mm", "pick_jitter_mm"}
_TASK_REQUIRED = {"pick_mm", "place_mm", "place_radius_mm"}
_MODULE = {"center_mm", "yaw_deg", "separation_mm", "busbar_mm", "height_mm"}
_MODULE_REQUIRED = {"center_mm", "separation_mm", "busbar_mm", "height_mm"}
_LAYOUT = {"x_mm", "y_mm", "yaw_deg"}


class _Bad(Exception):
    """One field's problem, already recorded; the caller skips what depended on it."""


class _Checker:
    """Collects every problem of a file, so one run reports them all."""

    def __init__(self, source: str):
        self.source = source
        self.problems: list[str] = []

    def fail(self, where: str, msg: str) -> _Bad:
        self.problems.append(f"field '{where}': {msg}")
        return _Bad()

    def keys(self, table: Any, where: str, allowed: set[str], required: set[str]) -> bool:
        if not isinstance(table, dict):
            self.fail(where or "<top>", f"must be a table, got {type(table).__name__}")
            return False
        for k in table:
            if k not in allowed:
                self.fail(f"{where}.{k}" if where else k, f"unknown field{suggest(k, allowed)}")
        for k in sorted(required - set(table)):
            self.fail(f"{where}.{k}" if where else k, "missing")
        return True

    def field(self, fn, *args, **kw):
        """Run one check; return its value, or None if it failed (the problem is recorded)."""
        try:
            return fn(*args, **kw)
        except _Bad:
            return None

    def number(self, v: Any, where: str, lo: float | None = None, hi: float | None = None, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(where, f"must be a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.fail(where, f"must be > 0, got {v!r}")
        if lo is not None and v < lo:
            raise self.fail(where, f"must be >= {lo:g}, got {v!r}")
        if hi is not None and v > hi:
            raise self.fail(where, f"must be <= {hi:g}, got {v!r}")
        return float(v)

    def vector(self, v: Any, where: str, n: int, positive: bool = False, lo=None, hi=None) -> tuple[float, ...]:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(where, f"must be a list of {n} numbers, got {v!r}")
        out = [self.field(self.number, x, f"{where}[{i}]", positive=positive, lo=lo, hi=hi) for i, x in enumerate(v)]
        if any(x is None for x in out):
            raise _Bad()
        return tuple(out)

    def range(self, v: Any, where: str, lo=None, hi=None) -> tuple[float, float]:
        a, b = self.vector(v, where, 2, lo=lo, hi=hi)
        if a > b:
            raise self.fail(where, f"range must be [low, high], got {v!r}")
        return a, b

    def text(self, v: Any, where: str) -> str:
        if not isinstance(v, str) or not v.strip():
            raise self.fail(where, f"must be a non-empty string, got {v!r}")
        if len(v) > LIMITS["text"]:
            raise self.fail(where, f"must be at most {LIMITS['text']} characters, got {len(v)}")
        return v

    def choice(self, v: Any, where: str, options: tuple[str, ...]) -> str:
        v = self.text(v, where)
        if v in options:
            return v
        raise self.fail(where, f"unknown value {v!r}{suggest(v, options)}; choose from {', '.join(options)}")

    def place_check(self, xy: tuple[float, float], where: str, what: str = "", reach: bool = True) -> bool:
        """Record a problem if bench point ``xy`` (metres) is off the bench (or, with ``reach``, out of the robot's reach)."""
        hx, hy = BENCH_HALF_M
        at = f"{what}{xy[0] * 1000:.0f}, {xy[1] * 1000:.0f} mm"
        if abs(xy[0]) > hx or abs(xy[1]) > hy:
            self.fail(where, f"{at} is off the bench (x within +-{hx * 1000:g}, y within +-{hy * 1000:g} mm)")
            return False
        d = math.dist(xy, ROBOT_BASE_M)
        if reach and d > REACH_M:
            self.fail(where, f"{at} is {d * 1000:.0f} mm from the robot's base, beyond its reach ({REACH_M * 1000:g} mm)")
            return False
        return True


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


def _module(c: _Checker, m: Any, w: str) -> ModuleSpec | None:
    if not c.keys(m, w, _MODULE, _MODULE_REQUIRED):
        return None
    lim = LIMITS
    busbar = c.field(c.vector, m.get("busbar_mm"), f"{w}.busbar_mm", 3, positive=True, hi=lim["busbar_mm"]) if "busbar_mm" in m else None
    sep = c.field(c.number, m.get("separation_mm"), f"{w}.separation_mm", positive=True, hi=lim["separation_mm"]) if "separation_mm" in m else None
    center = c.field(c.vector, m.get("center_mm"), f"{w}.center_mm", 2) if "center_mm" in m else None
    yaw = c.field(c.number, m.get("yaw_deg", 0.0), f"{w}.yaw_deg", -360, 360)
    height = c.field(c.number, m.get("height_mm"), f"{w}.height_mm", positive=True, hi=lim["height_mm"]) if "height_mm" in m else None
    if busbar is not None and height is not None and height <= busbar[2]:
        c.fail(f"{w}.height_mm", f"busbar top {height:g} mm must be above the busbar's own height {busbar[2]:g} mm")
        height = None
    if None in (busbar, sep, center, yaw, height):
        return None
    spec = ModuleSpec(center_m=(center[0] / 1000, center[1] / 1000), yaw_deg=yaw, separation_m=sep / 1000,
                      busbar_m=tuple(x / 1000 for x in busbar), height_m=height / 1000)
    if not all(c.place_check(xy, f"{w}.center_mm", f"busbar {j} at ", reach=False) for j, xy in enumerate(spec.terminal_centers_xy())):
        return None
    return spec


_LIBERO_TOP = {"name", "description", "condition", "instruction", "policy", "max_steps", "libero", "module", "layout"}
_LIBERO_TOP_REQUIRED = {"name", "description", "max_steps", "libero", "module"}
_LIBERO = {"suite", "task", "init_state", "replaces"}
_LIBERO_REQUIRED = {"suite", "task"}
#: A LIBERO task's goal is LIBERO's own predicate (``_check_success``); this
#: radius only draws the goal object's spot in the top view.
LIBERO_PLACE_RADIUS_M = 0.05


def _parse_libero(data: dict, source: str) -> WorkcellSpec:
    """Return the validated spec of a workcell on a LIBERO task's scene (a ``[libero]`` table)."""
    from . import libero_tasks as ls

    c = _Checker(source)
    if c.keys(data, "", _LIBERO_TOP, _LIBERO_TOP_REQUIRED):
        for k in ("payload", "task"):
            if k in data:
                c.problems[:] = [p for p in c.problems if not p.startswith(f"field '{k}': unknown field")]
                c.fail(k, "not allowed with [libero]: the payload and its pick and place come from the LIBERO task")
    g = data.get
    name = c.field(c.text, g("name"), "name") if "name" in data else None
    description = c.field(c.text, g("description"), "description") if "description" in data else None
    condition = c.field(c.text, g("condition", "custom"), "condition")
    policy = c.field(c.text, g("policy", "scripted"), "policy")
    max_steps = _max_steps(c, data)
    task = facts = lib = None
    table = g("libero")
    if "libero" in data and c.keys(table, "libero", _LIBERO, _LIBERO_REQUIRED) and {"suite", "task"} <= set(table):
        suite = c.field(c.choice, table["suite"], "libero.suite", ls.SUITES)
        raw = table["task"]
        if suite is not None and not (isinstance(raw, str) or (isinstance(raw, int) and not isinstance(raw, bool))):
            c.fail("libero.task", f"must be a task name or an index, got {raw!r}")
        elif suite is not None:
            try:
                task = ls.resolve_task(suite, raw)
            except ls.LiberoUnavailable as exc:
                c.fail("libero", str(exc))
            except ValueError as exc:
                c.fail("libero.task", str(exc))
        init = table.get("init_state", 0)
        if init != PER_SEED and (isinstance(init, bool) or not isinstance(init, int)):
            hint = suggest(init, (PER_SEED,)) if isinstance(init, str) else ""
            c.fail("libero.init_state", f'must be an integer index or "{PER_SEED}" (seed s starts from init state '
                                        f"s mod N), got {init!r}{hint}")
            task = None
        if task is not None:
            ref = REFERENCE_INIT_STATE if init == PER_SEED else init
            try:
                ls.check_init_state(task, ref)
                facts = ls.scene_facts(task, ref)
            except ValueError as exc:
                c.fail("libero.init_state" if "init state" in str(exc) else "libero.task", str(exc))
            except (OSError, KeyError, zipfile.BadZipFile, pickle.UnpicklingError) as exc:
                c.fail("libero.task", f"cannot read the task's files: {exc}")
        replaces = table.get("replaces", [])
        if not isinstance(replaces, list) or not all(isinstance(r, str) for r in replaces):
            c.fail("libero.replaces", f"must be a list of object names, got {replaces!r}")
            facts = None
        elif facts is not None:
            for r in replaces:
                if r in (facts.payload, facts.goal):
                    c.fail("libero.replaces", f"{r!r} is the task's own object; only distractors can be replaced")
                elif r not in facts.objects:
                    c.fail("libero.replaces", f"no movable object {r!r} in the scene{suggest(r, facts.objects)}; "
                                              f"it has {', '.join(facts.objects)}")
        if facts is not None:
            lib = LiberoSpec(task.suite, task.name, task.index, init, tuple(sorted(ls.versions().items())),
                             tuple(replaces))
    instruction = c.field(c.text, g("instruction"), "instruction") if "instruction" in data else (
        task.language if task is not None else None)
    modules, layout = _modules_and_layout(c, data)
    if c.problems:
        raise WorkcellError(_summary(source, c.problems))
    return WorkcellSpec(
        name=name, description=description, condition=condition, instruction=instruction, payload=facts.payload,
        policy=policy, max_steps=max_steps, pick_m=facts.pick_xy, place_m=facts.place_xy,
        place_radius_m=LIBERO_PLACE_RADIUS_M, pick_jitter_m=0.0, modules=tuple(modules), layout=layout, source=source,
        libero=lib,
    ).with_digest()


def _max_steps(c: _Checker, data: dict) -> int | None:
    if "max_steps" not in data:
        return None
    ms = data["max_steps"]
    if isinstance(ms, bool) or not isinstance(ms, int) or not 1 <= ms <= LIMITS["max_steps"]:
        c.fail("max_steps", f"must be an integer in 1..{LIMITS['max_steps']}, got {ms!r}")
        return None
    return ms


def _modules_and_layout(c: _Checker, data: dict) -> tuple[list[ModuleSpec], LayoutSpec | None]:
    """Return the file's valid modules and its [layout] (problems recorded)."""
    modules: list[ModuleSpec] = []
    if "module" in data:
        mods = data["module"]
        if not isinstance(mods, list) or not mods:
            c.fail("module", "must be one or more [[module]] tables")
        else:
            modules = _modules(c, mods)
    return modules, (_layout(c, data["layout"]) if "layout" in data else None)


def _modules(c: _Checker, mods: list) -> list[ModuleSpec]:
    """Return the valid [[module]] tables as specs; record each bad field and overlapping busbars."""
    modules = []
    for i, m in enumerate(mods):
        spec = _module(c, m, f"module[{i}]")
        if spec is not None:
            modules.append((i, spec))
    for a in range(len(modules)):
        for b in range(a + 1, len(modules)):
            (i, ma), (j, mb) = modules[a], modules[b]
            if any(_rects_overlap(x, y) for x in _footprint(ma) for y in _footprint(mb)):
                c.fail(f"module[{j}].center_mm", f"busbars overlap those of module[{i}]")
    return [m for _, m in modules]


def _layout(c: _Checker, lay: Any) -> LayoutSpec | None:
    """Return the [layout] table's per-episode offset ranges, or None (problems recorded)."""
    if not c.keys(lay, "layout", _LAYOUT, _LAYOUT):
        return None
    lm = LIMITS["layout_mm"]
    x = c.field(c.range, lay.get("x_mm"), "layout.x_mm", -lm, lm) if "x_mm" in lay else None
    y = c.field(c.range, lay.get("y_mm"), "layout.y_mm", -lm, lm) if "y_mm" in lay else None
    yaw = c.field(c.range, lay.get("yaw_deg"), "layout.yaw_deg", -180, 180) if "yaw_deg" in lay else None
    if None in (x, y, yaw):
        return None
    return LayoutSpec(x_m=(x[0] / 1000, x[1] / 1000), y_m=(y[0] / 1000, y[1] / 1000), yaw_deg=yaw)


def parse(data: dict, source: str) -> WorkcellSpec:
    """Return the validated spec of a parsed TOML document; raise WorkcellError naming every bad field."""
    if isinstance(data, dict) and "libero" in data:
        return _parse_libero(data, source)
    c = _Checker(source)
    c.keys(data, "", _TOP, _TOP_REQUIRED)
    g = data.get
    name = c.field(c.text, g("name"), "name") if "name" in data else None
    description = c.field(c.text, g("description"), "description") if "description" in data else None
    condition = c.field(c.text, g("condition", "custom"), "condition")
    instruction = c.field(c.text, g("instruction"), "instruction") if "instruction" in data else None
    payload = c.field(c.choice, g("payload"), "payload", PAYLOADS) if "payload" in data else None
    # The name's meaning is the policy registry's (a layer above); experiments check it against that.
    policy = c.field(c.text, g("policy", "scripted"), "policy")
    max_steps = _max_steps(c, data)
    pick = place = radius = jitter = None
    task = g("task")
    if "task" in data and c.keys(task, "task", _TASK, _TASK_REQUIRED):
        if "pick_mm" in task:
            pick = c.field(c.vector, task["pick_mm"], "task.pick_mm", 2)
        if "place_mm" in task:
            place = c.field(c.vector, task["place_mm"], "task.place_mm", 2)
        if "place_radius_mm" in task:
            radius = c.field(c.number, task["place_radius_mm"], "task.place_radius_mm", positive=True, hi=LIMITS["place_radius_mm"])
        jitter = c.field(c.number, task.get("pick_jitter_mm", 0.0), "task.pick_jitter_mm", lo=0, hi=LIMITS["pick_jitter_mm"])
        for xy, where in ((pick, "task.pick_mm"), (place, "task.place_mm")):
            if xy is not None and not c.place_check((xy[0] / 1000, xy[1] / 1000), where):
                pick, place = (None, place) if where == "task.pick_mm" else (pick, None)
    modules, layout = _modules_and_layout(c, data)
    if c.problems:
        raise WorkcellError(_summary(source, c.problems))
    return WorkcellSpec(
        name=name, description=description, condition=condition, instruction=instruction, payload=payload,
        policy=policy, max_steps=max_steps, pick_m=(pick[0] / 1000, pick[1] / 1000),
        place_m=(place[0] / 1000, place[1] / 1000), place_radius_m=radius / 1000, pick_jitter_m=jitter / 1000,
        modules=tuple(modules), layout=layout, source=source,
    ).with_digest()


def _summary(source: str, problems: list[str]) -> str:
    if len(problems) == 1:
        return f"{source}: {problems[0]}"
    return f"{source}: {len(problems)} problems:\n" + "\n".join(f"  - {p}" for p in problems)


# -- lookup -------------------------------------------------------------------------------------

DEFAULT_WORKCELL = "frontier_bench"


def _builtin_dir():
    return workcells_dir()


def builtin_names() -> list[str]:
    """Return the names of the built-in workcells, sorted."""
    return sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def read_text(path: Path) -> str:
    """Return a workcell file's text; raise WorkcellError naming the file if it is not a small UTF-8 file."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise WorkcellError(f"{path}: cannot read a workcell from it: {kind}")
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise WorkcellError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise WorkcellError(f"{path}: larger than {MAX_FILE_BYTES >> 10} KiB; a workcell or study file is a short TOML text")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WorkcellError(f"{path}: not UTF-8 text (byte {exc.start}); save the workcell file as UTF-8") from None


#: No field of a workcell or study file nests deeper than a table of lists; deeper is refused before anything reads it.
MAX_NESTING = 16


def _deepest_line(text: str) -> str:
    """Return "line N (field 'k')" for the line whose brackets nest deepest, for a message."""
    import re

    best, where = 0, ""
    for i, line in enumerate(text.splitlines(), 1):
        depth = top = 0
        for ch in line:
            if ch in "[{":
                depth += 1
                top = max(top, depth)
            elif ch in "]}":
                depth -= 1
        if top > best:
            key = re.match(r"\s*([^=\[\]{}\s]+)\s*=", line)
            best, where = top, f"line {i}" + (f" (field {key.group(1)!r})" if key else "")
    return where or "the file"


def _too_deep(data: Any, limit: int) -> str | None:
    """Return the dotted field of the first value nested deeper than ``limit`` (None if none), without recursion."""
    stack = [(data, 0, "")]
    while stack:
        v, depth, where = stack.pop()
        if depth > limit:
            return where
        if isinstance(v, dict):
            stack.extend((x, depth + 1, f"{where}.{k}" if where else str(k)) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, depth + 1, f"{where}[{i}]") for i, x in enumerate(v))
    return None


def loads_toml(text: str, source: str, error: type[InputError]) -> dict:
    """Return the parsed TOML ``text`` of ``source``; raise ``error`` (one line naming the file) if it is not usable.

    Python's TOML parser recurses once per nesting level, so ``x = [[[...]]]``
    thousands deep ends in RecursionError: refused here as too deep, as is
    any value nested more than :data:`MAX_NESTING` levels (no field needs it,
    and the code that reads fields need not guard against it).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{source}: {_deepest_line(text)}: nested too deep to read (no field nests more than "
                    f"{MAX_NESTING} levels)") from None
    deep = _too_deep(data, MAX_NESTING)
    if deep is not None:
        raise error(f"{source}: {deep.split('[')[0]}: nested more than {MAX_NESTING} levels deep; no field nests that deep")
    return data


def load(name_or_path: str | Path) -> WorkcellSpec:
    """Return the workcell named (built-in) or at a path; raise WorkcellError with a suggestion."""
    s = str(name_or_path)
    if s in builtin_names():
        text, source = (_builtin_dir() / f"{s}.toml").read_text(encoding="utf-8"), f"{s}.toml (built-in)"
    else:
        p = Path(s).expanduser()
        if not s or not p.exists():
            hint = suggest(s, builtin_names()) or "; `twoterm workcells` lists the built-in ones"
            raise WorkcellError(f"unknown workcell {s!r}: neither a built-in name nor a file{hint}")
        text, source = read_text(p), str(p)
    return parse(loads_toml(text, source, WorkcellError), source)
