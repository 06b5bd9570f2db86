"""A policy's ``step_budget`` (OpenVLA's LIBERO suite budget) caps the episode below the workcell's own cap."""

from twoterm_cli.policies.registry import make_policy
from twoterm_cli.rollout.episodes import run_episode
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load


class Budgeted:
    """The scripted policy with a step budget, as OpenVLAPolicy.bind sets one from a LIBERO suite."""

    def __init__(self, budget: int):
        self.inner, self.step_budget = make_policy("scripted"), budget
        self.name, self.needs_image, self.settle_steps = "scripted", False, 0

    def reset(self, seed, instruction):
        self.inner.reset(seed, instruction)

    def act(self, obs):
        return self.inner.act(obs)

    def get_state(self):
        return self.inner.get_state()

    def set_state(self, state):
        self.inner.set_state(state)


def test_the_smallest_of_budget_max_steps_and_the_workcells_cap_ends_the_episode():
    spec = load("frontier_bench")
    assert spec.max_steps > 7
    wc = Workcell(spec, backend="lean")
    try:
        assert run_episode(wc, Budgeted(7), seed=0).record.steps == 7  # the budget, below the workcell's cap
        assert run_episode(wc, Budgeted(7), seed=0, max_steps=4).record.steps == 4  # a smaller --max-steps wins
        assert run_episode(wc, Budgeted(None), seed=0, max_steps=5).record.steps == 5  # no budget: the cap as given
    finally:
        wc.close()
