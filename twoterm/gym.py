"""twoterm's Gymnasium environment and filter wrapper (extra ``gym``); importing this registers the env ids.

- :class:`WorkcellEnv`: a twoterm workcell, ``reset(seed=s)`` giving the CLI's episode at seed ``s``;
- :class:`SafetyFilterWrapper`: a runtime filter around any Gymnasium environment;
- :func:`make_arm_env`: a stored arm (``ArmConfig``) as an environment, wrapped in its filter;
- ids ``twoterm/FrontierBench-v0`` and ``twoterm/Workcell-v0`` (``workcell=`` any workcell).
"""

from twoterm_cli.running.envs import (ENV_IDS, OBSERVATION_KEYS, PolicyObservation, SafetyFilterWrapper, WorkcellEnv, make_arm_env,
                              register_envs)

__all__ = ["ENV_IDS", "OBSERVATION_KEYS", "PolicyObservation", "SafetyFilterWrapper", "WorkcellEnv", "make_arm_env", "register_envs"]
