"""The policy registry: which policies exist, how each is named, checked, built and labelled.

A policy is named by a plain name (``scripted``, ``scripted_arc``) or by a
kind and a checkpoint path (``openvla:PATH``, ``bc:PATH``); a checkpoint kind
that ships checkpoints (``bc``) also takes its plain name, which means the
shipped checkpoint for the workcell's task (:mod:`.bc_tasks`), so resolving
it takes the workcell. Each entry says whether it
reads camera images, how to check its options before any episode starts,
and how to build it; building imports its module lazily, so the registry
itself loads nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import suggest
from .base import Policy, PolicyError, checkpoint_digest


@dataclass(frozen=True)
class PolicyEntry:
    """One policy kind."""

    name: str  # the plain name, or the kind before ':PATH'
    label: str  # display label in tables and figures
    build: Callable[..., Policy]  # build(path_or_None, **options)
    check: Callable[..., None] | None = None  # check(path, **options): raise PolicyError before any episode
    needs_image: bool = False  # the workcell must render the agentview camera
    checkpoint: bool = False  # named kind:PATH, identified by the checkpoint's digest
    options: tuple[str, ...] = ()  # the policy options (CLI) it takes
    default_path: Callable[..., str] | None = None  # default_path(spec or None): the shipped checkpoint its plain name means
    digest: Callable[[str], str] | None = None  # digest(path); default: checkpoint_digest of the file(s)
    shipped_label: Callable[..., str] | None = None  # shipped_label(spec): the label of the checkpoint default_path(spec) means


def _scripted(path=None, **_):
    from .scripted import ScriptedPickPlace

    return ScriptedPickPlace()


def _scripted_arc(path=None, **_):
    from .scripted import ScriptedArc

    return ScriptedArc()


def _openvla(path, **options):
    from .openvla import OpenVLAPolicy

    return OpenVLAPolicy.load(path, **options)


def _openvla_check(path, **options):
    from .openvla import check_openvla

    check_openvla(path, **options)


def _bc(path, **_):
    from .bc import BCPolicy

    return BCPolicy.load(path)


def _bc_check(path, **_):
    from .bc import check_bc

    check_bc(path)


def _bc_default(spec=None):
    # Without a workcell (labels, `policy show bc`), the plain name means the carton's checkpoint.
    if spec is None:
        from .bc import shipped_checkpoint

        return shipped_checkpoint()
    from .bc_tasks import checkpoint_for

    return checkpoint_for(spec)


def _bc_label(spec):
    from .bc_tasks import clone_label

    return clone_label(spec)


def _bc_digest(path):
    from .bc import bc_digest

    return bc_digest(path)


POLICIES: dict[str, PolicyEntry] = {e.name: e for e in (
    PolicyEntry("scripted", "scripted", _scripted),
    PolicyEntry("scripted_arc", "scripted (arc)", _scripted_arc),
    PolicyEntry("openvla", "OpenVLA", _openvla, _openvla_check, needs_image=True, checkpoint=True,
                options=("unnorm_key", "instruction", "trust_remote_code", "center_crop", "device")),
    PolicyEntry("bc", "BC (scripted demos)", _bc, _bc_check, checkpoint=True, default_path=_bc_default,
                digest=_bc_digest, shipped_label=_bc_label),
)}


def register_policy(entry: PolicyEntry) -> PolicyEntry:
    """Add a policy kind to the registry (a new policy module calls this at import)."""
    POLICIES[entry.name] = entry
    return entry


def choices() -> list[str]:
    """Return the policy names as the command line takes them (``kind:PATH`` for checkpoints)."""
    out = []
    for e in POLICIES.values():
        out += ([e.name] if e.default_path else []) + [f"{e.name}:PATH" if e.checkpoint else e.name]
    return out


def resolve(name: str, spec=None) -> tuple[PolicyEntry, str | None]:
    """Return (entry, checkpoint path or None) for a policy name; raise PolicyError with a suggestion.

    ``spec``, the workcell the policy acts in, decides which shipped checkpoint
    a plain checkpoint name (``bc``) means; an explicit ``kind:PATH`` ignores it.
    """
    kind, sep, path = str(name).partition(":")
    e = POLICIES.get(kind)
    if e is not None and (e.checkpoint == bool(sep)) and (not e.checkpoint or path):
        return e, (path or None)
    if e is not None and e.default_path is not None and not sep:
        return e, e.default_path(spec)
    if e is not None and e.checkpoint:
        raise PolicyError(f"policy {kind!r} needs a checkpoint: --policy {kind}:PATH")
    raise PolicyError(f"unknown policy {name!r}{suggest(name, choices())}; choose {', '.join(choices())}")


def make_policy(name: str, spec=None, **options) -> Policy:
    """Return the policy ``name`` (in workcell ``spec``) built with the options it takes (others are ignored)."""
    e, path = resolve(name, spec)
    return e.build(path, **{k: v for k, v in options.items() if k in e.options})


def make_policy_check(name: str, options: dict, spec=None) -> None:
    """Raise PolicyError if ``name`` (in workcell ``spec``) or its options cannot make a policy, without loading weights."""
    e, path = resolve(name, spec)
    if e.check is not None:
        e.check(path, **{k: v for k, v in options.items() if k in e.options})


def needs_image(name: str) -> bool:
    """Return whether the policy named ``name`` reads camera images (so the workcell must render)."""
    return resolve(name)[0].needs_image


def policy_digest(name: str, spec=None) -> str:
    """Return the checkpoint digest of a policy name in workcell ``spec`` ('' for policies without a checkpoint)."""
    e, path = resolve(name, spec)
    if not e.checkpoint:
        return ""
    if not Path(path).expanduser().exists():
        raise PolicyError(f"checkpoint not found: {path}")
    return e.digest(path) if e.digest is not None else checkpoint_digest(path)


def label(name: str, workcell: str | None = None) -> str:
    """Return the display label of a stored policy name (on ``workcell``, a name or path, when given).

    With the workcell, a plain checkpoint name is labelled by the shipped
    checkpoint it meant there (``bc`` on multi_module: "BC clone of carton
    (scripted demos)"); without it, or if the workcell no longer loads, by
    the kind's generic label. Labels are display only, never identity.
    """
    try:
        e, path = resolve(name)
    except PolicyError:
        return name
    explicit = path and ":" in str(name)  # a shipped checkpoint named by its plain name needs no file name
    if explicit:
        return f"{e.label} ({Path(path).name})"
    if workcell is not None and e.shipped_label is not None:
        from ..errors import TwotermError
        from ..workcells.spec import load

        try:
            return e.shipped_label(load(workcell))
        except (TwotermError, OSError):  # a workcell file gone or changed since the run: the generic label
            pass
    return e.label
