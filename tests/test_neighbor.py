"""Broad phase and the contact loop against brute-force references."""

import numpy as np
import pytest

import sqdem
from sqdem.comm import GhostComm
from sqdem.domain import Domain
from sqdem.neighbor import NeighborList
from sqdem.particles import ParticleStore
from sqdem.rotation import random_quaternions

from .reference import brute_force_pairs

MAT = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.5)


def _polydisperse_store(rng, n, box, ratio):
    store = ParticleStore()
    radii = np.exp(rng.uniform(0, np.log(ratio), n)) * (1e-3 if ratio < 2 else 0.3e-3)
    for r in np.unique(np.round(radii, 5)):  # a handful of shapes
        k = int(np.sum(np.round(radii, 5) == r))
        shape = sqdem.Superquadric((r, 0.8 * r, 1.2 * r), (rng.uniform(2, 8), rng.uniform(2, 8)))
        store.add(shape, 2500.0, rng.uniform(0, 1, (k, 3)) * box, random_quaternions(k, rng))
    return store


def _minimum_image_pairs(store, domain, skin):
    """Independent O(N^2) search over locals with minimum-image distances."""
    x, r, ids = store.array("x"), store.array("bounding_radius"), store.array("id")
    i, j = np.triu_indices(len(x), k=1)
    d = domain.minimum_image(x[j] - x[i])
    keep = np.linalg.norm(d, axis=1) < r[i] + r[j] + skin
    return {(int(min(a, b)), int(max(a, b))) for a, b in zip(ids[i[keep]], ids[j[keep]], strict=True)}


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False), (True, True, True)])
@pytest.mark.parametrize("ratio", [1.0, 8.0])
def test_pairs_equal_brute_force(periodic, ratio, rng):
    box = np.array([0.03, 0.025, 0.02])
    store = _polydisperse_store(rng, 1500, box, ratio)
    domain = Domain((0, 0, 0), box, periodic)
    skin = 3e-4
    nl = NeighborList(skin)
    cutoff = 2 * store.array("bounding_radius").max() + skin
    GhostComm.local(domain).borders(store, cutoff)
    nl.build(store)
    ids = store.array("id", ghosts=True)
    got = {(int(min(a, b)), int(max(a, b))) for a, b in zip(ids[nl.pairs_i], ids[nl.pairs_j], strict=True)}
    assert len(got) == len(nl.pairs_i)  # no duplicates
    x, radius = store.array("x", ghosts=True), store.array("bounding_radius", ghosts=True)
    assert got == brute_force_pairs(x, radius, ids, store.n_local, skin)
    assert got == _minimum_image_pairs(store, domain, skin)
    assert len(got) > 1000


def test_rebuild_trigger(rng):
    store = _polydisperse_store(rng, 100, np.array([0.01] * 3), 1.0)
    nl = NeighborList(1e-3)
    assert nl.needs_rebuild(store)
    nl.build(store)
    assert not nl.needs_rebuild(store)
    store.array("x")[7, 2] += 0.49e-3
    assert not nl.needs_rebuild(store)
    store.array("x")[7, 2] += 0.02e-3
    assert nl.needs_rebuild(store)


def test_periodic_ghost_forward_and_reverse(rng):
    store = _polydisperse_store(rng, 300, np.array([0.02] * 3), 2.0)
    domain = Domain((0, 0, 0), (0.02,) * 3, (True, True, True))
    comm = GhostComm.local(domain)
    comm.borders(store, 0.004)
    assert store.n_ghost > 0
    # every ghost sits at its owner's position plus a multiple of the box length
    ids = store.array("id", ghosts=True)
    x = store.array("x", ghosts=True)
    owner = {int(i): k for k, i in enumerate(store.array("id"))}
    rows = np.arange(store.n_local, store.n_total)
    shift = x[rows] - x[[owner[int(i)] for i in ids[rows]]]
    np.testing.assert_allclose(shift / 0.02, np.round(shift / 0.02), atol=1e-12)
    # forward: move the owners, ghosts follow
    store.array("x")[:] += 1e-5
    comm.forward(store)
    shift2 = x[rows] - store.array("x")[[owner[int(i)] for i in ids[rows]]]
    np.testing.assert_allclose(shift2, shift, atol=1e-15)
    # reverse: a unit force on every ghost lands on its owner, summed over its images
    store.full("f")[: store.n_total] = 0.0
    store.full("f")[store.n_local : store.n_total, 0] = 1.0
    comm.reverse(store)
    images = np.bincount([owner[int(i)] for i in ids[rows]], minlength=store.n_local)
    np.testing.assert_array_equal(store.array("f")[:, 0], images)
    assert np.all(store.full("f")[store.n_local : store.n_total] == 0)
    with pytest.raises(ValueError, match="too short for a periodic axis"):
        comm.borders(store, 0.011)


@pytest.mark.long  # (26 s of the default suite on 2026-12-25's slower machine)
def test_simulation_contacts_equal_all_pairs_reference(rng):
    """The whole contact loop (ghosts, list, mid and narrow phase) finds exactly the
    contacts an O(N^2) loop of detect_contact over minimum images finds."""
    box = np.array([0.012, 0.012, 0.012])
    sim = sqdem.Simulation(box=((0, 0, 0), box), periodic=(True, True, False), dt=1e-6, gravity=(0, 0, 0))
    shapes = [sqdem.Superquadric((1e-3, 1e-3, 1e-3), (4, 4)), sqdem.Superquadric((1.5e-3, 0.6e-3, 0.8e-3), (10, 3)),
              sqdem.Superquadric.sphere(0.9e-3)]  # fmt: skip
    for shape in shapes:
        sim.add_particles(shape, MAT, rng.uniform(0, 1, (60, 3)) * box, random_quaternions(60, rng))
    sim.run(0)
    st = sim.state()
    by_id = {int(i): k for k, i in enumerate(st["ids"])}
    shape_of = {}
    for k, i in enumerate(sim.store.array("id")):
        shape_of[int(i)] = shapes[int(sim.store.array("type")[k])]
    dom = sim.domain
    expected = {}
    ids = st["ids"]
    for a in range(len(ids)):
        for b in range(a + 1, len(ids)):
            d = dom.minimum_image(st["positions"][b] - st["positions"][a])
            c = sqdem.detect_contact(shape_of[int(ids[a])], st["positions"][a], st["orientations"][a],
                                     shape_of[int(ids[b])], st["positions"][a] + d, st["orientations"][b])  # fmt: skip
            if c is not None:
                expected[(int(ids[a]), int(ids[b]))] = c.overlap
    got = {}
    for ia, ib, ov in zip(sim.contacts["ids_i"], sim.contacts["ids_j"], sim.contacts["overlap"], strict=True):
        got[(int(min(ia, ib)), int(max(ia, ib)))] = ov
    assert set(got) == set(expected) and len(got) > 20
    for key, ov in got.items():
        assert ov == pytest.approx(expected[key], rel=1e-6)
    stats = sim.stats
    assert stats["pairs_listed"] == stats["rejected_bounding_sphere"] + stats["rejected_obb"] + stats[
        "narrow_phase_calls"]  # fmt: skip
    assert stats["contacts"] == len(got)
    _ = by_id


def test_contact_across_a_periodic_corner():
    """Two cubes overlapping only through the periodic x-y corner of the box."""
    box = 0.02
    cube = sqdem.Superquadric((1e-3, 1e-3, 1e-3), (6, 6))
    sim = sqdem.Simulation(box=((0, 0, 0), (box, box, box)), periodic=(True, True, True), dt=1e-6, gravity=(0, 0, 0))
    sim.add_particles(cube, MAT, [[0.5e-3, 0.5e-3, 0.01], [box - 1.4e-3, box - 0.5e-3, 0.01]])
    sim.run(0)
    assert len(sim.contacts["overlap"]) == 1
    image = np.array([-1.4e-3, -0.5e-3, 0.01])  # particle 1 seen from particle 0 across the faces
    ref = sqdem.detect_contact(cube, [0.5e-3, 0.5e-3, 0.01], [1, 0, 0, 0], cube, image, [1, 0, 0, 0])
    assert sim.contacts["overlap"][0] == pytest.approx(ref.overlap, rel=1e-12)
    assert 0.0 < ref.overlap < 1e-4  # offset by half a face in y: less than the 1e-4 x-overlap


def test_serial_ghosts_are_self_exchanges_that_survive_a_snapshot(rng):
    """One process is the 1 x 1 x 1 decomposition: every swap is a self-exchange (rank 0
    with itself, no message), written as the store's forward pack would write it; swaps
    restored from a snapshot refresh and return the ghosts bit for bit as the originals."""
    store = _polydisperse_store(rng, 300, np.array([0.02] * 3), 2.0)
    domain = Domain((0, 0, 0), (0.02,) * 3, (True, True, False))
    comm = GhostComm.local(domain)
    comm.borders(store, 0.004)
    assert comm.dec.grid == (1, 1, 1) and not comm.parallel and len(comm.swaps) == 4
    assert all(sw.local and sw.to_rank == sw.from_rank == 0 and not (sw.sends or sw.receives) for sw in comm.swaps)
    twin, twin_comm = ParticleStore(), GhostComm.local(domain)
    twin.restore(store.snapshot())
    twin_comm.restore(comm.snapshot())
    for s in (store, twin):  # the same moves in both
        s.array("x")[:] += 1e-5
        s.array("v")[:] = np.arange(3 * s.n_local).reshape(-1, 3)
        s.array("omega")[:] = -s.array("v")
        s.array("travel")[:] = np.arange(s.n_local) * 1e-6
    comm.forward(store)
    twin_comm.forward(twin)
    for name in ("x", "q", "travel", "v", "omega"):
        assert store.array(name, ghosts=True).tobytes() == twin.array(name, ghosts=True).tobytes()
    for sw in comm.swaps:  # the self-exchange writes what the forward pack carries
        expected = store.pack_forward(sw.rows, sw.shift, with_velocity=True)
        got = np.column_stack([store.full(n)[sw.first : sw.first + sw.count]
                               for n in ("x", "q", "travel", "v", "omega")])  # fmt: skip
        assert got.tobytes() == expected.tobytes()
    forces = rng.standard_normal((store.n_total, 6))
    for s, c in ((store, comm), (twin, twin_comm)):
        s.full("f")[: s.n_total], s.full("torque")[: s.n_total] = forces[:, :3], forces[:, 3:]
        c.reverse(s)
    assert store.array("f", ghosts=True).tobytes() == twin.array("f", ghosts=True).tobytes()
    assert store.array("torque", ghosts=True).tobytes() == twin.array("torque", ghosts=True).tobytes()
    assert np.all(store.full("f")[store.n_local : store.n_total] == 0.0)
    assert comm.bytes_sent == {"border": 0, "forward": 0, "reverse": 0, "exchange": 0}
    with pytest.raises(RuntimeError, match="one process has no rank"):
        comm.transport.sendrecv(np.empty((0, 6)), 1, 1, 6, "reverse")


def test_one_process_helpers_neither_copy_nor_reorder(rng):
    """The collectives and gathers of one process hand back what they are given; nothing
    migrates (the contact tables are not even built) and nothing rebalances."""
    store = _polydisperse_store(rng, 50, np.array([0.01] * 3), 1.0)
    domain = Domain((0, 0, 0), (0.01,) * 3, (True, False, False))
    comm = GhostComm.local(domain)
    rows = {"ids": np.array([3, 1, 2]), "x": rng.standard_normal((3, 3))}
    ids = np.array([9, 4])
    assert comm.gather_by_id(rows) is rows and comm.gather_ids(ids) is ids
    assert comm.select_owned(domain) is None and comm.owns(store.array("x")).all()
    assert comm.sum(3) == 3 and comm.max(2.5) == 2.5 and comm.any(1) is True
    assert list(comm.counts(store.n_local)) == [store.n_local]
    assert not comm.too_thin(1.0) and comm.rebalance(store, 1e-3) is False

    class Holder:
        def table(self):
            raise AssertionError("one process builds no migration table")

    comm.borders(store, 2e-3)
    assert store.n_ghost > 0
    x = store.array("x").copy()
    comm.migrate(store, [Holder()])
    assert store.n_ghost == 0 and comm.swaps == [] and store.array("x").tobytes() == x.tobytes()
