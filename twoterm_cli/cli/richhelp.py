"""Typer's help drawing without the two Rich modules twoterm's help never draws.

Typer draws every ``--help`` and every usage error with ``typer.rich_utils``,
and that module imports ``rich.markdown`` (markdown-it, for help written in
Markdown) and ``rich.traceback`` (Pygments, for pretty tracebacks) at its top:
without them ``twoterm --help`` took 0.111 s instead of 0.158 s (medians of 31
runs on a quiet host, benchmarks/light_commands.py).
twoterm writes its help in Rich markup (Typer's default ``rich_markup_mode``)
and turns Typer's pretty tracebacks off (``pretty_exceptions_enable=False``;
cli/helptext.py prints an error itself), so neither class is ever drawn.

:func:`install` puts a finder on ``sys.meta_path`` that sees only
``typer.rich_utils``: while that one module runs, ``rich.markdown`` and
``rich.traceback`` are stand-in modules whose ``Markdown`` and ``Traceback``
import the real class the first time they are called or asked for an
attribute (so ``Markdown(text)`` is a real ``rich.markdown.Markdown``). The
stand-ins are gone from ``sys.modules`` once it has run; a later
``import rich.markdown`` is the real module. Should a Typer release need more
of those modules at import than the two names (typer is pinned <0.30), the
module is run again with the real ones: slower, never wrong.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import sys
import types

TARGET = "typer.rich_utils"
#: module -> the names typer.rich_utils takes from it at import.
DEFERRED = {"rich.markdown": ("Markdown",), "rich.traceback": ("Traceback",)}


class _Deferring(type):
    """The stand-in's metaclass: an attribute not on the stand-in (``Traceback.from_exception``) is the real class's."""

    def __getattr__(cls, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(cls.real(), name)


def stand_in(module: str, name: str) -> type:
    """A class named ``name`` that makes a ``module.name`` when called and forwards attributes to it."""

    def real():
        return getattr(importlib.import_module(module), name)

    def __new__(cls, *args, **kwargs):
        return real()(*args, **kwargs)  # not a stand-in instance, so Python does not call __init__ again

    return _Deferring(name, (), {"__new__": __new__, "real": staticmethod(real), "__module__": module,
                                 "__doc__": f"{module}.{name}, imported the first time it is used."})


class _Loader:  # a loader by its two methods (importlib.abc alone costs 10 ms to import)
    """Runs typer.rich_utils with the stand-ins in place, then takes them away."""

    def __init__(self, real):
        self.real = real

    def create_module(self, spec):
        return self.real.create_module(spec)

    def exec_module(self, module) -> None:
        placed = {}
        for name, attrs in DEFERRED.items():
            if name not in sys.modules:  # already imported for real: nothing to save
                m = types.ModuleType(name, "stand-in while typer.rich_utils is imported (twoterm_cli/cli/richhelp.py)")
                for attr in attrs:
                    setattr(m, attr, stand_in(name, attr))
                placed[name] = sys.modules[name] = m
        try:
            self.real.exec_module(module)
        except Exception:
            _take_away(placed)
            self.real.exec_module(module)  # with the real modules (a Typer that needs more of them)
        else:
            _take_away(placed)

    def __getattr__(self, name):  # get_source, get_filename, ...: the real loader's (tracebacks, inspect)
        return getattr(self.real, name)


def _take_away(placed: dict) -> None:
    for name, m in placed.items():
        if sys.modules.get(name) is m:
            del sys.modules[name]


class _Finder:  # a meta path finder by its method
    """Finds typer.rich_utils as Python would and hands it to :class:`_Loader`; leaves every other import alone."""

    def find_spec(self, fullname, path, target=None):
        if fullname != TARGET:
            return None
        sys.meta_path.remove(self)  # one import to see: every later one goes past without this call
        spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _Loader(spec.loader)
        return spec


def install() -> None:
    """Defer the two modules for the one import of typer.rich_utils; nothing to do once it is imported."""
    if TARGET in sys.modules or any(isinstance(f, _Finder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Finder())
