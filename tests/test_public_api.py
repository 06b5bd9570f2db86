"""The public surface: twoterm.__all__ is what docs/library.md lists, and its pieces work with any Geometry."""

import re
from pathlib import Path

import numpy as np

import twoterm

DOC = (Path(__file__).resolve().parents[1] / "docs" / "library.md").read_text()


def test_every_public_name_is_documented_and_exported_once():
    names = twoterm.__all__
    assert len(names) == len(set(names))
    section = DOC[DOC.index("## The public names"):]
    listed = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", section))
    missing = sorted(n for n in names if n not in listed and n != "__version__")
    assert not missing, f"in twoterm.__all__ but not in docs/library.md's list: {missing}"
    gym_names = set(re.findall(r"`([A-Za-z_]+)`", section[section.index("`twoterm.gym`"):]))
    from twoterm_cli.running.envs import __all__ as gym_all  # the names twoterm.gym re-exports

    assert set(gym_all) <= gym_names


def test_every_registered_predicate_and_fallback_is_public():
    # the registries are the source of the kinds; the facade's list is written out, so a kind added to the
    # registry and forgotten here would be reachable only through twoterm_cli (internal)
    from twoterm_cli.filter import registry

    kinds = {e.cls.__name__ for e in [*registry.PREDICATES.values(), *registry.FALLBACKS.values()]}
    assert kinds <= set(twoterm.__all__), sorted(kinds - set(twoterm.__all__))
    assert all(getattr(twoterm, k) is getattr(__import__("twoterm_cli.filter", fromlist=[k]), k) for k in kinds)


def test_biased_geometry_wraps_a_geometry_that_only_answers_the_protocol():
    world = twoterm.BoxWorld(twoterm.Box((0.0, -0.05, 0.0), (0.02, 0.02, 0.02)),
                             [(twoterm.Box((-0.03, 0.0, 0.0), (0.004, 0.01, 0.003)),
                               twoterm.Box((0.03, 0.0, 0.0), (0.004, 0.01, 0.003)))])

    class ProtocolOnly:  # no terminal_clearances(): only what the protocol asks for
        n_modules = 1

        def clearances(self, query, offsets):
            return world.clearances(query, offsets)

    bias = np.array([[0.004, -0.002]])
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0]])
    got = twoterm.BiasedGeometry(ProtocolOnly(), bias).clearances(twoterm.TERMINALS, offsets)
    np.testing.assert_allclose(got, world.terminal_clearances(offsets) + bias[None], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(twoterm.BiasedGeometry(ProtocolOnly(), bias).clearances(twoterm.CONTACT, offsets),
                                  world.clearances(twoterm.CONTACT, offsets))
