"""The Policy protocol, the policy error, and the checkpoint digest.

A policy is frozen: it maps observations to 7-D actions
``[dx, dy, dz, drx, dry, drz, gripper]`` (translation and rotation in the
controller's [-1, 1] units; gripper +1 closes, -1 opens) and never sees the
filter or the module geometry. All its randomness comes from ``reset(seed)``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import PolicyFailure


class PolicyError(PolicyFailure):
    """A policy name or its options are invalid, or the policy cannot be loaded."""


@runtime_checkable
class Policy(Protocol):
    """What the episode loop asks of a policy.

    Two optional members, read by ``episodes.start_episode`` where present:
    ``bind(spec)``, called with the workcell spec before each reset (a policy
    whose defaults come from the scene: OpenVLA takes a LIBERO workcell's
    suite, unnorm key and task language), and ``step_budget`` (int or None),
    a cap on the episode's steps below the workcell's (the LIBERO suite's
    budget). Both follow from the workcell and the policy, so an arm's
    identity already decides them.
    """

    name: str
    needs_image: bool  # the workcell renders the agentview camera only for policies that need it
    settle_steps: int  # no-op steps the episode loop runs before the policy acts

    def reset(self, seed: int, instruction: str) -> None:
        """Start an episode; every random draw of the episode comes from ``seed``."""

    def act(self, obs: Any) -> np.ndarray:
        """Return the 7-D action for observation ``obs``."""

    def get_state(self) -> dict:
        """Return the policy's episode state as plain, copyable data (for snapshots)."""

    def set_state(self, state: dict) -> None:
        """Restore a state returned by :meth:`get_state`."""


_HEAD_TAIL = 1 << 20  # bytes hashed from each end of a large file


def checkpoint_digest(path: str | Path) -> str:
    """Return a content digest (hex SHA-256) of a checkpoint file or folder.

    Small files are hashed whole; files over 2 MiB by their size and their
    first and last MiB, which tells apart any two real checkpoints without
    reading many gigabytes of weights. Names are relative, so the same
    checkpoint at two paths has one digest.
    """
    root = Path(path).expanduser()
    files = [root] if root.is_file() else sorted(f for f in root.rglob("*") if f.is_file())
    h = hashlib.sha256()
    for f in files:
        size = f.stat().st_size
        h.update(f"{f.relative_to(root) if f != root else f.name}\0{size}\0".encode())
        with open(f, "rb") as fh:
            if size <= 2 * _HEAD_TAIL:
                h.update(fh.read())
            else:
                h.update(fh.read(_HEAD_TAIL))
                fh.seek(size - _HEAD_TAIL)
                h.update(fh.read(_HEAD_TAIL))
    return h.hexdigest()
