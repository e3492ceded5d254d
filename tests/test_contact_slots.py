"""The contact table (sqdem.contact.slots): sized to the contacts, and a chunk whose run of
slots fills resumes without changing anything."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sqdem import Material, Simulation, Superquadric
from sqdem.contact import slots as slots_module
from sqdem.insert import Box, pack

MM = 1e-3
MATERIAL = Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3, restitution=0.5, friction=0.4)


def _falling_bed(shape: Superquadric, n: int = 150, seed: int = 3, height: float = 12 * MM) -> Simulation:
    """n particles packed in a box of plane walls up to ``height`` (m), moving at random
    (0.5 m/s) and falling onto its floor."""
    rng = np.random.default_rng(seed)
    side = 10 * MM
    sim = Simulation(box=((-side, -side, 0.0), (side, side, 12 * side)), dt=2e-6, gravity=(0.0, 0.0, -9.81))
    for point, normal in (((0, 0, 0), (0, 0, 1)), ((-side, 0, 0), (1, 0, 0)), ((side, 0, 0), (-1, 0, 0)),
                          ((0, -side, 0), (0, 1, 0)), ((0, side, 0), (0, -1, 0))):  # fmt: skip
        sim.add_wall(point, normal, MATERIAL)
    placed = pack(Box((-side, -side, 0.0), (side, side, height)), [shape], n, rng)
    sim.add_particles(shape, MATERIAL, placed.positions, placed.orientations, rng.normal(0.0, 0.5, (n, 3)))
    return sim


def _trajectory(sim: Simulation, steps: int, every: int):
    frames = []
    for _ in range(steps // every):
        sim.run(every)
        c = sim.contacts
        frames.append((sim.store.array("x").copy(), sim.store.array("omega").copy(), c["ids_i"], c["ids_j"],
                       c["overlap"], c["force"]))  # fmt: skip
    return frames


@pytest.mark.parametrize("shape", [Superquadric.sphere(1.0 * MM), Superquadric((1.0 * MM,) * 3, (4.0, 4.0))])
def test_a_full_run_of_slots_resumes_with_the_same_result(monkeypatch, shape):
    """Runs sized exactly to last step's contacts (no growth, no slack) fill whenever a
    contact is made: the chunk resumes in a larger run. The trajectory, the contacts and
    their forces are bit-identical to a run whose table never filled."""
    reference_sim = _falling_bed(shape)
    reference = _trajectory(reference_sim, 2000, 250)
    monkeypatch.setattr(slots_module, "SLOT_GROWTH", 1.0)
    monkeypatch.setattr(slots_module, "SLOT_SLACK", 0)
    tight_sim = _falling_bed(shape)
    tight = _trajectory(tight_sim, 2000, 250)
    assert tight_sim.pipeline.slots.regrowths > 100  # the resume path ran, many times
    assert reference_sim.stats["contacts"] > 5000  # and there were contacts to get right
    for got, want in zip(tight, reference, strict=True):
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)


def test_the_table_is_sized_to_the_contacts_not_to_the_pairs():
    """A lattice of 2000 spheres 0.1 mm apart (every neighbour listed, none touching) but
    for one row squeezed into contact: the table holds about the row's contacts (its
    growth rule's slots), far fewer than the listed pairs."""
    radius, gap = 1.0 * MM, 0.1 * MM
    g = np.arange(20) * (2 * radius + gap)
    x, y, z = (a.ravel() for a in np.meshgrid(g, g[:10], g[:10], indexing="ij"))
    row = (y == 0.0) & (z == 0.0)
    x[row] = np.arange(20) * 1.99 * MM  # 19 contacts of 0.01 mm
    positions = np.column_stack([x, y, z]) + 3 * MM
    sim = Simulation(box=((0.0, 0.0, 0.0), (0.05, 0.03, 0.03)), dt=1e-6)
    sim.add_particles(Superquadric.sphere(radius), MATERIAL, positions)
    sim.run(0)  # (the first detection's table is sized by slots.FIRST_GUESS; the next by the contacts)
    sim.run(1)
    expected = len(cKDTree(positions).query_pairs(2 * radius))
    table, pairs = sim.pipeline.slots, len(sim.neighbor.pairs_i)
    assert table.m == expected == 19 and pairs > 5000
    asked = slots_module.SLOT_GROWTH * expected + slots_module.DETECT_CHUNKS * (slots_module.SLOT_SLACK + 1)
    assert len(table.records) <= slots_module.SLOT_SHRINK * asked < 0.2 * pairs
    assert len(table.slot_of) == pairs


def test_the_one_pass_sphere_loop_gives_the_two_passes_results():
    """Every particle a sphere: detection and forces in one pass (Simulation.FUSE_SPHERES)
    end bit-identical to the narrow phase and the force loop run one after the other, with
    the same statistics (contacts, made, broken, rejected by the bounding spheres)."""
    runs = []
    for fuse in (True, False):
        sim = _falling_bed(Superquadric.sphere(1.0 * MM), n=300, height=25 * MM)
        sim.FUSE_SPHERES = fuse
        runs.append((_trajectory(sim, 2000, 250), sim.stats))
    (fused, stats_fused), (two_pass, stats_two) = runs
    assert stats_fused["contacts"] > 5000  # above the threaded kernels' threshold most steps
    for name in ("contacts", "contacts_made", "contacts_broken", "rejected_bounding_sphere", "pairs_listed",
                 "radius_refreshes", "wall_contacts"):  # fmt: skip
        assert stats_fused[name] == stats_two[name], name
    for got, want in zip(fused, two_pass, strict=True):
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
