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
    from ...errors import InputError

    raise InputError("twoterm's Gymnasium environment needs the 'gym' extra: pip install 'twoterm[gym]'") from exc

from .workcell_env import OBSERVATION_KEYS, PolicyObservation, WorkcellEnv
from .wrapper import SafetyFilterWrapper

def make_arm_env(arm, allowance_m: float = 0.020, **env_options):
    """Return the Gymnasium environment that runs stored arm ``arm``'s episodes: its workcell content, step cap,
    backend and sensing noise, wrapped in its runtime filter when it has one (unwrapped for the unfiltered arm).

    With the arm's own policy acting on ``info["observation"]``, ``reset(seed=s)``
    gives the episode the store holds for (arm, s).
    """
    from ..build import make_filter, make_noise
    from ...errors import InputError
    from ...policies.registry import needs_image
    from ...workcells.spec import WorkcellSpec, load

    if needs_image(arm.policy):
        # Its episodes render the camera and settle before the first action; this environment does neither.
        raise InputError(f"make_arm_env: arm of image policy {arm.policy!r} is not reproduced by the state-only environment")
    spec = WorkcellSpec.from_data(arm.workcell_spec) if arm.workcell_spec else load(arm.workcell)
    env = WorkcellEnv(spec, max_steps=arm.max_steps, backend=arm.backend, noise=make_noise(arm), **env_options)
    flt = make_filter(arm)
    return env if flt is None else SafetyFilterWrapper(env, flt, allowance_m=allowance_m)


ENV_IDS = {"twoterm/FrontierBench-v0": {"workcell": "frontier_bench"}, "twoterm/Workcell-v0": {}}


def register_envs() -> None:
    """Register the twoterm environment ids with Gymnasium (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            # No max_episode_steps: the workcell's own step cap truncates, as in the CLI.
            gymnasium.register(id=env_id, entry_point="twoterm_cli.running.envs.workcell_env:WorkcellEnv", kwargs=dict(kwargs))


register_envs()

__all__ = ["ENV_IDS", "OBSERVATION_KEYS", "PolicyObservation", "SafetyFilterWrapper", "WorkcellEnv", "make_arm_env",
           "register_envs"]
