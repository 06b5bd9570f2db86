"""Region kinds: the analytic distance of each declaration agrees with MuJoCo's own on the compiled geometry.

For every registered region kind (and two declared here: a capsule around
the terminal axis and a bare segment), a module is built by the real MJCF
builder at a random size and yaw, compiled by MuJoCo, and the distances from
a payload box at random positions are computed twice: by the MuJoCo provider
(``mj_geomDistance`` on the compiled geoms, plus the radius the builders say
to add back) and by the filter's :class:`BoxWorld` from the compiled
terminals. A kind drawn with the wrong orientation, or whose drawing radius
is not added back, disagrees by millimetres.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from contextlib import contextmanager

import mujoco
import numpy as np
import pytest

from twoterm_cli.filter.boxes import Box, BoxWorld
from twoterm_cli.filter.regions import REGION_KINDS, Shape, TerminalPair, module_frame, register_region
from twoterm_cli.providers.geometry import MujocoGeometry
from twoterm_cli.workcells.builders import module_body, module_terminals, region_references
from twoterm_cli.workcells.spec import ModuleSpec

BENCH_TOP = (0.1, -0.05, 0.8)
TOL_M = 2e-6  # MuJoCo's colliders against exact formulas: well under a micrometre seen; a forgotten 0.5 mm radius is far above


@contextmanager
def extra_kinds():
    """Declare two more kinds the way a new predicate would, for the length of a test."""
    before = dict(REGION_KINDS)

    @register_region("test_rods", "test_rod")
    def rod(pair: TerminalPair) -> Shape:
        # A keep-out capsule along the terminal axis, from one terminal's centre to the other's.
        return Shape.segment(pair.centers[0], pair.centers[1], radius=0.004)

    @register_region("test_lines", "test_line")
    def line(pair: TerminalPair) -> Shape:
        # A bare segment across the gap, above the busbars: drawn as a thin capsule whose radius is added back.
        lo, hi = pair.facing
        z = pair.centers[0, 2] + pair.halves[0, 2] + 0.01
        return Shape.segment((lo, 0.0, z), (hi, 0.0, z))

    try:
        yield
    finally:
        REGION_KINDS.clear()
        REGION_KINDS.update(before)


def _scene(module: ModuleSpec, payload_half):
    root = ET.Element("mujoco")
    world = ET.SubElement(root, "worldbody")
    world.append(module_body(0, module, BENCH_TOP))
    body = ET.SubElement(world, "body", {"name": "payload", "mocap": "true", "pos": "0 0 1.2"})
    ET.SubElement(body, "geom", {"name": "payload", "type": "box", "size": " ".join(map(str, payload_half)),
                                 "contype": "0", "conaffinity": "0"})
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _random_module(rng, yaw):
    return ModuleSpec(center_m=(0.0, 0.0), yaw_deg=yaw, separation_m=float(rng.uniform(0.02, 0.09)),
                      busbar_m=tuple(float(v) for v in rng.uniform((0.004, 0.01, 0.003), (0.02, 0.04, 0.012))),
                      height_m=float(rng.uniform(0.05, 0.2)))


def _both(rng, module, payload_half, n=60):
    """Return {kind: (mujoco (K,), analytic (K,), whether MuJoCo draws it as a capsule)} for payload positions around the module."""
    model, data = _scene(module, payload_half)
    g = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
    regions, added = region_references(g, [module])
    terminals = [[g(f"twoterm_module0_busbar{j}") for j in (0, 1)]]
    provider = MujocoGeometry(model, data, [g("payload")], terminals, regions, [], point_radius=added)
    # The analytic world from the compiled terminals (yaw a multiple of 90 deg: they are axis-aligned boxes).
    boxes = [Box(tuple(data.geom_xpos[t]), tuple(np.abs(data.geom_xmat[t].reshape(3, 3)) @ model.geom_size[t]))
             for t in terminals[0]]
    base = data.geom_xpos[g("payload")].copy()
    world = BoxWorld(Box(tuple(base), tuple(payload_half)), [tuple(boxes)])
    centre = np.mean([b.center for b in boxes], axis=0)
    points = centre + rng.uniform(-0.12, 0.12, size=(n, 3))
    offsets = points - base
    capsule = {kind: model.geom_type[ids[0]] == mujoco.mjtGeom.mjGEOM_CAPSULE for kind, ids in regions.items()}
    return {kind: (provider.clearances(kind, offsets)[:, 0], world.clearances(kind, offsets)[:, 0], capsule[kind])
            for kind in REGION_KINDS}


def _assert_agree(mj, an, kind, capsule):
    apart = an > 1e-4
    assert apart.sum() >= 10, kind  # the draw must test real gaps
    np.testing.assert_allclose(mj[apart], an[apart], atol=TOL_M, err_msg=f"region kind {kind}")
    # Overlaps: MuJoCo may read a deep one as 0.0, so only the sign is compared. Not for a capsule: MuJoCo's
    # box-capsule collider (3.x) reads a capsule that passes right through a box as a few millimetres apart
    # (seen: 2.5 mm for a 10.7 mm overlap), so a capsule kind's overlaps are the analytic world's to judge.
    if capsule:
        return
    inside = an < -1e-4
    assert (mj[inside] <= TOL_M).all(), kind


@pytest.mark.parametrize("yaw", [0.0, 90.0, 180.0, 270.0])
def test_every_region_kind_agrees_with_mujoco(yaw):
    rng = np.random.default_rng(int(yaw) + 7)
    with extra_kinds():
        assert {"midpoints", "gaps", "test_rods", "test_lines"} <= set(REGION_KINDS)
        for _ in range(3):
            module = _random_module(rng, yaw)
            half = rng.uniform(0.005, 0.04, size=3)
            for kind, (mj, an, capsule) in _both(rng, module, half).items():
                _assert_agree(mj, an, kind, capsule)


def test_overlapping_payload_reads_touching():
    # A payload box straddling the gap overlaps both the gap box and the midpoint: both providers say <= 0.
    module = ModuleSpec((0.0, 0.0), 0.0, 0.05, (0.008, 0.024, 0.006), 0.196)
    model, data = _scene(module, (0.01, 0.01, 0.01))
    g = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
    regions, added = region_references(g, [module])
    provider = MujocoGeometry(model, data, [g("payload")], [[g("twoterm_module0_busbar0"), g("twoterm_module0_busbar1")]],
                              regions, [], point_radius=added)
    gap_centre = data.geom_xpos[g("twoterm_module0_gap")]
    offset = (gap_centre - data.geom_xpos[g("payload")])[None, :]
    assert provider.clearances("gaps", offset)[0, 0] <= 0.0
    assert provider.clearances("midpoints", offset)[0, 0] <= 0.0


def test_the_check_catches_a_forgotten_radius_or_orientation():
    # What the shared code saves a new kind from: without the radius added back, or with the capsule on
    # MuJoCo's own z axis instead of along its segment, the distances disagree by far more than TOL_M.
    rng = np.random.default_rng(3)
    module = _random_module(rng, 0.0)
    pair = module_terminals(module)
    assert REGION_KINDS["midpoints"].shape(pair).mujoco().added_radius == pytest.approx(0.0005)
    rod = Shape.segment(pair.centers[0], pair.centers[1], radius=0.004)
    geom = rod.mujoco()
    assert geom.type == "capsule" and geom.fromto is not None and geom.added_radius == 0.0
    with extra_kinds():
        both = _both(rng, module, np.array([0.01, 0.01, 0.01]))
    mj, an, _ = both["midpoints"]
    apart = an > 1e-3
    np.testing.assert_allclose(mj[apart] - 0.0005 - an[apart], -0.0005, atol=TOL_M)  # the radius, if not added back
    # The rod drawn upright (no fromto, MuJoCo's capsule axis is z): a different region, mm away.
    half_len = 0.5 * np.linalg.norm(pair.centers[1] - pair.centers[0])
    upright = Shape.segment(pair.centers.mean(axis=0) - (0, 0, half_len), pair.centers.mean(axis=0) + (0, 0, half_len),
                            radius=0.004)
    origin, rot, _ = module_frame((np.asarray(pair.centers[0]), pair.halves[0]), (np.asarray(pair.centers[1]), pair.halves[1]))
    pts = rng.uniform(-0.1, 0.1, size=(50, 3)) + pair.centers.mean(axis=0)
    d_rod = rod.distance_from_box(pts, np.full(3, 0.01))
    d_up = upright.distance_from_box(pts, np.full(3, 0.01))
    assert np.abs(d_rod - d_up).max() > 1e-3
    assert np.allclose(origin, pair.centers.mean(axis=0)) and np.allclose(rot, np.eye(3))


def test_segment_distance_matches_dense_sampling():
    # The golden-section search against a brute-force minimum over 20,001 points of the segment, inside and out.
    rng = np.random.default_rng(11)
    for _ in range(20):
        a, b = rng.uniform(-0.1, 0.1, size=(2, 3))
        half = rng.uniform(0.001, 0.05, size=3)
        centers = rng.uniform(-0.15, 0.15, size=(8, 3))
        got = Shape.segment(a, b, radius=0.002).distance_from_box(centers, half)
        t = np.linspace(0.0, 1.0, 20001)[:, None]
        pts = a + t * (b - a)
        for k, c in enumerate(centers):
            want = Shape.point((0, 0, 0)).distance_from_box(pts - c, half).min() - 0.002
            assert got[k] <= want + 1e-12
            # The signed distance is 1-Lipschitz, so the samples' minimum is within one sample step of the true one.
            assert got[k] >= want - np.linalg.norm(b - a) / 20000 - 1e-12


def test_declaring_a_kind_twice_or_a_bad_shape_is_refused():
    with pytest.raises(ValueError, match="declared twice"):
        register_region("midpoints", "midpoint")(lambda pair: Shape.point((0, 0, 0)))
    with pytest.raises(ValueError, match="radius"):
        Shape.point((0, 0, 0), radius=-1.0)
    with pytest.raises(ValueError, match="rounded box"):
        Shape("box", np.zeros((1, 3)), np.ones(3), 0.01)
    with pytest.raises(ValueError, match="permutes"):
        Shape.box((0, 0, 0), (1, 1, 1)).moved(np.zeros(3), np.array([[0.6, -0.8, 0], [0.8, 0.6, 0], [0, 0, 1]]))
