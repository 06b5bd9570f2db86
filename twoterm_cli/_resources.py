"""Where the built-in workcell files and the migrations are, installed or in a source checkout."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def _package_or_checkout(package: str, folder: str):
    # An installed twoterm (wheel or editable) maps workcells/ and migrations/
    # into the package; a source checkout run without installing has them
    # beside twoterm_cli/.
    try:
        return resources.files(package)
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
    return resources.files("twoterm_cli.protocols")


def policy_checkpoints_dir():
    """Return the folder of the policy checkpoints shipped inside the package (a Traversable)."""
    return resources.files("twoterm_cli.policies").joinpath("checkpoints")
