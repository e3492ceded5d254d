"""Whole simulations under ``mpiexec -n P`` against the same script run in one process
(driven by test_mpi.py; argv[1] names the case).

Every rank builds the case twice: on ``MPI.COMM_WORLD`` (the run under test, P
subdomains) and on ``MPI.COMM_SELF`` (one process, the serial code path, the reference).
The two are stepped side by side and compared at intervals: the same ids, and states
within round-off growth. Forces on a particle are summed in another order when its
contacts are split between ranks (some arrive by reverse communication), so the states
differ at round-off (1e-16 relative) from the first step, and granular contact dynamics
amplify that exponentially. The allowance is therefore measured, not guessed: a third
run, serial, with every position moved by one ulp, gives the envelope of round-off
growth, and at every sample the parallel run must be closer to the serial one than the
larger of that envelope (so far) and a fixed floor. Wrong contacts, lost springs or
missing ghosts give differences at the first samples far above both (each case says
what it catches).

Cases:

* ``settle``: mixed superquadrics dropped into a walled box (floor and four sides), with
  friction and rolling resistance;
* ``periodic``: a dense, fully periodic, gravity-free gas of cubes and ellipsoids fast
  enough that particles cross every subdomain and periodic face, in every direction;
* ``lost``: particles thrown out of an open-topped box on every side, from every
  subdomain: the same ones are lost, counted on every rank;
* ``mesh``: mixed superquadrics dropped just above a V-shaped trough made of triangles
  (its crease concave, its ends rims) that moves along x at 0.1 m/s, carrying them by
  friction along the cuts between the subdomains: mesh contacts (faces, edges), their
  histories migrating with the particles, and the mesh loads. The most chaotic case: the
  one-ulp run grows from 1e-13 (step 1000) to 4e-3 (step 3750); the parallel run stays
  within 1e-10 to step 3500, then a contact decision flipped by round-off puts it at
  2e-4 to 4e-3. Hence a floor of 1e-8 (not 3e-5), three times the envelope, and the
  contact counts compared while the runs agree to 1e-6;
* ``blocks``: four stacks of two e = 8 cubes slide across the subdomain boundary on a
  frictional floor, their faces (on each other, on the floor) patches (contact_model =
  "patch"): the patch's state (held model, twist spring, rocking record) migrates with
  the pairs and wall contacts, and ghosts carry the shapes and orientations the face grids
  need;
* ``slide``: a flat slab slides across the subdomain boundary on a frictional floor,
  carrying a cube held on it by static friction: the stretched tangential spring of the
  pair (and the slab's wall contact) must migrate with their particles. Run again with
  the contact histories left behind at migration (the bug this guards against), the
  result must be far off.

Rank 0 prints "ALL OK <case> <P> ranks ..." on success; any failure raises.
"""

import sys

import numpy as np
from mpi4py import MPI

from sqdem import Material, Simulation, Superquadric

case = sys.argv[1]
world = MPI.COMM_WORLD
rank, size = world.rank, world.size
grain = Material(2500.0, 5e7, 0.3, 0.6, 0.5, 0.05)


def build(comm, **extra):
    rng = np.random.default_rng(3)  # the same particles on every rank, in both simulations
    if case == "settle":
        sim = Simulation(((0.0, 0.0, 0.0), (0.12, 0.06, 0.16)), dt=2e-5, comm=comm, debug_checks=True, **extra)
        for point, normal in (((0, 0, 0), (0, 0, 1)), ((0, 0, 0), (1, 0, 0)), ((0.12, 0, 0), (-1, 0, 0)),
                              ((0, 0, 0), (0, 1, 0)), ((0, 0.06, 0), (0, -1, 0))):  # fmt: skip
            sim.add_wall(point, normal, grain)
        grid = np.stack(np.meshgrid(np.arange(8), np.arange(4), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
        x = 0.0075 + grid * (0.015, 0.015, 0.02) + rng.uniform(-1e-3, 1e-3, (len(grid), 3))
        shapes = [
            Superquadric((0.005, 0.005, 0.005), (4.0, 4.0)),
            Superquadric((0.006, 0.004, 0.004), (2.0, 2.0)),
            Superquadric((0.005, 0.004, 0.003), (6.0, 3.0)),
            Superquadric((0.005, 0.005, 0.005), (2.0, 2.0)),
        ]
        q = rng.standard_normal((len(x), 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        v = rng.uniform(-0.3, 0.3, (len(x), 3))
        for k, shape in enumerate(shapes):
            rows = np.arange(len(x)) % len(shapes) == k
            sim.add_particles(shape, grain, x[rows], q[rows], v[rows])
        return sim
    if case == "periodic":
        sim = Simulation(((0.0, 0.0, 0.0), (0.1, 0.08, 0.06)), periodic=(True, True, True), dt=2e-5, gravity=(0, 0, 0),
                         comm=comm, debug_checks=True, **extra)  # fmt: skip
        grid = np.stack(np.meshgrid(np.arange(10), np.arange(8), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
        x = 0.005 + grid * 0.01 + rng.uniform(-5e-4, 5e-4, (len(grid), 3))
        q = rng.standard_normal((len(x), 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        v = rng.uniform(-1.5, 1.5, (len(x), 3))
        w = rng.uniform(-20.0, 20.0, (len(x), 3))
        half = np.arange(len(x)) % 2 == 0
        sim.add_particles(Superquadric((0.004, 0.004, 0.004), (4.0, 4.0)), grain, x[half], q[half], v[half], w[half])
        sim.add_particles(Superquadric((0.0045, 0.0035, 0.003), (2.0, 2.0)), grain, x[~half], q[~half], v[~half],
                          w[~half])  # fmt: skip
        return sim
    if case == "slide":
        sim = Simulation(((0.0, 0.0, 0.0), (0.2, 0.05, 0.05)), dt=1e-5, comm=comm, processor_grid=(size, 1, 1)
                         if comm.size > 1 else None, debug_checks=True, **extra)  # fmt: skip
        floor = Material(2500.0, 5e7, 0.3, 0.6, 0.2)  # the slab slides on it; the cube sticks to the slab
        sim.add_wall((0, 0, 0), (0, 0, 1), floor)
        slab = Superquadric((0.02, 0.015, 0.004), (4.0, 4.0))
        cube = Superquadric((0.005, 0.005, 0.005), (4.0, 4.0))
        # resting overlaps (m g / k) are tiny; start them touching and sliding
        sim.add_particles(slab, grain, [[0.085, 0.025, 0.004 - 2e-6]], velocities=[[1.5, 0.0, 0.0]])
        sim.add_particles(cube, grain, [[0.08, 0.025, 0.008 + 0.005 - 4e-6]], velocities=[[1.5, 0.0, 0.0]])
        return sim
    if case == "mesh":
        damped = Material(2500.0, 5e7, 0.3, 0.1, 0.5)
        sim = Simulation(((0.0, 0.0, -0.01), (0.16, 0.06, 0.08)), dt=2e-5, comm=comm, debug_checks=True,
                         processor_grid=(size, 1, 1) if comm.size > 1 else None, **extra)  # fmt: skip
        u = np.linspace(0.0, 0.12, 13)
        rows = [[(x, 0.0, z), (x, 0.06, z)] for x, z in zip(u, 0.4 * np.abs(u - 0.06), strict=True)]
        vertices = np.array(rows, dtype=float).reshape(-1, 3)
        faces = [[2 * k, 2 * k + 2, 2 * k + 1] for k in range(12)]
        faces += [[2 * k + 1, 2 * k + 2, 2 * k + 3] for k in range(12)]
        sim.add_mesh((vertices, np.array(faces)), damped, offset=(0.01, 0.0, 0.0), velocity=(0.1, 0.0, 0.0))
        for point, normal in (((0, 0, 0), (0, 1, 0)), ((0, 0.06, 0), (0, -1, 0))):
            sim.add_wall(point, normal, damped)
        grid = np.stack(np.meshgrid(np.arange(8), np.arange(3), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
        x = (0.0175, 0.01, 0.0) + grid * (0.015, 0.02, 0.012)
        x[:, 2] += 0.4 * np.abs(x[:, 0] - 0.07) + 0.008 + rng.uniform(0.0, 1e-3, len(x))  # just above the trough
        q = rng.standard_normal((len(x), 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        shapes = [Superquadric((0.005, 0.005, 0.005), (4.0, 4.0)), Superquadric((0.006, 0.004, 0.004), (2.0, 2.0)),
                  Superquadric((0.005, 0.004, 0.003), (6.0, 3.0))]  # fmt: skip
        for k, shape in enumerate(shapes):
            chosen = np.arange(len(x)) % len(shapes) == k
            sim.add_particles(shape, damped, x[chosen], q[chosen])
        return sim
    if case == "blocks":  # stacks of e = 8 cubes sliding across the cut, their faces patches
        sim = Simulation(((0.0, 0.0, 0.0), (0.2, 0.05, 0.05)), dt=1e-5, comm=comm, contact_model="patch",
                         processor_grid=(size, 1, 1) if comm.size > 1 else None, debug_checks=True,
                         **extra)  # fmt: skip
        sim.add_wall((0, 0, 0), (0, 0, 1), Material(2500.0, 5e7, 0.3, 0.6, 0.2))
        a = 0.004
        x = [[0.06 + 0.01 * k, 0.025, a + (2 * a + 1e-6) * level - 1e-6] for k in range(4) for level in range(2)]
        axes = rng.standard_normal((len(x), 3))
        angles = rng.uniform(0.0, 2e-3, len(x))  # (nearly face to face: patches from the first touch)
        q = np.column_stack([np.cos(angles / 2), axes / np.linalg.norm(axes, axis=1, keepdims=True)
                             * np.sin(angles / 2)[:, None]])  # fmt: skip
        sim.add_particles(Superquadric((a, a, a), (8.0, 8.0)), grain, x, q, [[1.5, 0.0, 0.0]] * len(x))
        return sim
    if case == "lost":  # particles thrown out of an open box from every subdomain
        sim = Simulation(((0.0, 0.0, 0.0), (0.1, 0.1, 0.05)), dt=2e-5, comm=comm, debug_checks=True, **extra)
        sim.add_wall((0, 0, 0), (0, 0, 1), grain)
        grid = np.stack(np.meshgrid(np.arange(6), np.arange(6), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
        x = 0.0125 + grid * (0.015, 0.015, 0.012)
        v = np.column_stack([rng.uniform(-3, 3, (len(x), 2)), rng.uniform(0, 1, len(x))])
        sim.add_particles(Superquadric((0.004, 0.004, 0.004), (4.0, 4.0)), grain, x, velocities=v)
        return sim
    if case in ("grow", "compress"):  # a periodic gas of cubes and ellipsoids (compress's denser)
        sim = Simulation(((0.0, 0.0, 0.0), (0.06, 0.06, 0.06)), periodic=(True, True, True), dt=1.5e-5,
                         gravity=(0, 0, 0), comm=comm, debug_checks=True, **extra)  # fmt: skip
        grid = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(5), indexing="ij"), -1).reshape(-1, 3)
        x = 0.006 + grid * 0.012 + rng.uniform(-5e-4, 5e-4, (len(grid), 3))
        q = rng.standard_normal((len(x), 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        v = rng.uniform(-0.2, 0.2, (len(x), 3))
        size_factor = 1.0 if case == "grow" else 1.35
        half = np.arange(len(x)) % 2 == 0
        cube = Superquadric(tuple(size_factor * a for a in (0.003, 0.003, 0.003)), (4.0, 4.0))
        ellipsoid = Superquadric(tuple(size_factor * a for a in (0.004, 0.003, 0.0025)), (2.0, 2.0))
        sim.add_particles(cube, grain, x[half], q[half], v[half])
        sim.add_particles(ellipsoid, grain, x[~half], q[~half], v[~half])
        return sim
    raise SystemExit(f"unknown case {case!r}")


steps, every, tolerance = {"settle": (3000, 500, 3e-5), "periodic": (600, 50, 1e-4), "slide": (4000, 500, 1e-9),
                           "blocks": (4000, 500, 1e-9),
                           "lost": (1000, 100, 1e-5), "mesh": (4000, 250, 1e-8), "grow": (0, 1, 1e-9),
                           "compress": (0, 1, 3e-5)}[case]  # fmt: skip
parallel, serial, perturbed = build(world), build(MPI.COMM_SELF), build(MPI.COMM_SELF)
assert serial.comm.size == 1 and parallel.comm.size == size
x = perturbed.store.array("x")  # the envelope of round-off growth: one ulp in every position
x[:] = np.nextafter(x, np.inf)
scale = {"positions": 0.01, "velocities": 1.0, "angular_velocities": 100.0, "orientations": 1.0}


def difference(a, b) -> float:
    """The largest scaled difference between two states (positions in cm, velocities in
    m/s, angular velocities in 100 rad/s; periodic positions by minimum image)."""
    worst = 0.0
    for name, s in scale.items():
        d = a[name] - b[name]
        if name == "positions" and any(parallel.domain.periodic):
            d = parallel.domain.minimum_image(d)
        worst = max(worst, float(np.max(np.abs(d))) / s) if len(d) else worst
    return worst


if case in ("grow", "compress"):
    # the protocols (sqdem.prepare), collective: the same increments, the same stop, and states
    # as close as round-off growth lets them be; a protocol whose pressure or stop came from one
    # rank's contacts would differ at once (its servo strains, its increments) or hang. grow
    # (to phi = 0.45): 1.7e-11 against a one-ulp run's 6.4e-10. compress's servo feeds each
    # check's pressure, summed over the ranks in another order, back into the box: the parallel
    # run's difference is re-seeded at every check and grows past the one-ulp run's (1e-17 at
    # step 1220 to 1.3e-6 at 2820, the ulp run 5e-13 to 8e-8, the contact counts equal
    # throughout), hence a floor of 3e-5, as settle's; a pressure from one rank's contacts
    # would put the servo off: the contact counts differ (244 against 233 at the end)
    from sqdem.prepare import compress, grow

    def protocol(sim):
        if case == "grow":
            return grow(sim, 20.0, target_solid_fraction=0.45, keep=0.9)
        return compress(sim, 1e-4, rate=10.0, max_steps=3000)

    results = [protocol(sim) for sim in (parallel, serial, perturbed)]
    assert results[0]["stopped"] == results[1]["stopped"] and results[0]["steps"] == results[1]["steps"], results
    assert parallel.step == serial.step and serial.totals()["contacts"] > 0, serial.totals()
    assert parallel.totals()["contacts"] == serial.totals()["contacts"], (parallel.totals(), serial.totals())
    a, b, c = parallel.state(), serial.state(), perturbed.state()
    assert np.array_equal(a.ids, b.ids)
    worst, envelope = difference(a, b), difference(c, b) if np.array_equal(c.ids, b.ids) else 0.0
    p_par, p_ser = results[0]["reduced_pressure"], results[1]["reduced_pressure"]
    assert worst < max(tolerance, envelope), f"{case}: parallel and serial differ by {worst:.3g} (ulp {envelope:.3g})"
    # (the pressure the protocol measured: every rank's contacts; one rank's would be off by 20%)
    assert abs(p_par - p_ser) <= (1e-6 if case == "grow" else 1e-3) * p_ser, (p_par, p_ser)
    # the contact measurements of a parallel run: every rank's contacts gathered by id
    from sqdem.analysis import Packing, coordination, fabric

    z_par, z_ser = coordination(Packing.of(parallel)), coordination(Packing.of(serial))
    assert (z_par["z"], z_par["contacts"], z_par["rattlers"]) == (z_ser["z"], z_ser["contacts"], z_ser["rattlers"]), (
        z_par, z_ser)  # fmt: skip
    np.testing.assert_allclose(fabric(Packing.of(parallel)), fabric(Packing.of(serial)), rtol=0,
                               atol=max(1e-9, 10.0 * worst))  # (the states differ by worst)
    if rank == 0:
        print(f"ALL OK {case} {size} ranks: {results[1]['stopped']} after {results[1]['steps']} steps, phi "
              f"{results[1]['solid_fraction']:.4f}, p/E* {p_ser:.3g} (parallel {p_par:.3g}), difference {worst:.2g} "
              f"(one ulp: {envelope:.2g})")  # fmt: skip
    sys.exit(0)

worst, envelope = 0.0, 0.0
# (the one-ulp run is one sample of round-off growth; where it grows fast (mesh: particles tumbling in a
# moving trough, its rims), a contact decision flipped by round-off can put the parallel run a few times
# above it for a while: three times the envelope, and the contact counts compared while the runs agree)
growth = 3.0 if case == "mesh" else 1.0
most_wall_contacts, least_trough_fz = 0, 0.0
crossings = np.zeros((2, 3, 2), dtype=np.int64)  # (periodic face, subdomain face) x axis x (down, up)
before = parallel.state()
for _ in range(steps // every):
    parallel.run(every)
    serial.run(every)
    perturbed.run(every)
    a, b, c = parallel.state(), serial.state(), perturbed.state()
    assert np.array_equal(a.ids, b.ids), f"rank {rank}: ids differ ({len(a.ids)} vs {len(b.ids)})"
    worst = max(worst, difference(a, b))
    if np.array_equal(c.ids, b.ids):
        envelope = max(envelope, difference(c, b))
    assert worst < max(tolerance, growth * envelope), (
        f"{case}: parallel and serial differ by {worst:.3g} (scaled) at step "
        f"{parallel.step}; a one-ulp perturbation: {envelope:.3g}"
    )
    t_par, t_ser = parallel.totals(), serial.totals()
    if case != "mesh" or worst < 1e-6:
        assert t_par["contacts"] == t_ser["contacts"], (t_par, t_ser)
        assert t_par["wall_contacts"] == t_ser["wall_contacts"], (t_par, t_ser)
    loads_par, loads_ser = parallel.wall_loads(), serial.wall_loads()  # summed over ranks
    most_wall_contacts = max(most_wall_contacts, t_par["wall_contacts"])
    least_trough_fz = min(least_trough_fz, float(loads_par[0, 2])) if case == "mesh" else 0.0
    if worst < 1e-9:  # (impulsive loads follow a state that has drifted further only loosely)
        assert np.allclose(loads_par, loads_ser, rtol=1e-6, atol=1e-12), (loads_par, loads_ser)
    assert t_par["lost"] == t_ser["lost"] and parallel.lost_ids == serial.lost_ids
    assert case == "lost" or t_par["lost"] == 0
    if case == "periodic" and size > 1:  # which faces the particles crossed since the last sample
        step_move = parallel.domain.minimum_image(a.positions - before.positions)
        wrapped = np.round((before.positions + step_move - a.positions) / parallel.domain.length)
        c0 = np.array(np.unravel_index(parallel.comm.dec.owner(before.positions), parallel.comm.dec.grid)).T
        c1 = np.array(np.unravel_index(parallel.comm.dec.owner(a.positions), parallel.comm.dec.grid)).T
        for axis in range(3):
            crossings[0, axis] += (np.count_nonzero(wrapped[:, axis] < 0), np.count_nonzero(wrapped[:, axis] > 0))
            changed, way = c1[:, axis] != c0[:, axis], step_move[:, axis]
            crossings[1, axis] += (np.count_nonzero(changed & (way < 0)), np.count_nonzero(changed & (way > 0)))
    before = a

assert parallel.time_step_guidance() == serial.time_step_guidance()  # every rank's particles' kinds
extra = ""
if case == "periodic":  # particles crossed every periodic face and every cut, both ways
    split = [d for d in range(3) if size > 1 and parallel.comm.dec.grid[d] > 1]
    assert size == 1 or np.all(crossings[0] > 0) and np.all(crossings[1][split] > 0), crossings
    extra = f" crossings (periodic faces, subdomain faces) x axis x (-, +): {crossings.tolist()}"
if case == "lost":
    assert 10 < parallel.lost_particles < parallel.store.next_id, parallel.lost_particles
    extra = f" lost {parallel.lost_particles} of {parallel.store.next_id} (the same ids as in one process)"
if case == "settle" and size > 1:  # the bed sank into the lower subdomains: the boundaries followed
    counts = parallel.comm.counts(parallel.n_local)
    assert parallel.rebalances >= 1 and counts.max() <= 1.3 * counts.mean(), (parallel.rebalances, counts)
    extra = f" particles per rank {counts.tolist()}, z edges {np.round(parallel.comm.dec.edges[2], 4).tolist()}"
if case == "mesh":  # the particles rest in the moving trough, on every rank, and cross the cut with it
    assert most_wall_contacts > 20 and least_trough_fz < 0, (most_wall_contacts, least_trough_fz)
    extra = f" up to {most_wall_contacts} wall contacts, trough load fz down to {least_trough_fz:.3g} N"
if case == "blocks":  # the stacks crossed the cut as patches (the held model, its scale and the rocking
    # record migrating with the pair histories: a lost history would start a new patch, its twist and
    # rocking damping afresh)
    from sqdem.contact.history import PairHistory
    from sqdem.contact.laws.records import STATE_MODEL
    from sqdem.contact.patch import MODEL_PATCH

    st = parallel.state()
    assert st.positions[:, 0].min() > 0.1 + 0.004, f"the blocks did not all cross the cut (x {st.positions[:, 0]})"
    patches = int(np.count_nonzero(serial.history.data[:, PairHistory.STATE + STATE_MODEL] == MODEL_PATCH))
    assert patches == 4 and parallel.totals()["contacts"] == 4, (patches, parallel.totals())
    extra = f" {patches} face-to-face patches, the stacks at x = {np.round(st.positions[::2, 0], 4).tolist()}"
if case == "slide":
    st = parallel.state()
    x_slab = st.positions[0, 0]
    assert x_slab > 0.1 + 0.03, f"the slab did not cross the subdomain boundary (x = {x_slab:.3f} m)"
    assert parallel.totals()["contacts"] == 1 and parallel.totals()["wall_contacts"] == 1
    if size > 1:  # the same run with histories left behind at migration must be detectably wrong
        broken = build(world)
        migrate = broken.comm.exchange

        def leave_histories_behind(store, tables=()):
            migrate(store, ())
            return list(tables)

        broken.comm.exchange = leave_histories_behind
        broken.run(steps)
        c, b = broken.state(), serial.state()
        lost_spring = float(np.max(np.abs(c.velocities - b.velocities)))
        assert lost_spring > 1e3 * max(worst, 1e-12), f"dropping the springs changed the velocities by {lost_spring}"
        extra = f" without migrating the springs: {lost_spring:.2e} m/s off"
if rank == 0:
    print(
        f"ALL OK {case} {size} ranks, grid {getattr(parallel.comm, 'dec', None) and parallel.comm.dec.grid}, "
        f"worst scaled difference {worst:.2e} (one ulp: {envelope:.2e}), rebalances {parallel.rebalances}{extra}",
        flush=True,
    )
