"""The motion bound (sqdem.contact.pairloop): a pair found apart stays apart without any
evaluation while its bodies' travel since stays below the margin it was found apart by.

References: the bodies' true motion (every vertex of a fine surface mesh, moved by the
integrator's own poses), and the exact cold narrow phase run on every listed pair."""

import numpy as np
import pytest

from sqdem import Material, Simulation, Superquadric
from sqdem.contact.pairloop import overlapping
from sqdem.insert import Box, pack
from sqdem.rotation import rotation_matrix

MM = 1e-3
MATERIAL = Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3, restitution=0.5, friction=0.4)


def test_travel_bounds_the_motion_of_every_point_of_the_body():
    """A tumbling, drifting body (unequal moments, spun about a skew axis): over any span
    of steps its travel grows by at least the largest displacement of any surface point,
    and by no more than 1.2 times the farthest point's displacement over each 5 steps
    (the bound adds the centre's displacement to the rotation of the bounding sphere's
    radius; here they are not aligned, and no point lies at the bounding radius from the
    axis of rotation)."""
    shape = Superquadric((1.0 * MM, 1.5 * MM, 2.5 * MM), (4.0, 3.0))
    sim = Simulation(box=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), dt=1e-5)
    turned = np.array([[0.9, 0.1, -0.3, 0.2]])
    sim.add_particles(shape, MATERIAL, [[0.0, 0.0, 0.0]], turned / np.linalg.norm(turned), [[0.3, -0.2, 0.1]],
                      angular_velocities=[[40.0, -25.0, 70.0]])  # fmt: skip
    vertices, _ = shape.mesh(24)
    s = sim.store
    poses, travel = [], []
    for _ in range(60):
        sim.run(5)
        poses.append((s.array("x")[0].copy(), rotation_matrix(s.array("q")[0])))
        travel.append(s.array("travel")[0])
    points = [x + vertices @ r.T for x, r in poses]
    for a in range(0, 60, 7):
        for b in range(a + 1, 60, 5):
            moved = np.max(np.linalg.norm(points[b] - points[a], axis=1))
            assert travel[b] - travel[a] >= moved
    # not loose
    steps = np.diff(travel)
    path = np.array([np.max(np.linalg.norm(points[k + 1] - points[k], axis=1)) for k in range(59)])
    assert np.all(steps >= path) and np.all(steps <= 1.2 * path)


def _flow(periodic: bool) -> Simulation:
    """120 mixed bodies (blocky, smooth, elongated, spheres) thrown at 1.5 m/s and
    spinning at 600 rad/s in a box with a floor: contacts made and broken all the time,
    pairs that close in fast, pairs that stay apart. Periodic in x and y when asked (the
    ghosts' travel comes with them), else walls."""
    rng = np.random.default_rng(11)
    side = 8 * MM
    # (a stress test of the detection: its fast, spinning bodies pass the health check's default 30% overlap)
    sim = Simulation(box=((-side, -side, 0.0), (side, side, 10 * side)), periodic=(periodic, periodic, False),
                     dt=2e-6, gravity=(0.0, 0.0, -9.81), max_overlap_fraction=1.0)  # fmt: skip
    sim.add_wall((0, 0, 0), (0, 0, 1), MATERIAL)
    if not periodic:
        for point, normal in (((-side, 0, 0), (1, 0, 0)), ((side, 0, 0), (-1, 0, 0)), ((0, -side, 0), (0, 1, 0)),
                              ((0, side, 0), (0, -1, 0))):  # fmt: skip
            sim.add_wall(point, normal, MATERIAL)
    shapes = [Superquadric((1.0 * MM,) * 3, (8.0, 8.0)), Superquadric((0.8 * MM, 1.0 * MM, 1.4 * MM), (4.0, 2.5)),
              Superquadric((0.6 * MM, 0.6 * MM, 1.5 * MM)), Superquadric.sphere(0.9 * MM)]  # fmt: skip
    placed = pack(Box((-side, -side, 0.0), (side, side, 14 * MM)), shapes, 120, rng)
    n = len(placed.positions)
    for k, shape in enumerate(shapes):
        rows = placed.template == k
        sim.add_particles(shape, MATERIAL, placed.positions[rows], placed.orientations[rows],
                          rng.normal(0.0, 1.5, (rows.sum(), 3)),
                          angular_velocities=rng.normal(0.0, 600.0, (rows.sum(), 3)))  # fmt: skip
    assert sim.n_particles == n
    return sim


@pytest.mark.parametrize("periodic", [False, True])
def test_no_contact_is_missed_and_the_run_is_bit_identical_without_the_bound(periodic):
    """Every step, the contacts the pair loop reports are exactly those the cold exact test
    finds among the listed pairs; many pairs were skipped by the bound; and the run is
    bit-identical to one with the bound off."""
    sim, plain = _flow(periodic), _flow(periodic)
    plain.pipeline.motion_bound = False
    s = sim.store
    for _ in range(300):
        sim.run(1)
        plain.run(1)
        pi, pj = sim.neighbor.pairs_i, sim.neighbor.pairs_j
        exact = overlapping(pi, pj, s.full("x"), s.full("q"), s.full("semi_axes"), s.full("blockiness"),
                            s.full("bounding_radius"))  # fmt: skip
        reported = sim.pipeline.slots.slot_of[: len(pi)] >= 0
        np.testing.assert_array_equal(reported, exact)
        for name in ("x", "q", "v", "omega"):
            np.testing.assert_array_equal(s.array(name), plain.store.array(name))
    assert sim.stats["bounded_apart"] > 0.5 * (sim.stats["pairs_listed"] - sim.stats["rejected_bounding_sphere"])
    assert plain.stats["bounded_apart"] == 0
    assert sim.stats["contacts_made"] > 50 and sim.stats["contacts_broken"] > 30
    assert sim.stats["contacts"] == plain.stats["contacts"] > 1000
    assert sim.stats["narrow_phase_calls"] < plain.stats["narrow_phase_calls"]
