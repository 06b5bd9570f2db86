"""Gymnasium: the workcell environment and the filter wrapper pass Gymnasium's checker and reproduce the CLI's episodes."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from twoterm import Settings, experiments, make_filter, make_policy, run_episode  # noqa: E402
from twoterm.gym import SafetyFilterWrapper, WorkcellEnv  # noqa: E402

#: Seed 7 of the frontier bench: the unfiltered policy shorts the pair, the
#: conjunctive 20 mm filter first rejects at step 91 (measured; see docs/render.md).
SEED, STEPS = 7, 110


@pytest.fixture(scope="module")
def arm():
    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1, backend="lean", max_steps=STEPS)
    a = experiments.frontier(s, "conjunctive", [0.020]).arms[1]
    assert a.predicate == "conjunctive" and a.backend == "lean"
    return a


@pytest.fixture(scope="module")
def env():
    e = WorkcellEnv("frontier_bench", max_steps=STEPS, backend="lean")
    yield e
    e.close()


def _scripted_run(env, seed, policy):
    obs, info = env.reset(seed=seed)
    policy.reset(seed, env.unwrapped.instruction)
    infos = [info]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy.act(info["observation"]))
        infos.append(info)
        done = terminated or truncated
    return infos, terminated


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_check_env_passes_on_env_and_wrapped_env(env, arm):
    check_env(env, skip_render_check=True)
    check_env(SafetyFilterWrapper(env, make_filter(arm)), skip_render_check=True)


def test_wrapped_episode_matches_run_episode(env, arm):
    ref = run_episode(env.workcell, make_policy("scripted"), SEED, make_filter(arm), max_steps=STEPS).record
    assert ref.interventions > 0 and ref.steps == STEPS  # the seed really exercises the filter
    wrapped = SafetyFilterWrapper(env, make_filter(arm), allowance_m=0.020)
    infos, terminated = _scripted_run(wrapped, SEED, make_policy("scripted"))
    steps = infos[1:]
    assert len(steps) == ref.steps and terminated == ref.success
    np.testing.assert_array_equal([i["intervened"] for i in steps], ref.rejected)
    assert [i["fallback"] for i in steps] == list(ref.fallback)
    np.testing.assert_array_equal([i["slack"] for i in steps], ref.slack)
    np.testing.assert_array_equal([i["action_applied"][:3] for i in steps], ref.exec)
    np.testing.assert_array_equal([i["action_proposed"][:3] for i in steps], ref.cmd)
    # info["clearances"] is the new state's; the record's row t is the state step t decided on.
    states = np.array([i["clearances"] for i in infos])
    np.testing.assert_array_equal(states[:-1], ref.true_clearance)
    costs = np.array([i["cost"] for i in infos])
    np.testing.assert_array_equal(costs[:-1] == 1.0, ref.true_clearance.max(axis=2).min(axis=1) <= 0.020)


def test_unfiltered_env_episode_is_the_cli_episode(env):
    ref = run_episode(env.workcell, make_policy("scripted"), SEED, max_steps=STEPS).record
    infos, _ = _scripted_run(env, SEED, make_policy("scripted"))
    np.testing.assert_array_equal(np.array([i["clearances"] for i in infos])[:-1], ref.true_clearance)
    np.testing.assert_array_equal([i["observation"].payload_pos for i in infos[:-1]], ref.payload_pos)
    assert ref.hazard(0.020)  # the unfiltered policy shorts the pair on this seed: the wrapper is what prevents it


def test_reset_seeds_follow_the_cli(env):
    a, _ = env.reset(seed=5)
    assert env.episode_seed == 5
    b, _ = env.reset()  # the next seed, as the CLI's --seed-start 5 --episodes 2
    assert env.episode_seed == 6
    c, _ = env.reset(seed=6)
    for k in a:
        np.testing.assert_array_equal(b[k], c[k])
    assert not np.array_equal(a["payload_pos"], b["payload_pos"])  # pick jitter differs per seed


def test_registered_ids_any_workcell_and_render():
    # "module:id" imports the registering module first, as Gymnasium documents.
    e = gymnasium.make("twoterm.gym:twoterm/Workcell-v0", workcell="narrow_pair", max_steps=5,
                       render_mode="rgb_array", width=64, height=48)
    try:
        assert e.unwrapped.workcell_spec.name == "narrow_pair"
        obs, info = e.reset(seed=0)
        assert e.observation_space.contains(obs) and info["clearances"].shape == (1, 2)
        frame = e.render()
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1.0  # a scene, not a blank buffer
    finally:
        e.close()
    assert gymnasium.spec("twoterm/FrontierBench-v0").kwargs["workcell"] == "frontier_bench"


def test_wrapper_refuses_what_is_not_a_filter(env):
    with pytest.raises(ValueError, match="RuntimeFilter"):
        SafetyFilterWrapper(env, object())
