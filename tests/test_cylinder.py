"""Cylinder walls (drums and posts) against independent references: the overlap against
a fine surface mesh of the particle, a ball rolling in a drum against the pendulum of
rolling without slipping, and a turning drum spinning a ball up, with the drum's torque
balancing the ball's angular momentum about the axis."""

import math

import numpy as np
import pytest

from sqdem import Material, Simulation, Superquadric
from sqdem.contact.narrow import TOUCHING
from sqdem.rotation import random_quaternions, rotation_matrix
from sqdem.walls.cylinder import cylinder_contact

SHAPES = [((0.004, 0.003, 0.002), (2.0, 2.0)), ((0.003, 0.003, 0.003), (4.0, 4.0)), ((0.004, 0.002, 0.002), (8.0, 3.0)),
          ((0.002, 0.002, 0.002), (2.0, 2.0))]  # fmt: skip


def _extent_from_mesh(shape, q, x, axis_point, axis, inside):
    """The largest (inside) or least (outside) distance of the particle's surface from the
    axis, from the vertices of a fine surface mesh (independent of the support function)."""
    vertices, _ = Superquadric(*shape).mesh(96)
    world = x + vertices @ rotation_matrix(q[None])[0].T
    rel = world - axis_point
    radial = rel - np.outer(rel @ axis, axis)
    r = np.linalg.norm(radial, axis=1)
    return r.max() if inside else r.min()


@pytest.mark.parametrize("inside", [True, False])
@pytest.mark.parametrize("shape", SHAPES, ids=[f"{s[0][0]}-{s[1][0]}-{s[1][1]}" for s in SHAPES])
def test_overlap_matches_the_surface_mesh(shape, inside):
    rng = np.random.default_rng(4)
    axis = np.array([0.3, -0.2, 1.0])
    axis /= np.linalg.norm(axis)
    point = np.array([0.01, -0.02, 0.005])
    radius = 0.03 if inside else 0.006
    s = (*shape[0], *shape[1])
    out = np.empty(13)
    checked = 0
    for q in random_quaternions(12, rng):
        # a centre whose particle crosses the surface: radial distance near the radius
        e1 = np.cross(axis, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        depth = rng.uniform(-0.5, 0.9) * min(shape[0])
        rho = radius - (max(shape[0]) - depth) if inside else radius + (max(shape[0]) - depth)
        x = point + rho * e1 + 0.01 * axis
        reference = _extent_from_mesh(shape, q, x, point, axis, inside)
        expected = reference - radius if inside else radius - reference
        status = cylinder_contact(tuple(x), tuple(q), s, *point, *axis, radius, inside, out)
        if expected > 1e-6 * max(shape[0]):
            assert status == TOUCHING
            # a mesh vertex is a surface point: the true extreme is at least as far (one-sided), and the
            # mesh comes within its resolution of it
            assert out[0] >= expected - 1e-12
            assert out[0] - expected < 2e-3 * max(shape[0])
            # the contact normal is radial (particle -> wall) and the deepest point is on the particle's surface
            deepest = out[7:10] - x
            body = rotation_matrix(q[None])[0].T @ deepest
            sq = Superquadric(*shape)
            assert abs(sq.inside_outside(body[None])[0] - 1.0) < 1e-9
            normal = out[1:4]
            assert abs(normal @ axis) < 1e-9 and abs(np.linalg.norm(normal) - 1.0) < 1e-12
            checked += 1
        elif expected < -1e-3 * max(shape[0]):
            assert status != TOUCHING
    assert checked >= 3


@pytest.mark.long  # (a long validation: 30 s; moved out of CI to make room for the patch model's tests)
def test_ball_rolls_in_a_drum_like_the_rolling_pendulum():
    """A ball released on the inside of a fixed drum (axis horizontal, friction high) rolls
    without slipping about the bottom: small oscillations have the period
    2 pi sqrt(7 (R - r) / (5 g)) of a rolling ball in a cylinder."""
    glass = Material(2500.0, 5e7, 0.3, 0.9, 1.0)
    big_r, r, g = 0.05, 0.004, 9.81
    sim = Simulation(((-0.06, -0.06, -0.01), (0.06, 0.06, 0.01)), gravity=(0.0, -g, 0.0), dt=1e-5)
    sim.add_cylinder((0, 0, 0), (0, 0, 1), big_r, glass, inside=True)
    angle = math.radians(8.0)
    centre = (big_r - r) * np.array([math.sin(angle), -math.cos(angle), 0.0])
    sim.add_particles(Superquadric.sphere(r), glass, [centre - 1e-7 * centre / np.linalg.norm(centre)])
    period = 2 * math.pi * math.sqrt(7 * (big_r - r) / (5 * g))
    times, phase = [], []
    steps = int(1.6 * period / sim.dt)
    chunk = 50
    for _ in range(steps // chunk):
        sim.run(chunk)
        x = sim.state().positions[0]
        times.append(sim.time)
        phase.append(math.atan2(x[0], -x[1]))
    phase = np.array(phase)
    crossings = [times[k] for k in range(1, len(phase)) if phase[k - 1] > 0 >= phase[k] or phase[k - 1] < 0 <= phase[k]]
    measured = 2 * (crossings[2] - crossings[1]) if len(crossings) >= 3 else 2 * (crossings[1] - crossings[0])
    # sliding (5/7 missing) would give the period 2 pi sqrt((R - r)/g), 15% shorter
    assert measured == pytest.approx(period, rel=0.02)
    assert sim.totals()["wall_contacts"] == 1


def test_turning_drum_spins_a_ball_up_and_the_torques_balance():
    """A ball at rest at the bottom of a drum turning at omega: friction spins it up (and
    lifts it) until it rolls on the drum without slipping, i.e. its surface at the contact
    moves with the drum's surface, omega d x P (not with a fixed wall), and it keeps rolling
    (a rolling pendulum about the bottom); the angular momentum the ball gains about the
    axis equals gravity's angular impulse less that of the torque on the drum (the wall
    loads)."""
    glass = Material(2500.0, 1e8, 0.3, 0.5, 0.3)
    big_r, r, omega = 0.05, 0.004, 2.0
    sim = Simulation(((-0.06, -0.06, -0.01), (0.06, 0.06, 0.01)), gravity=(0.0, -9.81, 0.0), dt=2e-6)
    drum = sim.add_cylinder((0, 0, 0), (0, 0, 1), big_r, glass, inside=True, angular_velocity=omega)
    sim.add_particles(Superquadric.sphere(r), glass, [[0.0, -(big_r - r) + 2e-7, 0.0]])
    sim.run(200)
    mass = sim.store.array("mass")[0]

    def axial_momentum():
        st = sim.state()
        return mass * np.cross(st.positions[0], st.velocities[0])[2] + st.angular_momenta[0, 2]

    def slip():
        st, c = sim.state(), sim.wall_contacts
        point = c["point"][0]
        ball = st.velocities[0] + np.cross(st.angular_velocities[0], point - st.positions[0])
        return np.linalg.norm(ball - np.cross([0.0, 0.0, omega], point))

    l0, impulse = axial_momentum(), 0.0
    assert slip() > 0.5 * omega * big_r  # slipping at first: the drum moves, the ball not yet
    gravity_impulse = 0.0
    for _ in range(2000):  # the torques about the axis: on the drum, and gravity's on the ball
        sim.run(5)
        impulse += sim.wall_loads()[drum, 5] * 5 * sim.dt
        gravity_impulse += mass * np.cross(sim.state().positions[0], sim.gravity)[2] * 5 * sim.dt
    # 0.02 s: past the slipping phase (the spin-up needs omega R / r / (mu g r / (0.4 r^2)) = 0.014 s)
    assert sim.totals()["wall_contacts"] == 1
    assert slip() < 0.01 * omega * big_r
    assert abs(sim.state().angular_velocities[0, 2]) > 0.4 * omega * big_r / r  # it rolls, it does not rest
    assert axial_momentum() - l0 == pytest.approx(gravity_impulse - impulse, rel=0.01)


def test_turning_paddle_pushes_with_its_surface_velocity():
    """A frictionless ball at rest, hit by a plane turning about an axis in it (a paddle):
    it leaves at (1 + e) times the paddle's surface speed where it struck, omega d, the wall
    velocity entering the damping at the contact point (restitution e = 0.5)."""
    ball_material = Material(2500.0, 1e8, 0.3, 0.5, 0.0)
    omega, d, r = 2.0, 0.05, 0.002
    sim = Simulation(((-0.1, -0.1, -0.1), (0.1, 0.1, 0.1)), gravity=(0.0, 0.0, 0.0), dt=1e-6)
    sim.add_wall((0, 0, 0), (0, 1, 0), ball_material, angular_velocity=(0.0, 0.0, omega), origin=(0, 0, 0))
    sim.add_particles(Superquadric.sphere(r), ball_material, [[d, r + 2e-4, 0.0]])
    sim.run(4000)  # the paddle reaches the ball after 2e-4 / (omega d) = 2 ms; contact lasts ~30 us
    v = sim.state().velocities[0]
    assert sim.totals()["wall_contacts"] == 0 and v[1] > 0
    speed_at_contact = omega * np.hypot(d, r)  # where the paddle met it (turned by r / d)
    assert np.linalg.norm(v) == pytest.approx(1.5 * speed_at_contact, rel=0.02)


def test_floor_load_is_the_weight_of_what_rests_on_it():
    glass = Material(2500.0, 1e7, 0.3, 0.5, 0.5)
    sim = Simulation(((-0.05, -0.05, -0.01), (0.05, 0.05, 0.05)), dt=1e-5)
    floor = sim.add_wall((0, 0, 0), (0, 0, 1), glass)
    side = sim.add_wall((0.01, 0, 0), (-1, 0, 0), glass)
    xs = np.array([[-0.01, 0.0, 0.0021], [0.0, 0.01, 0.0021], [-0.02, -0.01, 0.0031]])
    shapes = [Superquadric.sphere(0.002), Superquadric.sphere(0.002), Superquadric((0.003, 0.002, 0.003), (4, 4))]
    for shape, x in zip(shapes, xs, strict=True):
        sim.add_particles(shape, glass, [x])
    sim.run(30000)
    weight = sum(sim.store.array("mass")) * 9.81
    loads = sim.wall_loads()
    assert loads[floor, 2] == pytest.approx(-weight, rel=1e-3)  # pushed down by the weight
    assert np.allclose(loads[side], 0.0)  # nothing touches the side wall
    # torque about the floor's point (the origin): sum of x_i x (-m_i g z)
    lever = (
        np.cross(sim.state().positions, [0.0, 0.0, -9.81])
        * sim.store.array("mass")[np.argsort(sim.store.array("id"))][:, None]
    )
    assert loads[floor, 3:5] == pytest.approx(lever.sum(axis=0)[:2], rel=2e-2, abs=1e-9)


def test_hard_cases_of_the_angular_search():
    """Cases a coarse search gets wrong (review): a wide thin plate next to a thin post,
    whose positive arc is narrower than the sampling; a rod across a drum's axis, whose two
    ends are both local maxima. Exact answers from the axis-aligned geometry."""
    out = np.empty(13)
    plate = (1.0, 0.01, 0.3, 6.0, 6.0)  # semi-axes 1 m x 1 cm x 0.3 m
    identity = (1.0, 0.0, 0.0, 0.0)
    post = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.05)
    assert cylinder_contact((0.0, 0.07, 0.0), identity, plate, *post, False, out) != TOUCHING  # 0.06 from the axis
    assert cylinder_contact((0.0, 0.055, 0.0), identity, plate, *post, False, out) == TOUCHING
    assert out[0] == pytest.approx(0.005, abs=1e-9) and out[1:4] == pytest.approx(
        [0.0, -1.0, 0.0], abs=1e-6
    )  # (flat maxima: the angle only to sqrt(eps))  # towards the post
    rod = (0.45, 0.03, 0.03, 2.0, 2.0)
    drum = (0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.45)
    assert cylinder_contact((0.004, 0.0, 0.0), identity, rod, *drum, True, out) == TOUCHING
    assert out[0] == pytest.approx(0.004, abs=1e-9) and out[1:4] == pytest.approx(
        [1.0, 0.0, 0.0], abs=1e-6
    )  # (flat maxima: the angle only to sqrt(eps))


def test_long_blocky_particle_lying_in_a_narrow_drum_stays_finite():
    """A (0.03, 0.03, 0.2) m e = (8, 2) particle lying along the axis of a 0.2 m drum: its
    radius of curvature along the axis exceeds the drum's, and the effective radius must not
    become NaN (it did: 1 - r/R < 0)."""
    steel = Material(7800.0, 2e8, 0.3, 0.5, 0.3)
    sim = Simulation(((-0.25, -0.25, -0.3), (0.25, 0.25, 0.3)), gravity=(0.0, -9.81, 0.0), dt=2e-5)
    sim.add_cylinder((0, 0, 0), (0, 0, 1), 0.2, steel, inside=True)
    sim.add_particles(Superquadric((0.03, 0.03, 0.2), (8.0, 2.0)), steel, [[0.0, -0.169, 0.0]])
    sim.run(3000)
    st = sim.state()
    assert np.all(np.isfinite(st.positions)) and np.all(np.isfinite(st.velocities))
    assert sim.totals()["wall_contacts"] >= 1 and st.positions[0, 1] < -0.16  # it rests on the drum's bottom


@pytest.mark.parametrize("blockiness", [(4.0, 4.0), (8.0, 8.0), (6.0, 3.0)])
def test_followed_drum_contacts_match_the_full_search(blockiness):
    """Blocky bodies tumbling in a turning drum: each step's wall contacts, followed from
    last step's normal (CYLINDER_FOLLOW_BRACKET), equal the cold search's (the sampled
    window and Brent's method) at the same poses, overlap within 1e-12 of the size."""
    m = Material(2500.0, 5e6, 0.3, 0.5, 0.5)
    big_r, a = 0.02, 0.002
    shape = Superquadric((a, 0.8 * a, 0.6 * a), blockiness)
    sim = Simulation(((-0.025, -0.025, -0.005), (0.025, 0.025, 0.005)), gravity=(0.0, -9.81, 0.0), dt=1e-5)
    sim.add_cylinder((0, 0, 0), (0, 0, 1), big_r, m, inside=True, angular_velocity=8.0)
    rng = np.random.default_rng(3)
    sim.add_particles(shape, m, [[-0.006, -0.016, 0.0], [0.0, -0.0165, 0.0], [0.006, -0.016, 0.0]],
                      random_quaternions(3, rng))  # fmt: skip
    row = (*shape.semi_axes, *shape.blockiness)
    sim.run(1500)  # they fall onto the drum (2 mm)
    compared = 0
    for _ in range(300):
        sim.run(3)
        st, c = sim.state(), sim.wall_contacts
        for k in range(len(c["overlap"])):
            i = int(np.flatnonzero(st.ids == c["ids"][k])[0])
            out = np.empty(13)
            assert cylinder_contact(tuple(st.positions[i]), tuple(st.orientations[i]), row, 0.0, 0.0, 0.0, 0.0, 0.0,
                                    1.0, big_r, True, out) == TOUCHING  # fmt: skip
            assert abs(out[0] - c["overlap"][k]) <= 1e-12 * a
            assert np.linalg.norm(out[1:4] - c["normal"][k]) < 1e-6
            compared += 1
    assert compared > 150
