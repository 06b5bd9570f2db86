"""The layers import only downward, no module import circle exists, and the filter core loads no simulator."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "twoterm_cli"
#: The public facade: a layer above every twoterm_cli layer; it only re-exports.
FACADE = PKG.parent / "twoterm"

#: The layers, lowest first (docs/architecture.md). A module may import its own
#: layer and any lower one; the first component of its name picks its layer.
LAYERS = [
    ("__init__", "errors", "control", "seeds", "_resources", "arms", "protocols"),  # foundation: plain data and constants
    ("filter",),  # the pure-numpy core
    ("providers",),  # geometry providers; mjc: MuJoCo C functions for compiled loops
    ("workcells",),  # MJCF builders, the robosuite environment, the lean stepper
    ("policies",),
    ("rollout",),  # the rollout loop
    ("store",),
    ("running",),  # envs: the episode as a Gymnasium env; an arm's filter as a wrapper
    ("results",),  # video: stored episodes re-simulated, checked and rendered; episode_view: one stored episode's summary and plot
    ("cli", "__main__"),
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Return the twoterm_cli modules a file imports anywhere (top level or inside functions)."""
    mod = _module_name(path)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("twoterm_cli")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("twoterm_cli"):
                continue
            out.add(target)
            for a in node.names:  # "from . import db" imports the module twoterm_cli.cli.db
                sub = f"{target}.{a.name}"
                if (PKG.parent / sub.replace(".", "/")).with_suffix(".py").exists() or (PKG.parent / sub.replace(".", "/")).is_dir():
                    out.add(sub)
    return out


def _graph():
    return {_module_name(p): _imports(p) for p in PKG.rglob("*.py")}


def _layer(mod: str) -> int:
    parts = mod.split(".")
    key = parts[1] if len(parts) > 1 else "__init__"
    assert key in LAYER, f"{mod} is in no layer: add it to LAYERS and docs/architecture.md"
    return LAYER[key]


def test_every_import_goes_downward():
    bad = [f"{m} (layer {_layer(m)}) imports {t} (layer {_layer(t)})"
           for m, targets in _graph().items() for t in targets if _layer(t) > _layer(m)]
    assert not bad, "\n".join(bad)


def test_no_import_circle():
    graph = _graph()
    # Package __init__ files re-export their own modules; an edge into a package means its __init__.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if t == m or t.startswith(m + "."):
                continue  # a package importing its own submodules is not a circle
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                if not any(c.startswith(t + ".") or t.startswith(c + ".") for c in cycle[:-1] if c != t):
                    pytest.fail("import circle: " + " -> ".join(cycle))
            elif state.get(t) is None and t in graph:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_filter_core_loads_no_simulator():
    code = ("import sys, twoterm_cli.filter, twoterm_cli.providers.sensing, twoterm_cli.arms;"
            "bad = [m for m in ('mujoco', 'robosuite', 'torch') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def _top_level_imports(path: Path) -> set[str]:
    """Return the top-level package names a file imports anywhere."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_facade_sits_above_every_layer():
    # twoterm re-exports twoterm_cli's stable names; nothing in twoterm_cli may
    # depend on it, or the facade would become a layer in the middle.
    assert (FACADE / "__init__.py").exists()
    up = sorted(str(p.relative_to(PKG.parent)) for p in PKG.rglob("*.py") if "twoterm" in _top_level_imports(p))
    assert not up, f"twoterm_cli modules import the twoterm facade: {up}"
    for p in FACADE.rglob("*.py"):
        ours = {m for m in _top_level_imports(p) if m.startswith("twoterm")}
        assert ours <= {"twoterm", "twoterm_cli"}, f"{p.name} imports {ours}"


def test_facade_exports_exist_and_load_no_robosuite():
    code = ("import sys, twoterm; missing = [n for n in twoterm.__all__ if not hasattr(twoterm, n)];"
            "bad = [m for m in ('robosuite', 'torch', 'gymnasium') if m in sys.modules];"
            "print(missing, bad); sys.exit(bool(missing or bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
