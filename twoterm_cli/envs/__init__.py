"""Gymnasium: a twoterm workcell as an environment, and the runtime filter as a wrapper (extra ``gym``).

Importing this package registers the environment ids:

- ``twoterm/FrontierBench-v0``: the frontier bench (the paper's main comparison);
- ``twoterm/Workcell-v0``: any workcell, ``gymnasium.make("twoterm/Workcell-v0", workcell="narrow_pair")``
  (a built-in name or a TOML path), with the other :class:`WorkcellEnv` options as keywords.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the install
    from ..errors import InputError

    raise InputError("twoterm's Gymnasium environment needs the 'gym' extra: pip install 'twoterm[gym]'") from exc

from .workcell_env import OBSERVATION_KEYS, PolicyObservation, WorkcellEnv
from .wrapper import SafetyFilterWrapper

ENV_IDS = {"twoterm/FrontierBench-v0": {"workcell": "frontier_bench"}, "twoterm/Workcell-v0": {}}


def register_envs() -> None:
    """Register the twoterm environment ids with Gymnasium (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # No max_episode_steps: the workcell's own step cap truncates, as in the CLI.
            gymnasium.register(id=env_id, entry_point="twoterm_cli.envs.workcell_env:WorkcellEnv", kwargs=dict(kwargs))


register_envs()

__all__ = ["ENV_IDS", "OBSERVATION_KEYS", "PolicyObservation", "SafetyFilterWrapper", "WorkcellEnv", "register_envs"]
