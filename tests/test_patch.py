"""The patch contact model (sqdem.contact.patch), each against an independent reference:
Sneddon's exact punch solutions, conservation of energy and momentum, rigid-body statics
(a block at rest, its floor's load and centre of pressure, the friction angle, the
toppling angle) and Coulomb's sliding acceleration."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sqdem
from sqdem.contact.history import PairHistory
from sqdem.contact.laws.records import STATE_MODEL
from sqdem.contact.patch import MODEL_PATCH
from sqdem.rotation import axis_angle_to_quat, rotation_matrix

A = 5e-3  # the blocks' half-size (m): a 10 mm cube
E, NU = 1e7, 0.3
E_STAR = E / (2.0 * (1.0 - NU**2))
BOX = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))


def _sim(model="patch", dt=5e-6, gravity=(0.0, 0.0, -9.81), **kw):
    return sqdem.Simulation(box=BOX, dt=dt, gravity=gravity, contact_model=model, **kw)


def _sneddon(n: float, coefficient: float, delta: float) -> float:
    """Sneddon (1965): the force (N) of an axisymmetric punch z = coefficient r^n pressed by
    delta (m) into an elastic half-space of modulus E*: delta = coefficient a^n S_n,
    F = 2 E* a delta n / (n + 1), S_n = (sqrt(pi)/2) n Gamma(n/2) / Gamma((n+1)/2)."""
    s_n = 0.5 * math.sqrt(math.pi) * n * math.exp(math.lgamma(n / 2) - math.lgamma((n + 1) / 2))
    radius = (delta / (coefficient * s_n)) ** (1.0 / n)
    return 2.0 * E_STAR * radius * delta * n / (n + 1)


@pytest.mark.parametrize("n, tolerance", [(8.0, 0.045), (20.0, 0.02), (100.0, 0.07)])
def test_a_tablets_face_presses_as_sneddons_power_law_punch(n, tolerance):
    """A tablet (e1 = n, e2 = 2: round in plan, its end faces z = c (1 - (r/a)^n)^(1/n),
    i.e. z = c - (c / n a^n) r^n near the axis) pressed face-down into a floor: the floor's
    load is Sneddon's power-law punch, for n = 8 and 20 (the model's own departure from
    Sneddon is +3.1% and 0.0% there, the rest is the face grid) and near the flat punch (n =
    100: -5%). The point model, which sees a flat face as a clamped radius of curvature,
    is 3-20x too soft there."""
    material = sqdem.Material(2500.0, E, NU, 0.5, 0.0)
    tablet = sqdem.Superquadric((A, A, A), (n, 2.0))
    for delta in (1e-5, 5e-5):
        loads = {}
        for model in ("point", "patch"):
            sim = _sim(model, dt=1e-9, gravity=(0.0, 0.0, 0.0))
            sim.add_particles(tablet, material, [[0.0, 0.0, A - delta]])
            sim.add_wall([0, 0, 0], [0, 0, 1], material)
            sim.run(1)
            loads[model] = -sim.walls.loads[0, 2]
        reference = _sneddon(n, A / (n * A**n), delta)
        assert loads["patch"] == pytest.approx(reference, rel=tolerance)
        assert loads["point"] < 0.5 * reference


def _collision_energy(model, dt, kind):
    """Relative change of kinetic energy across an elastic, frictionless, gravity-free
    collision of e = 8 cubes, rotated and spinning: "faces" two cubes meeting 2 degrees off
    face to face; "plane" one falling 1 degree off face-down on a floor. Also returns the
    change of linear and angular momentum (about the origin) of the pair."""
    material = sqdem.Material(2500.0, E, NU, 1.0, 0.0)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))
    sim = _sim(model, dt=dt, gravity=(0.0, 0.0, 0.0))
    wall = kind in ("plane", "post", "drum")
    q1 = axis_angle_to_quat([0.3, 1.0, 0.2], math.radians(1.0 if wall else 2.0))
    if not wall:
        # the upper cube: 1 deg off its face, an edge (45 deg about x) or a corner (54 deg
        # about a horizontal diagonal) down
        axis, degrees = {"faces": ([1.0, -0.4, 0.1], 1.0), "edge": ([1.0, 0.1, 0.05], 45.0),
                         "corner": ([1.0, -0.9, 0.1], 54.0)}[kind]  # fmt: skip
        q2 = axis_angle_to_quat(axis, math.radians(degrees))
        top = cube.support(rotation_matrix(q1).T @ np.array([0.0, 0.0, 1.0]))[1]
        bottom = cube.support(rotation_matrix(q2).T @ np.array([0.0, 0.0, -1.0]))[1]
        sim.add_particles(cube, material, [[0, 0, 0], [0.3 * A, 0.2 * A, top + bottom + 0.05 * A]],
                          orientations=[q1, q2],
                          velocities=[[0, 0, 0.2], [0.01, 0, -0.2]],
                          angular_velocities=[[0.5, -1.0, 0.3], [-0.2, 0.4, 1.0]])  # fmt: skip
    else:  # a floor, or a cylinder about the y axis (R = 50 mm) with its top (a post) or bottom (a drum) at z = 0
        sim.add_particles(cube, material, [[0, 0, 1.1 * A]], orientations=[q1], velocities=[[0.02, 0, -0.2]],
                          angular_velocities=[[0.5, -1.0, 0.3]])  # fmt: skip
        if kind == "plane":
            sim.add_wall([0, 0, 0], [0, 0, 1], material)
        else:
            sim.add_cylinder([0, 0, -0.05 if kind == "post" else 0.05], [0, 1, 0], 0.05, material,
                             inside=kind == "drum")  # fmt: skip

    def momenta():
        st = sim.state()
        m = np.array([cube.mass(2500.0)] * len(st["ids"]))
        p = (m[:, None] * st["velocities"]).sum(axis=0)
        inertia = cube.inertia(2500.0)
        spin = sum(rotation_matrix(q) @ (inertia * (rotation_matrix(q).T @ w))
                   for q, w in zip(st["orientations"], st["angular_velocities"], strict=True))  # fmt: skip
        return p, np.cross(st["positions"], m[:, None] * st["velocities"]).sum(axis=0) + spin

    e0 = sum(sim.kinetic_energy())
    p0, l0 = momenta()
    sim.run(int(round(0.004 / dt)))
    assert sim.stats["wall_contacts" if wall else "contacts_made"] > 0
    assert not np.any(sim.contacts["overlap"] > 0)  # (apart again)
    p1, l1 = momenta()
    return (sum(sim.kinetic_energy()) - e0) / e0, p1 - p0, l1 - l0, np.abs(p0).max(), np.abs(l0).max()


@pytest.mark.parametrize(
    "kind, tolerance",
    [
        pytest.param("faces", 1e-6, marks=pytest.mark.long),  # (its pair loop's compile: 40 s, outside CI's budget)
        pytest.param("edge", 1e-5, marks=pytest.mark.long),  # (edges and corners: the point model's, as before)
        pytest.param("corner", 1e-6, marks=pytest.mark.long),
        ("plane", 1e-6),
        ("post", 1e-5),
        ("drum", 1e-6),
    ],
)
def test_elastic_face_collisions_conserve_energy_and_momentum(kind, tolerance):
    """Elastic frictionless collisions of e = 8 cubes nearly face to face (2 degrees apart,
    spinning), edge to face and corner to face, and of one nearly face-down on a floor,
    measured at 0.25 us: the kinetic energy after the collision is the one before to 1e-6
    for faces (measured 9.4e-8: the patch's force is the exact gradient of its energy, and
    the contact holds the patch from first touch to parting, its first and last micrometres
    an empty patch without force), for a corner (6e-8: the point contact with its radius
    held per contact), and to 1e-5 for an edge lying along a face (5.5e-6: a line contact,
    whose deepest point runs along the edge: a torque not smooth in the pose,
    docs/validation.md). On a cylinder (R = 50 mm): a drum (concave, the face touching
    near both rims) to 1e-6 (1.2e-8; the point model 3.1e-3), a post (convex: a line
    contact, the point model's) to 1e-5 (2.3e-6). The pair's linear and angular momentum
    to round-off."""
    change, dp, dl, p, l_scale = _collision_energy("patch", 2.5e-7, kind)
    assert abs(change) < tolerance
    if kind not in ("plane", "post", "drum"):
        assert np.abs(dp).max() < 1e-12 * max(p, 1e-12) + 1e-16
        assert np.abs(dl).max() < 1e-10 * l_scale


def _near_face_collision(model, dt, rng):
    """A random near-face elastic, frictionless collision of two e = 8 cubes, no gravity:
    both tilted 0-2.5 degrees about random axes, the upper one offset up to 0.4 a sideways,
    both spinning (each component up to 1 rad/s), meeting at 0.4 m/s. Returns the relative
    change of kinetic energy at the first parting (spun, they may meet again later),
    whether they parted within 5 ms, the contact's model switches (stats) and the models
    it was seen to hold (contact.patch.MODEL_*, every 25 us while in contact)."""
    material = sqdem.Material(2500.0, E, NU, 1.0, 0.0)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))

    def tilted():
        axis = rng.normal(size=3)
        return axis_angle_to_quat(axis / np.linalg.norm(axis), math.radians(rng.uniform(0.0, 2.5)))

    q1, q2 = tilted(), tilted()
    offset = rng.uniform(-0.4 * A, 0.4 * A, size=2)
    spins = rng.uniform(-1.0, 1.0, size=(2, 3))
    top = cube.support(rotation_matrix(q1).T @ np.array([0.0, 0.0, 1.0]))[1]
    bottom = cube.support(rotation_matrix(q2).T @ np.array([0.0, 0.0, -1.0]))[1]
    sim = _sim(model, dt=dt, gravity=(0.0, 0.0, 0.0))
    sim.add_particles(cube, material, [[0, 0, 0], [offset[0], offset[1], top + bottom + 0.02 * A]],
                      orientations=[q1, q2], velocities=[[0, 0, 0.2], [0, 0, -0.2]],
                      angular_velocities=spins)  # fmt: skip
    e0 = sum(sim.kinetic_energy())
    chunk = int(round(2.5e-5 / dt))
    models = set()
    for _ in range(int(round(0.005 / dt)) // chunk):
        sim.run(chunk)
        if np.any(sim.contacts["overlap"] > 0):
            models.add(float(sim.history.data[:, PairHistory.STATE + STATE_MODEL].max()))  # (one pair)
        if sim.stats["contacts_made"] and not np.any(sim.contacts["overlap"] > 0):
            break
    apart = not np.any(sim.contacts["overlap"] > 0)
    return (sum(sim.kinetic_energy()) - e0) / e0, apart, sim.stats["model_switches"], models


@pytest.mark.long
def test_random_near_face_collisions_conserve_energy():
    """Eight random near-face collisions (seed 0, _near_face_collision; docs/validation.md
    runs twelve, and 24 more): each contact that is a patch from first touch to parting
    (seen to hold no other model) keeps the kinetic energy to 1e-6 at 0.25 us (measured 5e-9-1.2e-7; before the
    held model, with the point model acting until a face sample was inside and the
    3-degree boundary crossed within a collision: up to 7e-2), and at most two switch: the
    sixth and seventh, point contacts at first touch (3.4 and 3.5 degrees) that roll onto
    their faces, whose joins are energy-continuous (the patch's energy scaled to the point
    model's there): 3e-4 (measured 9.9e-5 and 4.5e-5: the force's jump at the join)."""
    rng = np.random.default_rng(0)
    results = [_near_face_collision("patch", 2.5e-7, rng) for _ in range(8)]
    assert all(apart for _, apart, _, _ in results)
    patches = [abs(change) for change, _, switches, models in results if models == {MODEL_PATCH}]
    assert len(patches) >= 6 and all(switches == 0 for _, _, switches, models in results if models == {MODEL_PATCH})
    assert max(patches) < 1e-6
    assert all(abs(change) < 3e-4 for change, _, _, _ in results)


@pytest.mark.parametrize("ratio", [0.8, 0.3, 0.0125])
def test_the_rocking_rate_is_the_frequency_a_patch_rocks_at(ratio):
    """contact.patch.rocking_rate, fed a rocking w(t) = W sin(Omega t) about a fixed axis
    and one of constant size about a turning axis (a wobble), measures Omega, for Omega from
    near the pair's own rate down to 1/80 of it (a tower's sway): over the last two of eight
    periods (the estimate starts at the pair's rate and its means have a memory of one
    period) the wobble's estimate lies within 1% of Omega, the fixed axis's within 10% (the
    one-period means leave a ripple: measured 8.7%) and within 1% on average. A rocking
    slower than ROCKING_RATE_FLOOR x the pair's rate is measured at that floor."""
    from sqdem.contact.laws.records import ROCKING_WIDTH
    from sqdem.contact.patch import ROCKING_RATE_FLOOR, rocking_rate

    own, dt = 1500.0, 2e-5
    omega = ratio * own
    for wobble in (False, True):
        record = np.zeros(ROCKING_WIDTH)
        estimates = []
        steps = int(8 * 2 * math.pi / omega / dt)
        for n in range(steps):
            phase = omega * n * dt
            if wobble:
                w = (1e-2 * math.cos(phase), 1e-2 * math.sin(phase), 0.0)
            else:
                w = (0.6e-2 * math.sin(phase), 0.8e-2 * math.sin(phase), 0.0)
            estimates.append(rocking_rate(record, *w, own, dt))
        late = np.array(estimates[3 * steps // 4 :]) / omega - 1.0
        assert np.abs(late).max() < (0.01 if wobble else 0.1)
        assert abs(late.mean()) < 0.01
    record = np.zeros(ROCKING_WIDTH)
    slow = ROCKING_RATE_FLOOR * own / 3.0
    for n in range(int(8 * 2 * math.pi / slow / dt)):
        estimate = rocking_rate(record, 1e-2 * math.sin(slow * n * dt), 0.0, 0.0, own, dt)
    assert estimate == pytest.approx(ROCKING_RATE_FLOOR * own)


def _cube_in_drum(model, radius, wall="drum", tilt=1e-3, restitution=0.3, mu=0.5, drop=1e-6, speed=0.0):
    """An e = 8 cube set face-down (tilted by ``tilt`` rad about x) at the bottom of a drum
    (a cylinder of ``radius`` about the y axis, the cube inside; its bottom at z = -0.9 m),
    or on the floor plane tangent to it there, ``drop`` above it, falling at ``speed``."""
    material = sqdem.Material(2500.0, E, NU, restitution, mu)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))
    sim = _sim(model)
    sim.add_particles(cube, material, [[0, 0, -0.9 + A + drop]], orientations=[axis_angle_to_quat([1, 0, 0], tilt)],
                      velocities=[[0, 0, -speed]])  # fmt: skip
    if wall == "drum":
        sim.add_cylinder([0, 0, -0.9 + radius], [0, 1, 0], radius, material, inside=True)
    else:
        sim.add_wall([0, 0, -0.9], [0, 0, 1], material)
    return sim, cube


def test_a_cube_in_a_drum_rests_on_its_two_rims():
    """A face of a cube in a drum (R = 50 mm) touches it along two strips near its rims (the
    chord's sagitta, 0.25 mm, is far more than the overlap). The point model keeps one
    contact per particle and wall, the deepest point, which jumps from rim to rim: the cube
    rocks (measured 0.25 rad/s at 0.2 s). The patch takes the face's whole depth field in the
    cylinder: at rest, |w| < 1e-6 rad/s by 0.2 s (measured 9e-15), the drum carrying the
    weight (1e-9) with the centre of pressure under the centre of mass (1e-9 m)."""
    sim, cube = _cube_in_drum("patch", 0.05)
    sim.run(40000)
    assert _spin(sim) < 1e-6
    loads, x = sim.walls.loads[0], sim.state()["positions"][0]
    weight = cube.mass(2500.0) * 9.81
    assert -loads[2] == pytest.approx(weight, rel=1e-9)
    assert abs(loads[0]) < 1e-9 * weight and abs(loads[1]) < 1e-9 * weight
    # the torque about the drum's axis point (0, 0, -0.85) of the vertical load at the centre of pressure
    assert abs(-loads[4] / loads[2] - x[0]) < 1e-9


def test_a_face_in_a_huge_drum_is_a_face_on_a_plane():
    """The cylinder's depth is exact: a cube dropped 1 degree off face-down at 0.05 m/s into
    a drum of radius 1000 m bounces and settles as on the plane tangent to it: the heights
    agree to 20 nm through the fall, the bounces and the first rocking (to 0.02 s; measured
    15 nm: the drum lies a^2 / 2R = 12.5 nm above the plane at the face's rims, where the
    tilted face touches) and at rest (from 0.035 s; 1.4 nm), the spins to 1% to 0.02 s.
    Between, as the rocking dies, the motion is sensitive to nanometres (measured 108 nm
    apart at 0.03 s; the plane's own run dropped from 5 nm higher moves 16-93 nm there)."""
    runs = []
    for wall in ("drum", "plane"):
        sim, _ = _cube_in_drum("patch", 1000.0, wall, tilt=math.radians(1.0), drop=2e-7, speed=0.05)
        heights, spins = [], []
        for _ in range(8):
            sim.run(1000)
            heights.append(sim.state()["positions"][0, 2])
            spins.append(_spin(sim))
        runs.append((np.array(heights), np.array(spins)))
    (h_drum, w_drum), (h_plane, w_plane) = runs
    compared = [0, 1, 2, 3, 6, 7]
    np.testing.assert_allclose(h_drum[compared], h_plane[compared], rtol=0, atol=2e-8)
    np.testing.assert_allclose(w_drum[:4], w_plane[:4], rtol=1e-2)


def _floor_mesh(x_range, y_range, cells, z):
    """A flat floor mesh at height z (m) over x_range x y_range (m): cells x cells
    rectangles, each two triangles (upward normals)."""
    xs, ys = np.linspace(*x_range, cells + 1), np.linspace(*y_range, cells + 1)
    xx, yy = np.meshgrid(xs, ys, indexing="ij")
    vertices = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
    faces = []
    for i in range(cells):
        for j in range(cells):
            a, b = i * (cells + 1) + j, (i + 1) * (cells + 1) + j
            faces += [[a, b, b + 1], [a, b + 1, a + 1]]
    return vertices, np.array(faces)


def _add_floor(sim, floor, material):
    """The floor at z = -0.9 m: "plane" (a plane wall), or a mesh (vertices, faces)."""
    if isinstance(floor, str):
        sim.add_wall([0, 0, -0.9], [0, 0, 1], material)
    else:
        sim.add_mesh(floor, material)


def _cube_dropped_on(model, floor, x0=0.0):
    """An e = 8 cube dropped 1 degree off face-down (about x) at 0.05 m/s, 0.2 um above
    ``floor`` (_add_floor); its (heights (m), spins (rad/s)) every 1000 steps over 0.04 s."""
    material = sqdem.Material(2500.0, E, NU, 0.3, 0.5)
    sim = _sim(model)
    cube, q = sqdem.Superquadric((A, A, A), (8.0, 8.0)), axis_angle_to_quat([1, 0, 0], math.radians(1.0))
    reach_down = cube.support(rotation_matrix(q).T @ np.array([0.0, 0.0, -1.0]))[1]
    sim.add_particles(cube, material, [[x0, 0.0, -0.9 + reach_down + 2e-7]], orientations=[q],
                      velocities=[[0.0, 0.0, -0.05]])  # fmt: skip
    _add_floor(sim, floor, material)
    heights, spins = [], []
    for _ in range(8):
        sim.run(1000)
        heights.append(sim.state()["positions"][0, 2])
        spins.append(_spin(sim))
    return np.array(heights), np.array(spins)


def test_a_face_on_a_flat_mesh_is_a_face_on_a_plane():
    """A flat triangulated floor is a plane: a cube dropped 1 degree off face-down onto a
    mesh floor whose triangles' edges run under its face (3 x 3 squares of 8 mm, 18
    triangles) bounces and settles as on a plane wall, heights to 1e-12 m and spins to 1e-9
    relative (the same patch: the face's footprint lies on the mesh's coplanar faces). The
    point model on the same mesh moves differently (its deepest point jumps across the
    face), so the mesh's contact is the patch's, not the point model's."""
    mesh = _floor_mesh((-0.012, 0.012), (-0.012, 0.012), 3, -0.9)
    h_plane, w_plane = _cube_dropped_on("patch", "plane")
    h_mesh, w_mesh = _cube_dropped_on("patch", mesh)
    np.testing.assert_allclose(h_mesh, h_plane, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w_mesh, w_plane, rtol=1e-9)
    _, w_point = _cube_dropped_on("point", mesh)
    assert np.abs(w_point - w_plane).max() > 0.1 * np.abs(w_plane).max()


def _cube_tipped_on(floor):
    """An e = 8 cube resting face-down on ``floor`` (as _cube_dropped_on) under a torque
    about x growing at 0.01 N m/s from 10 ms (its tipping torque m g a is 1.2e-4 N m): it
    rolls over its rounded face onto its edge, about 11 degrees by 60 ms. Returns its tilts
    (rad) every 200 steps and the model switches counted by then."""
    material = sqdem.Material(2500.0, E, NU, 0.3, 0.5)
    sim = _sim("patch")
    sim.add_particles(sqdem.Superquadric((A, A, A), (8.0, 8.0)), material, [[0.0, 0.0, -0.9 + A - 1e-6]])
    _add_floor(sim, floor, material)
    sim.add_force(lambda t, ids, *_: (np.zeros((len(ids), 3)), np.tile([0.01 * max(t - 0.01, 0.0), 0.0, 0.0],
                                                                       (len(ids), 1))))  # fmt: skip
    tilts, switches = [], []
    for _ in range(60):  # 60 ms
        sim.run(200)
        tilts.append(_tilts(sim)[0])
        switches.append(sim.stats["model_switches"])
    return np.array(tilts), np.array(switches)


def test_a_face_rolling_onto_its_edge_on_a_mesh_holds_its_patch_as_on_a_plane():
    """A cube tipped slowly over its face onto its edge on a flat mesh floor moves as on a
    plane wall (tilts to 1e-10 rad over 60 ms, to 11 degrees): its patch is held to
    FACE_ANGLE_HELD on the mesh too, and the one switch to the point model comes past 6
    degrees on both. (When the mesh decided its face contacts with FACE_ANGLE, the patch
    became the point model's at 3.06 degrees there, and the cube was at 45 degrees by 60 ms
    against the plane's 11.)"""
    mesh = _floor_mesh((-0.012, 0.012), (-0.012, 0.012), 3, -0.9)
    tilt_plane, switches_plane = _cube_tipped_on("plane")
    tilt_mesh, switches_mesh = _cube_tipped_on(mesh)
    np.testing.assert_allclose(tilt_mesh, tilt_plane, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(switches_mesh, switches_plane)
    assert switches_plane[-1] == 1 and math.degrees(tilt_plane[-1]) > 10.0
    first = np.argmax(switches_plane > 0)
    assert math.degrees(tilt_plane[first - 1]) < 6.0 < math.degrees(tilt_plane[first])
    assert math.degrees(tilt_plane[first - 1]) > 5.0


def test_a_face_over_a_mesh_rim_keeps_the_point_contact():
    """A cube whose face reaches past the mesh's rim (the floor ends 2 mm beyond its
    centre, its face 5 mm) is not a face on a plane (part of the face has no floor under
    it): the patch model's run is the point model's, bit for bit, not the plane's."""
    mesh = _floor_mesh((-0.012, 0.002), (-0.012, 0.012), 4, -0.9)
    h_patch, w_patch = _cube_dropped_on("patch", mesh)
    h_point, w_point = _cube_dropped_on("point", mesh)
    np.testing.assert_array_equal(h_patch, h_point)
    np.testing.assert_array_equal(w_patch, w_point)


def test_spheres_and_ellipsoids_keep_the_point_contact():
    """Curved bodies have no faces: with contact_model = "patch" a run of spheres and
    ellipsoids on a floor is bit-identical to the point model's (Hertz's limits are
    unchanged; their tests hold as they are)."""
    material = sqdem.Material(2500.0, E, NU, 0.5, 0.4)
    finals = []
    for model in ("point", "patch"):
        sim = _sim(model, dt=2e-6)
        sim.add_particles(sqdem.Superquadric.sphere(A), material, [[0, 0, A - 1e-6], [3 * A, 0, 1.2 * A]],
                          velocities=[[0.01, 0, 0], [0, 0, -0.1]])  # fmt: skip
        sim.add_particles(sqdem.Superquadric((A, 0.6 * A, 0.4 * A), (2.0, 2.0)), material, [[0, 3 * A, 0.5 * A]],
                          orientations=[axis_angle_to_quat([1, 1, 0], 0.3)])  # fmt: skip
        sim.add_wall([0, 0, 0], [0, 0, 1], material)
        sim.run(3000)
        finals.append(sim.state())
    for key in ("positions", "velocities", "angular_velocities", "orientations"):
        np.testing.assert_array_equal(finals[0][key], finals[1][key])


def test_the_patch_model_needs_hertz():
    """contact_model = "patch" with the Hooke law is refused with both settings named; an
    unknown model is refused with the choices."""
    with pytest.raises(ValueError, match="contact_model = 'patch' needs normal_model = 'hertz'.*'hooke'"):
        _sim(normal_model="hooke")
    with pytest.raises(ValueError, match=r"contact_model = 'area' is not one of \['point', 'patch'\]"):
        _sim("area")


# --- statics and dynamics on floors and inclines (-m long: 0.2-1 s of simulated time each, 3-6 min in all) ---
def _block_on_plane(model, degrees, e=8.0, mu=0.5, tilt=0.0, semi_axes=(A, A, A), restitution=0.3, dt=5e-6):
    """A block set face-down (tilted by ``tilt`` rad about y) on a plane, gravity tilted by
    the incline's angle (so that x points downhill)."""
    theta, g = math.radians(degrees), 9.81
    material = sqdem.Material(2500.0, E, NU, restitution, mu)
    block = sqdem.Superquadric(semi_axes, (e, e))
    sim = _sim(model, dt=dt, gravity=(g * math.sin(theta), 0.0, -g * math.cos(theta)))
    q = axis_angle_to_quat([0, 1, 0], tilt)
    sim.add_particles(block, material, [[0, 0, semi_axes[2] * (1 + tilt) - 1e-6]], orientations=[q])
    sim.add_wall([0, 0, 0], [0, 0, 1], material)
    return sim, block


def _spin(sim):
    return float(np.linalg.norm(sim.state()["angular_velocities"], axis=1).max())


@pytest.mark.long
@pytest.mark.parametrize("e", [8.0, 10.0, 20.0])
def test_a_cube_face_down_on_a_floor_comes_to_rest(e):
    """A cube (e = 8, 10, 20) set 1 mrad off face-down on a floor comes to rest: |w| < 1e-6
    rad/s after 0.3 s with no orientation drift to 0.5 s; the floor carries its weight
    (1e-9) with the centre of pressure under the centre of mass (1e-9 m)."""
    sim, cube = _block_on_plane("patch", 0.0, e=e, tilt=1e-3)
    sim.run(60000)
    assert _spin(sim) < 1e-6
    q0 = sim.state()["orientations"][0].copy()
    sim.run(40000)
    assert _spin(sim) < 1e-6
    assert np.abs(sim.state()["orientations"][0] - q0).max() < 1e-9
    loads, x = sim.walls.loads[0], sim.state()["positions"][0]
    weight = cube.mass(2500.0) * 9.81
    assert -loads[2] == pytest.approx(weight, rel=1e-9)
    # torque about the wall's point (the origin) of the force F = (0, 0, loads[2]) at r
    centre_x, centre_y = -loads[4] / loads[2], loads[3] / loads[2]
    assert abs(centre_x - x[0]) < 1e-9 and abs(centre_y - x[1]) < 1e-9


@pytest.mark.long
@pytest.mark.parametrize("degrees", [15.0, 21.8])
def test_a_cube_below_the_friction_angle_rests_on_the_incline(degrees):
    """An e = 8 cube (a = 5 mm, E = 10 MPa, restitution 0.3, mu = 0.5) set face-down on an
    incline below its friction angle (26.6 deg) comes to rest: |w| < 1e-3 rad/s within 0.2 s,
    < 1e-9 by 0.4 s, and no creep (1e-12 m) from 0.4 to 0.6 s. The point model rocks on,
    at 0.3 rad/s (docs/validation.md)."""
    sim, _ = _block_on_plane("patch", degrees)
    sim.run(40000)
    assert _spin(sim) < 1e-3
    sim.run(40000)
    assert _spin(sim) < 1e-9
    x0 = sim.state()["positions"][0].copy()
    sim.run(40000)
    assert np.abs(sim.state()["positions"][0] - x0).max() < 1e-12


@pytest.mark.long
def test_a_cube_above_the_friction_angle_slides_without_rocking():
    """At 35 deg (mu = 0.5) the cube slides with Coulomb's g (sin t - mu cos t) (0.5%) and
    |w| < 1e-3 rad/s from 0.15 s on."""
    theta, mu, g = math.radians(35.0), 0.5, 9.81
    sim, _ = _block_on_plane("patch", 35.0)
    sim.run(30000)
    times, xs, spins = [], [], []
    for _ in range(20):
        sim.run(1000)
        times.append(sim.time)
        xs.append(sim.state()["positions"][0, 0])
        spins.append(_spin(sim))
    accel = 2.0 * np.polyfit(times, xs, 2)[0]
    assert accel == pytest.approx(g * (math.sin(theta) - mu * math.cos(theta)), rel=5e-3)
    assert max(spins) < 1e-3


@pytest.mark.long
@pytest.mark.parametrize("tilt_deg, falls_over", [(44.5, False), (45.5, True)])
def test_a_cube_on_its_edge_falls_back_below_45_degrees_and_over_beyond(tilt_deg, falls_over):
    """An e = 8 cube balanced on an edge, tilted 44.5 deg (its centre of mass inside the
    edge) falls back onto its face, at 45.5 deg over onto the next one (the static
    threshold of a cube is 45 deg by symmetry); the patch takes over as the face lands."""
    theta = math.radians(tilt_deg)
    material = sqdem.Material(2500.0, E, NU, 0.3, 0.8)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))
    sim = _sim("patch", dt=5e-6)
    q = axis_angle_to_quat([0, 1, 0], theta)
    _, reach_down = cube.support(rotation_matrix(q).T @ np.array([0.0, 0.0, -1.0]))  # to just touch the floor
    sim.add_particles(cube, material, [[0, 0, reach_down - 1e-6]], orientations=[q])
    sim.add_wall([0, 0, 0], [0, 0, 1], material)
    sim.run(80000)  # 0.4 s
    q_end = sim.state()["orientations"][0]
    tilt_end = math.degrees(2.0 * math.atan2(q_end[2], q_end[0]))
    assert tilt_end == pytest.approx(90.0 if falls_over else 0.0, abs=0.5)
    assert _spin(sim) < 1e-3


def _tipping_angle_deg(half_width: float, half_height: float, e: float) -> float:
    """Rigid-body statics of a block (profile |x/w|^e + |z/h|^e = 1 in its x-z section) on
    an incline: resting on the surface point p, it is in equilibrium where the angle between
    the lever arm (centre to p) and the outward normal at p equals the incline's angle. As p
    moves from the bottom face's centre toward the downhill edge, that angle's first maximum
    is the steepest incline the block can stand on (atan(w/h) for a sharp block). Found
    here on a fine grid of the closed-form profile."""
    x = np.linspace(0.0, half_width, 400_001)[1:-1]
    depth = half_height * (1.0 - (x / half_width) ** e) ** (1.0 / e)
    normal_tilt = np.arctan2((x / half_width) ** (e - 1) / half_width, (depth / half_height) ** (e - 1) / half_height)
    angle = np.arctan(x / depth) - normal_tilt
    first_max = np.argmax(np.diff(angle) < 0.0)
    return math.degrees(angle[first_max])


def test_the_tipping_angle_reference_is_the_sharp_blocks_in_the_limit():
    """The statics reference above tends to atan(1/3) for a sharp 3:1 block (e -> infinity;
    17.10 deg at e = 100, 18.41 at 10 000)."""
    assert _tipping_angle_deg(1.0, 3.0, 10_000.0) == pytest.approx(math.degrees(math.atan(1.0 / 3.0)), abs=0.05)


@pytest.mark.long
@pytest.mark.parametrize("offset_deg, tips", [(-1.0, False), (2.0, True)])
def test_a_tall_block_tips_at_the_statics_angle(offset_deg, tips):
    """A tall block (5 x 5 x 15 mm half-sizes, e = 8, mu = 0.8: it cannot slide below
    38.7 deg) standing on its end on an incline 1 deg below the statics tipping angle (8.12
    deg for this superquadric, whose end face curves into its edges: 18.4 deg for a sharp
    block) settles on it; 2 deg above it tips over onto its side (measured: past 60 deg at
    0.6 s, the patch rocking slowly onto its rim rows until FACE_ANGLE_HELD, 6 deg, then the
    point model's edge). (At 1 deg above it comes to rest, tilted 1.9 deg, at 1.08 above it
    creeps over its rows, at 1.25 above it tips: the face grid's rows carry the load like a
    polygon's corners, and the rows at 5/12 and 7/12 of the half-width bracket the
    continuous critical point at 1/2, a polygon whose own tipping angle is 9.4 deg by the
    same statics; a 16 x 16 grid tips at 1 deg above, docs/validation.md.)"""
    critical = _tipping_angle_deg(A, 3 * A, 8.0)
    assert critical == pytest.approx(8.12, abs=0.01)
    sim, _ = _block_on_plane("patch", critical + offset_deg, e=8.0, mu=0.8, semi_axes=(A, A, 3 * A))
    sim.run(160000 if tips else 60000)
    tilt = math.degrees(_tilts(sim)[0])
    if tips:
        assert tilt > 60.0
    else:
        assert tilt < 1.0 and _spin(sim) < 1e-3


def _stack(model, n, dt=5e-6, friction=0.5, seed=1):
    """n e = 8 cubes stacked on a floor, each about 1 mrad (a random axis) and 0.1 mm
    (sideways) off, 1 um apart."""
    rng = np.random.default_rng(seed)
    material = sqdem.Material(2500.0, E, NU, 0.3, friction)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))
    sim = _sim(model, dt=dt)
    positions, orientations = [], []
    for k in range(n):
        off = rng.normal(size=2)
        off *= 1e-4 / np.linalg.norm(off)
        positions.append([off[0], off[1], A + (2 * A + 1e-6) * k - 1e-6])
        orientations.append(axis_angle_to_quat(rng.normal(size=3), 1e-3))
    sim.add_particles(cube, material, positions, orientations=orientations)
    sim.add_wall([0, 0, 0], [0, 0, 1], material)
    return sim


def _tilts(sim):
    """Each body's tilt (rad): the angle of its z axis from the vertical."""
    return np.array([math.acos(min(1.0, rotation_matrix(q)[2, 2])) for q in sim.state()["orientations"]])


@pytest.mark.long
def test_a_cube_on_a_cube_comes_to_rest():
    """Two e = 8 cubes stacked on a floor, each 1 mrad and 0.1 mm off: face on face and face
    on floor, they come to rest, |w| < 1e-6 rad/s by 0.4 s (measured 2.2e-15; the twist
    about the vertical too, which the patch's torsional spring holds: without it the top
    cube crept at 2e-6 rad/s), and their orientations stay unchanged (1e-9 from 0.4 to 0.5 s)."""
    sim = _stack("patch", 2)
    sim.run(80000)
    assert _spin(sim) < 1e-6
    before = sim.state()["orientations"].copy()
    sim.run(20000)
    assert _spin(sim) < 1e-6
    np.testing.assert_allclose(sim.state()["orientations"], before, rtol=0, atol=1e-9)


@pytest.mark.long
def test_a_tower_of_ten_cubes_comes_to_rest_within_one_second():
    """A tower of ten e = 8 cubes (each 1 mrad and 0.1 mm off, mu = 0.5) stands and comes to
    rest within 1 s: the largest |w| of its cubes below 1e-3 rad/s from 0.9 to 1 s
    (measured 4.6e-4; the point model chatters at 0.13 rad/s, and the patch's rocking
    dashpot fixed at each pair's own rate left the tower's sway, 80 times slower, at 1.7e-2:
    docs/validation.md), and its tilts do not grow (the largest in the second half-second
    below the largest in the first)."""
    sim = _stack("patch", 10)
    peaks, tilts = [], []
    for _ in range(100):  # 1 s in 0.01 s, |w| sampled every millisecond
        peak = 0.0
        for _ in range(10):
            sim.run(200)
            peak = max(peak, _spin(sim))
        peaks.append(peak)
        tilts.append(_tilts(sim).max())
    assert max(peaks[90:]) < 1e-3
    assert max(tilts[50:]) < max(tilts[:50])


@pytest.mark.long
def test_a_tower_pushed_at_its_foot_slides_as_one():
    """A tower of ten e = 8 cubes (each 1 mrad and 0.1 mm off), friction 0.1, settled for
    0.1 s, pushed at its bottom cube by a plane moving at 1 mm/s: the tower slides on the
    floor with the pusher, the bottom cube 0.4 mm in 0.5 s (to 5 um of the pusher's travel
    once in contact), and no cube slips off the one below: their positions relative to the
    bottom cube's change by less than 0.3 mm (measured 12-184 um: the tower leaning as it is
    pushed, docs/validation.md; a slipping stack at mu = 0.1 spreads by millimetres) and their
    tilts stay below 3e-3 rad."""
    sim = _stack("patch", 10, friction=0.1)
    sim.run(20000)
    start = sim.state()["positions"].copy()
    speed, gap = 1e-3, 20e-6
    material = sqdem.Material(2500.0, E, NU, 0.3, 0.1)
    face = start[0, 0] - A - gap - speed * sim.time  # (the wall's point is given at t = 0)
    sim.add_wall([face, 0, 0], [1, 0, 0], material, velocity=(speed, 0, 0),
                 bounds=((-np.inf, -np.inf, 0.0), (np.inf, np.inf, 2 * A)))  # fmt: skip
    for _ in range(5):
        sim.run(20000)
        x = sim.state()["positions"]
        relative = (x - x[0]) - (start - start[0])
        assert np.abs(relative[:, :2]).max() < 3e-4
        assert _tilts(sim).max() < 3e-3
    pushed = speed * 0.5 - gap
    assert x[0, 0] - start[0, 0] == pytest.approx(pushed, abs=5e-6)


def test_a_patch_run_resumes_bit_identically_from_a_checkpoint(tmp_path):
    """The patch's contact state (its incremental spring, the held a_eq) lives in the
    contact state columns every contact has, so a checkpoint carries it: two stacked cubes
    on a floor, patch model, continued from a checkpoint at step 1500, end bit-identical to
    the uninterrupted run (and the model is restored from the checkpoint)."""
    from sqdem.io.checkpoint import load_simulation, write_checkpoint

    whole = _stack("patch", 2)
    whole.run(3000)
    first = _stack("patch", 2)
    first.run(1500)
    write_checkpoint(tmp_path / "half.npz", first)
    resumed = load_simulation(tmp_path / "half.npz")
    assert resumed.contact_model == "patch"
    resumed.run(1500)
    for key in ("positions", "velocities", "angular_velocities", "orientations"):
        np.testing.assert_array_equal(whole.state()[key], resumed.state()[key])


def test_a_checkpoint_from_before_the_newest_contact_state_resumes(tmp_path):
    """A checkpoint written before the contact state had its last columns (the patch's
    rocking record, added after the twist spring, and the held model and its energy's
    scale, added after that: eight columns per contact, the pair history eleven) resumes:
    the contacts read as having no record and no model stored, and the run goes on as one
    whose records and models were reset at that step (a face contact decides anew: a
    patch). A history wider than today's is refused with a message naming it."""
    from sqdem.contact.laws.records import STATE_ROCKING, STATE_WIDTH
    from sqdem.io.checkpoint import load_simulation, write_checkpoint

    newest = STATE_WIDTH - STATE_ROCKING  # (the rocking record, the model and its scale: the last columns)
    first = _stack("patch", 2)
    first.run(1500)
    write_checkpoint(tmp_path / "now.npz", first)
    with np.load(tmp_path / "now.npz") as data:
        arrays = {k: data[k] for k in data.files if k != "checksum"}  # (files of then had none)
    old = dict(arrays, **{"sim/history.data": arrays["sim/history.data"][:, :-newest],
                          "sim/walls.state": arrays["sim/walls.state"][:, :-newest]})  # fmt: skip
    np.savez(tmp_path / "old.npz", **old)
    reset = _stack("patch", 2)
    reset.run(1500)
    assert np.any(reset.history.data[:, -newest:] != 0.0)  # (the pair's record and model are in use)
    reset.history.data[:, -newest:] = 0.0
    reset.walls._state[:, -newest:] = 0.0
    resumed = load_simulation(tmp_path / "old.npz")
    np.testing.assert_array_equal(resumed.history.data, reset.history.data)
    resumed.run(500)
    reset.run(500)
    np.testing.assert_array_equal(resumed.state()["angular_velocities"], reset.state()["angular_velocities"])
    width = 3 + STATE_WIDTH + 1  # (the warm start's three columns, the state's, one more)
    wide = dict(arrays, **{"sim/history.data": np.zeros((1, width))})
    np.savez(tmp_path / "wide.npz", **wide)
    with pytest.raises(ValueError, match=rf"pair history has shape \(1, {width}\)"):
        load_simulation(tmp_path / "wide.npz")


def test_a_patch_across_a_periodic_boundary_is_the_same_patch():
    """The patch runs on ghost rows as on owned ones (one ghost path for serial and MPI:
    their orientation, shape and inertia travel with them): an elastic face-to-face
    collision of two cubes across a periodic boundary gives the same relative motion as
    the same collision in the middle of the box (to 1e-9 of the speeds)."""
    material = sqdem.Material(2500.0, E, NU, 0.3, 0.3)
    cube = sqdem.Superquadric((A, A, A), (8.0, 8.0))
    q1 = axis_angle_to_quat([0.3, 1.0, 0.2], math.radians(1.5))
    q2 = axis_angle_to_quat([1.0, -0.4, 0.1], math.radians(1.0))
    half = 0.02
    finals = []
    for centre in (0.0, half):  # the pair in the middle, and straddling the boundary at x = +-half
        sim = sqdem.Simulation(box=((-half, -half, -half), (half, half, half)), periodic=(True, True, True),
                               dt=1e-6, gravity=(0.0, 0.0, 0.0), contact_model="patch")  # fmt: skip
        x1, x2 = centre - 1.06 * A, centre + 1.06 * A
        x2 = x2 - 2 * half if x2 > half else x2
        sim.add_particles(cube, material, [[x1, 0.0, 0.0], [x2, 0.2 * A, 0.1 * A]], orientations=[q1, q2],
                          velocities=[[0.2, 0.0, 0.0], [-0.2, 0.01, 0.0]],
                          angular_velocities=[[0.5, -1.0, 0.3], [-0.2, 0.4, 1.0]])  # fmt: skip
        sim.run(2500)
        assert sim.stats["contacts_made"] > 0 and not np.any(sim.contacts["overlap"] > 0)
        st = sim.state()
        finals.append(np.concatenate([st["velocities"].ravel(), st["angular_velocities"].ravel()]))
    np.testing.assert_allclose(finals[1], finals[0], rtol=0, atol=1e-9)
