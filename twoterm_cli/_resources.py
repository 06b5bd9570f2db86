"""Where the built-in workcell files and the migrations are, installed or in a source checkout."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def _files(package: str):
    """The package's folder: a Path where it is one folder on disk (a wheel or an editable install), else a Traversable.

    importlib.resources.files gives the same folder, but importing it (with its zip reader) costs the
    light commands (`workcells show`, `sql`) about 10 ms of their 0.3 s; it stays for a package that is not
    one folder on disk (a zip import).
    """
    spec = importlib.util.find_spec(package)  # ModuleNotFoundError where the parent package is missing
    if spec is None:
        raise ModuleNotFoundError(f"No module named {package!r}", name=package)
    locations = list(spec.submodule_search_locations or ())
    if len(locations) == 1 and Path(locations[0]).is_dir():
        return Path(locations[0])
    from importlib import resources

    return resources.files(package)


def _package_or_checkout(package: str, folder: str):
    # An installed twoterm (wheel or editable) maps workcells/ and migrations/
    # into the package; a source checkout run without installing has them
    # beside twoterm_cli/.
    try:
        return _files(package)
    except ModuleNotFoundError:
        path = _ROOT / folder
        if path.is_dir():
            return path
        raise


def workcells_dir():
    """Return the folder (a Traversable) of the built-in workcell files."""
    return _package_or_checkout("twoterm_cli.builtin_workcells", "workcells")


def migrations_dir():
    """Return the folder of the Alembic migrations."""
    return _package_or_checkout("twoterm_cli.migrations", "migrations")


def protocols_dir():
    """Return the folder of the built-in study protocols."""
    return _files("twoterm_cli.protocols")


def policy_checkpoints_dir():
    """Return the folder of the policy checkpoints shipped inside the package (a Traversable)."""
    return _files("twoterm_cli.policies").joinpath("checkpoints")
