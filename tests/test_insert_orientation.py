"""Inserted orientations (aligned, about an axis) and the overlap test on the final poses.

The overlap check here is independent of contact detection: a grid of points inside each
particle (its inside-outside function, body frame) is tested against the inside-outside
function of every particle whose bounding sphere it reaches."""

import math
import textwrap

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sqdem import Superquadric
from sqdem.insert import Cylinder, Orientation, Pour, insertion_rng, pack
from sqdem.io.case import build, load_case
from sqdem.rotation import body_to_world, rotation_matrix, world_to_body

MM = 1e-3
CUBE = Superquadric((2.5 * MM,) * 3, (4.0, 4.0))  # the fill benchmark's rounded cube


def _interior_grid(shape: Superquadric, per_axis: int = 25) -> np.ndarray:
    """Body-frame grid points strictly inside ``shape`` (F < 1)."""
    a = np.asarray(shape.semi_axes)
    u = np.linspace(-1.0, 1.0, per_axis)
    g = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3) * a
    return g[shape.inside_outside(g) < 0.999]


def overlapping_pairs(x, q, shape: Superquadric) -> int:
    """Pairs of equal particles (centres x, orientations q) with a common interior point."""
    grid = _interior_grid(shape)
    r = shape.bounding_radius
    count = 0
    for i, j in cKDTree(x).query_pairs(2.0 * r):
        world = body_to_world(q[i], grid, x[i])
        if np.any(shape.inside_outside(world_to_body(q[j], world, x[j])) < 1.0):
            count += 1
    return count


def test_the_independent_check_sees_overlaps_of_aligned_cubes():
    # two aligned cubes 4.7 mm apart overlap by a slab 0.3 mm thick (the grid's spacing is
    # 0.21 mm); 5.1 mm apart they do not
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    assert overlapping_pairs(np.array([[0, 0, 0], [4.7 * MM, 0, 0]]), q, CUBE) == 1
    assert overlapping_pairs(np.array([[0, 0, 0], [5.1 * MM, 0, 0]]), q, CUBE) == 0


@pytest.mark.parametrize("orientation", ["identity", {"axis": (0.0, 0.0, 1.0)}])
def test_pack_aligned_cubes_in_a_cylinder_do_not_overlap(orientation):
    # the fill benchmark's insertion (fewer particles): aligned rounded cubes, dense enough
    # that resetting orientations after a random-orientation test gave overlaps
    region = Cylinder(center=(0.0, 0.0, 0.03), axis=(0, 0, 1), radius=0.025, length=0.06)
    got = pack(region, [CUBE], 260, insertion_rng(3), orientation=orientation)
    assert len(got) == 260
    if orientation == "identity":
        assert np.all(got.orientations == [1.0, 0.0, 0.0, 0.0])
    assert overlapping_pairs(got.positions, got.orientations, CUBE) == 0
    # the same positions with random orientations overlap: the test is on the final poses
    rng = np.random.default_rng(0)
    from sqdem.rotation import random_quaternions

    assert overlapping_pairs(got.positions, random_quaternions(len(got), rng), CUBE) > 0


def test_orientation_about_an_axis():
    o = Orientation.of({"axis": (1.0, 1.0, 0.0), "quaternion": (math.cos(0.3), math.sin(0.3), 0.0, 0.0)})
    q = o.draw(np.random.default_rng(5), 4000)
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    # every particle's body vector R0^T axis is mapped onto the world axis (the turn leaves it fixed)
    r0 = rotation_matrix(np.array([math.cos(0.3), math.sin(0.3), 0.0, 0.0]))
    b = r0.T @ axis
    mapped = np.einsum("nij,j->ni", rotation_matrix(q), b)
    assert np.allclose(mapped, axis, atol=1e-12)
    # ... and the turn angle is uniform on [0, 2 pi): a perpendicular vector's direction
    perp = r0.T @ np.array([0.0, 0.0, 1.0])
    v = np.einsum("nij,j->ni", rotation_matrix(q), perp)
    e1, e2 = np.array([0.0, 0.0, 1.0]), np.cross(axis, [0.0, 0.0, 1.0])
    angle = np.arctan2(v @ e2, v @ e1)
    for k in (1, 2):  # the first circular moments of a uniform angle vanish (5 standard errors)
        assert abs(np.mean(np.cos(k * angle))) < 5.0 / math.sqrt(2 * len(q))
        assert abs(np.mean(np.sin(k * angle))) < 5.0 / math.sqrt(2 * len(q))


@pytest.mark.parametrize("bad", ["aligned", (1.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), {"axis": (0, 0, 0)},
                                 {"axis": (0, 0, 1), "spin": 1}, (math.nan, 0, 0, 1)])  # fmt: skip
def test_bad_orientations_are_named(bad):
    with pytest.raises(ValueError, match="orientation"):
        Orientation.of(bad)


def test_pour_uses_the_orientation():
    region = Cylinder(center=(0.0, 0.0, 0.03), axis=(0, 0, 1), radius=0.025, length=0.06)
    pour = Pour(region, [CUBE], rate=1e4, interval=0.01, orientation="identity")
    got = pour.insert(0.0)
    assert len(got) == 100 and np.all(got.orientations == [1.0, 0.0, 0.0, 0.0])
    assert overlapping_pairs(got.positions, got.orientations, CUBE) == 0


def test_case_file_random_identity_inserts_no_overlaps(tmp_path):
    # the reliability issue's report: kind = "random" with orientation = "identity" reset the
    # orientations after the overlap test (105-143 overlapping pairs of 750-850 cubes)
    case = tmp_path / "fill.toml"
    case.write_text(
        textwrap.dedent("""
        [simulation]
        dt = 5e-6
        steps = 1
        gravity = [0.0, 0.0, -9.81]
        [domain]
        box = [[-0.035, -0.035, -0.01], [0.035, 0.035, 0.08]]
        [materials.m]
        density = 2500.0
        youngs_modulus = 5e6
        poisson_ratio = 0.45
        restitution = 0.95
        friction = 0.05
        [templates.cube]
        semi_axes = [2.5e-3, 2.5e-3, 2.5e-3]
        blockiness = [4.0, 4.0]
        material = "m"
        [[insert]]
        kind = "random"
        templates = ["cube"]
        count = 260
        orientation = "identity"
        region = {shape = "cylinder", center = [0.0, 0.0, 0.035], axis = [0.0, 0.0, 1.0], radius = 0.025, length = 0.06}
    """)
    )
    sim = build(load_case(case))
    st = sim.state()
    assert len(st.positions) == 260
    assert np.all(st.orientations == [1.0, 0.0, 0.0, 0.0])
    assert overlapping_pairs(st.positions, st.orientations, CUBE) == 0
