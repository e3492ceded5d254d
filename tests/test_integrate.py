"""Rigid-body motion: translation, rotation schemes, conservation, lost particles."""

import logging

import numpy as np
import pytest

import sqdem
from sqdem import integrate
from sqdem.rotation import axis_angle_to_quat, random_quaternions, rotation_matrix

from .reference import free_rigid_body_reference, rotation_angle_between

MAT = sqdem.Material(density=1000.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.5)
BIG = ((-100.0, -100.0, -100.0), (100.0, 100.0, 100.0))
# three distinct principal moments: Ixx < Iyy < Izz
TUMBLER = sqdem.Superquadric((0.03, 0.02, 0.01), (4.0, 3.0))


def _single(shape, q0, omega_world, dt, scheme=None, gravity=(0, 0, 0)):
    kw = {} if scheme is None else {"rotation_integrator": scheme}
    sim = sqdem.Simulation(box=BIG, dt=dt, gravity=gravity, **kw)
    sim.add_particles(shape, MAT, [[0.0, 0.0, 0.0]], orientations=[q0], angular_velocities=[omega_world])
    return sim


# --- translation --------------------------------------------------------------------------
def test_free_fall_is_exact(rng):
    g = np.array([1.0, -2.0, -9.81])
    sim = sqdem.Simulation(box=BIG, dt=1e-3, gravity=g, allow_large_dt=True)  # (they never touch)
    x0 = rng.uniform(-1, 1, (20, 3))
    v0 = rng.uniform(-3, 3, (20, 3))
    sim.add_particles(sqdem.Superquadric((0.01, 0.02, 0.01), (4, 4)), MAT, x0, velocities=v0)
    sim.run(1500)
    t = sim.time
    assert t == pytest.approx(1.5, rel=1e-15) and sim.step == 1500
    st = sim.state()
    # exact up to the round-off of 3000 floating-point updates (~ n eps |v|)
    np.testing.assert_allclose(st["positions"], x0 + v0 * t + 0.5 * g * t * t, rtol=0, atol=2e-11)
    np.testing.assert_allclose(st["velocities"], v0 + g * t, rtol=0, atol=2e-11)


def test_external_force_hook_and_constant_torque_spin_up():
    """A constant torque about a principal axis: L = tau t, rotation angle = tau t^2 / (2 I)."""
    shape = TUMBLER
    izz = shape.inertia(MAT.density)[2]
    q0 = axis_angle_to_quat([1.0, -1.0, 0.5], 0.4)
    axis_world = rotation_matrix(q0)[:, 2]  # body z in the world
    tau = 3e-6 * axis_world
    force = np.array([0.0, 0.0, 1e-3])

    def hook(time, ids, x, v, q, omega):
        return np.broadcast_to(force, x.shape), np.broadcast_to(tau, x.shape)

    sim = _single(shape, q0, [0, 0, 0], dt=1e-3)
    sim.add_force(hook)
    sim.run(1000)
    t = sim.time
    st = sim.state()
    np.testing.assert_allclose(st["angular_momenta"][0], tau * t, rtol=1e-12)
    angle = 0.5 * np.linalg.norm(tau) * t * t / izz
    expected_q = axis_angle_to_quat(axis_world, angle)
    expected = np.array(
        [
            expected_q[0] * q0[0] - expected_q[1:] @ q0[1:],
            *(expected_q[0] * q0[1:] + q0[0] * expected_q[1:] + np.cross(expected_q[1:], q0[1:])),
        ]
    )
    assert rotation_angle_between(st["orientations"], expected[None])[0] < 1e-9
    m = shape.mass(MAT.density)
    np.testing.assert_allclose(st["positions"][0], 0.5 * force / m * t * t, rtol=1e-12)
    with pytest.raises(ValueError, match="callable"):
        sim.add_force(42)


# --- rotation: analytic and reference solutions ------------------------------------------------
@pytest.mark.parametrize("scheme", ["no_squish", "richardson"])
def test_symmetric_top_precession(scheme, rng):
    """Torque-free symmetric top (I1 = I2): the symmetry axis precesses about L at
    |L| / I1 on a cone of constant angle, and omega_body turns about the symmetry axis at
    (I3 - I1) / I1 * omega_3 (counter-clockwise seen from +z when positive)."""
    shape = sqdem.Superquadric((0.01, 0.01, 0.025), (3.0, 5.0))
    i1, i2, i3 = shape.inertia(MAT.density)
    assert i1 == pytest.approx(i2, rel=1e-14) and abs(i3 / i1 - 1) > 0.3
    q0 = random_quaternions(1, rng)[0]
    wb0 = np.array([3.0, -1.0, 8.0])
    dt, steps = 2e-4, 5000
    sim = _single(shape, q0, rotation_matrix(q0) @ wb0, dt, scheme)
    L = sim.state()["angular_momenta"][0]
    lhat = L / np.linalg.norm(L)
    e1 = np.cross(lhat, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(lhat, e1)
    phases, cones, body_phase = [], [], []
    for _ in range(10):
        sim.run(steps // 10)
        st = sim.state()
        r = rotation_matrix(st["orientations"][0])
        axis = r[:, 2]
        phases.append(np.arctan2(axis @ e2, axis @ e1))
        cones.append(axis @ lhat)
        wb = r.T @ st["angular_velocities"][0]
        body_phase.append(np.arctan2(wb[1], wb[0]))
    times = sim.dt * (steps // 10) * np.arange(1, 11)
    rate = np.polyfit(times, np.unwrap(phases), 1)[0]
    assert rate == pytest.approx(np.linalg.norm(L) / i1, rel=1e-6)
    np.testing.assert_allclose(cones, cones[0], atol=1e-9)
    body_rate = np.polyfit(times, np.unwrap(body_phase), 1)[0]
    assert body_rate == pytest.approx((i3 - i1) / i1 * wb0[2], rel=1e-6)


def _dzhanibekov_error(scheme, dt, t_end=20.0):
    """Largest orientation error (rad) over 1 s samples of a flip about the intermediate
    axis, against the tightly solved Euler equations."""
    q0 = axis_angle_to_quat([1.0, 2.0, 3.0], 0.7)
    wb0 = np.array([0.01, 2.0, 0.01])  # mostly about the intermediate axis
    times = np.arange(0.0, t_end + 0.5)
    q_ref, _ = free_rigid_body_reference(TUMBLER.inertia(MAT.density), q0, wb0, times)
    sim = _single(TUMBLER, q0, rotation_matrix(q0) @ wb0, dt, scheme)
    err = 0.0
    for k in range(1, len(times)):
        sim.run(round(1.0 / dt))
        err = max(err, rotation_angle_between(sim.state()["orientations"], q_ref[k : k + 1])[0])
    return err


def test_reference_solution_really_flips():
    q0 = np.array([1.0, 0, 0, 0])
    q, w = free_rigid_body_reference(TUMBLER.inertia(MAT.density), q0, [0.01, 2.0, 0.01], np.linspace(0, 20, 201))
    assert w[:, 1].max() > 1.9 and w[:, 1].min() < -1.9  # omega_y reverses: a flip


def test_dzhanibekov_default_is_second_order(record_property):
    dts = (4e-3, 2e-3, 1e-3)
    errors = [_dzhanibekov_error(integrate.DEFAULT_ROTATION, dt) for dt in dts]
    record_property("default_errors", errors)
    print("default scheme, max orientation error (rad) at dt =", dts, ":", errors)
    ratios = [errors[k] / errors[k + 1] for k in range(2)]
    assert all(3.6 < r < 4.4 for r in ratios), ratios  # error ~ dt^2
    assert errors[-1] < 1e-5


def test_dzhanibekov_seed_scheme_is_first_order_and_recorded(record_property):
    dts = (4e-3, 2e-3, 1e-3)
    seed = [_dzhanibekov_error("seed", dt) for dt in dts]
    record_property("seed_errors", seed)
    print("seed scheme (eqs. 11-14), max orientation error (rad) at dt =", dts, ":", seed)
    # the explicit first-order update loses the flip's phase: O(1) rad errors at every dt tried
    assert min(seed) > 0.5
    assert seed[-1] > 1e4 * _dzhanibekov_error(integrate.DEFAULT_ROTATION, 1e-3)


@pytest.mark.long  # (a long validation: 30 s; moved out of CI to make room for the patch model's tests)
def test_energy_drift_over_1e5_steps(record_property):
    """Torque-free tumbling, 10^5 steps of dt = 1e-3 s: the default (symplectic) keeps the
    energy error bounded; the seed scheme's drift is recorded."""
    q0 = axis_angle_to_quat([1.0, 2.0, 3.0], 0.7)
    w0 = rotation_matrix(q0) @ np.array([0.3, 2.0, 0.5])
    drift = {}
    for scheme in ("no_squish", "seed"):
        sim = _single(TUMBLER, q0, w0, 1e-3, scheme)
        e0 = sim.kinetic_energy()[1]
        worst = 0.0
        for _ in range(10):
            sim.run(10_000)
            worst = max(worst, abs(sim.kinetic_energy()[1] / e0 - 1))
        drift[scheme] = worst
        np.testing.assert_array_equal(sim.state()["angular_momenta"][0], sim.store.array("angmom")[0])
    record_property("energy_drift", drift)
    print("max |E/E0 - 1| over 1e5 steps:", drift)
    assert drift["no_squish"] < 1e-5
    assert drift["seed"] > 10 * drift["no_squish"]


# --- conservation ------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", sorted(integrate.ROTATION_SCHEMES))
def test_momenta_conserved_without_torque(scheme, rng):
    sim = sqdem.Simulation(box=BIG, dt=1e-4, gravity=(0, 0, 0), rotation_integrator=scheme)
    shapes = [TUMBLER, sqdem.Superquadric((0.01, 0.01, 0.01), (10, 10)), sqdem.Superquadric((0.005, 0.01, 0.02))]
    lattice = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)[:120] * 0.3 - 0.6
    for k, shape in enumerate(shapes):  # 30 cm apart: no contacts during the run
        sim.add_particles(shape, MAT, lattice[40 * k : 40 * (k + 1)], random_quaternions(40, rng),
                          rng.uniform(-1, 1, (40, 3)) * 1e-3, rng.uniform(-20, 20, (40, 3)))  # fmt: skip
    st0 = sim.state()
    m = sim.store.array("mass")[np.argsort(sim.store.array("id"))]

    def total_angular_momentum(st):
        parts = np.cross(st["positions"], m[:, None] * st["velocities"]) + st["angular_momenta"]
        return parts.sum(axis=0), np.abs(parts).sum()

    sim.run(2000)
    st1 = sim.state()
    np.testing.assert_array_equal(st1["angular_momenta"], st0["angular_momenta"])  # spin L: bit-exact
    np.testing.assert_array_equal(st1["velocities"], st0["velocities"])
    (l0, scale), (l1, _) = total_angular_momentum(st0), total_angular_momentum(st1)
    assert np.linalg.norm(l1 - l0) <= 1e-12 * scale  # round-off of 2000 position updates
    np.testing.assert_allclose(np.linalg.norm(st1["orientations"], axis=1), 1.0, atol=1e-14)
    # omega_world = R I^-1 R^T L stays consistent with the stored L
    r = rotation_matrix(st1["orientations"])
    inertia = sim.store.array("inertia")[np.argsort(sim.store.array("id"))]
    l_from_omega = np.einsum("nij,nj,nkj,nk->ni", r, inertia, r, st1["angular_velocities"])
    np.testing.assert_allclose(l_from_omega, st1["angular_momenta"], rtol=1e-10, atol=1e-18)


def test_kinetic_energy_independent(rng):
    sim = sqdem.Simulation(box=BIG, dt=1e-4, gravity=(0, 0, 0))
    q = random_quaternions(5, rng)
    v, w = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    sim.add_particles(TUMBLER, MAT, np.zeros((5, 3)), q, v, w)
    m, inertia = TUMBLER.mass(MAT.density), TUMBLER.inertia(MAT.density)
    trans = 0.5 * m * np.sum(v * v)
    rot = 0.0
    for qi, wi in zip(q, w, strict=True):
        r = rotation_matrix(qi)
        rot += 0.5 * wi @ (r @ np.diag(inertia) @ r.T) @ wi
    assert sim.kinetic_energy() == pytest.approx((trans, rot), rel=1e-12)


def test_parallel_and_serial_kernels_agree(rng):
    from sqdem.integrate import _first_half

    n = 5000
    args = [1e-4, 0, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), rng.standard_normal((n, 3)),
            rng.uniform(1, 2, n), random_quaternions(n, rng), rng.standard_normal((n, 3)),
            rng.standard_normal((n, 3)), rng.uniform(1, 2, (n, 3)), rng.uniform(1, 2, n),
            rng.uniform(0, 1, n)]  # fmt: skip
    a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
    b = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
    _first_half.serial(n, *a)
    _first_half.parallel(n, *b)
    for xa, xb in zip(a, b, strict=True):
        if isinstance(xa, np.ndarray):
            np.testing.assert_array_equal(xa, xb)


# --- box, lost particles, set-up -------------------------------------------------------------------
def test_lost_particles_are_counted_and_periodic_axes_wrap(caplog):
    # (dt = 1e-3 s is 183% of these particles' Rayleigh time; they never touch)
    sim = sqdem.Simulation(box=((0, 0, 0), (1, 1, 1)), periodic=(True, False, False), dt=1e-3, gravity=(0, 0, 0),
                           allow_large_dt=True)  # fmt: skip
    shape = sqdem.Superquadric((0.01, 0.01, 0.01))
    pos = [[0.5, 0.5, 0.5], [0.95, 0.5, 0.5], [0.5, 0.5, 0.95], [0.5, 0.05, 0.5]]
    vel = [[0, 0, 0], [1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]
    sim.add_particles(shape, MAT, pos, velocities=vel)
    with caplog.at_level(logging.WARNING, logger="sqdem"):
        sim.run(100)
    assert sim.n_particles == 2 and sim.lost_particles == 2 and sorted(sim.lost_ids) == [2, 3]
    assert "left the box" in caplog.text
    st = sim.state()
    np.testing.assert_array_equal(st["ids"], [0, 1])
    np.testing.assert_allclose(st["positions"][1], [0.05, 0.5, 0.5], atol=1e-12)  # wrapped through x
    # a particle placed outside along a non-periodic axis is an error naming it, not a loss
    with pytest.raises(ValueError, match=r"positions\[1\] = \[0.5, 0.5, 1.5\] m is outside the box along z: it "
                                         r"must be within \[0, 1\] m"):  # fmt: skip
        sim.add_particles(shape, MAT, [[0.5, 0.5, 0.5], [0.5, 0.5, 1.5]])
    assert sim.lost_particles == 2 and sim.n_particles == 2
    sim.add_particles(shape, MAT, [[1.5, 0.5, 0.5]])  # (along the periodic x it is wrapped in)
    assert sim.n_particles == 3 and sim.lost_particles == 2


def test_a_particle_on_a_walls_solid_side_is_an_error_naming_it():
    """Behind an unbounded plane, outside a drum, inside a post: refused at add_particles
    (naming the position and the wall) and at add_wall (naming the particle); a bounded
    plane's other side is allowed (particles may pass beside a bounded floor)."""
    shape = sqdem.Superquadric((0.01, 0.01, 0.01))
    sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=1e-4, gravity=(0, 0, 0))
    sim.add_wall([0, 0, 0], [0, 0, 1], MAT)
    with pytest.raises(ValueError, match=r"positions\[0\] = \[0, 0, -0.5\] m is on the solid side of wall 0 \(a "
                                         r"plane through \[0, 0, 0\] m with normal \[0, 0, 1\]\)"):  # fmt: skip
        sim.add_particles(shape, MAT, [[0, 0, -0.5]])
    sim.add_cylinder([0, 0, 0], [0, 0, 1], 0.5, MAT, inside=True)
    with pytest.raises(ValueError, match=r"solid side of wall 1 \(a cylinder of radius 0.5 m .* inside\)"):
        sim.add_particles(shape, MAT, [[0.6, 0, 0.5]])
    sim.add_particles(shape, MAT, [[0.1, 0, 0.5]])
    with pytest.raises(ValueError, match=r"wall 2 \(a cylinder of radius 0.2 m .* outside\) has particle id 0 at "
                                         r"\[0.1, 0, 0.5\] m on its solid side"):  # fmt: skip
        sim.add_cylinder([0, 0, 0], [0, 0, 1], 0.2, MAT, inside=False)
    assert len(sim.walls) == 2  # (the refused wall is not kept)
    sim.add_wall([0, 0, 0.8], [0, 0, 1], MAT, bounds=((-0.1, -0.1, 0.7), (0.1, 0.1, 0.9)))
    assert len(sim.walls) == 3


def test_mixtures_ids_and_default_orientation():
    sim = sqdem.Simulation(box=BIG, dt=1e-4)
    a = sim.add_particles(TUMBLER, MAT, np.zeros((3, 3)))
    b = sim.add_particles(sqdem.Superquadric((0.01, 0.01, 0.01)), MAT, np.ones((2, 3)))
    np.testing.assert_array_equal(a, [0, 1, 2])
    np.testing.assert_array_equal(b, [3, 4])
    st = sim.state()
    np.testing.assert_array_equal(st["orientations"], np.tile([1.0, 0, 0, 0], (5, 1)))
    assert len(sim.shapes) == 2 and len(sim.materials) == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(box=((0, 0, 0), (1, 1, 1)), dt=0.0), r"dt = 0.0"),
        (dict(box=((0, 0, 0), (1, 1, 1)), dt=-1e-5), r"dt = -1e-05"),
        (dict(box=((0, 0, 0), (1, 0, 1))), r"along y"),
        (dict(box=((0, 0, 0), (1, 1, 1)), gravity=(0, 0)), r"gravity"),
        (dict(box=((0, 0, 0), (1, 1, 1)), periodic=(True, False)), r"periodic"),
        (dict(box=((0, 0, 0), (1, 1, 1)), rotation_integrator="euler"), r"rotation_integrator = 'euler'"),
    ],
)
def test_simulation_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sqdem.Simulation(**kwargs)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("density", 0.0, r"density = 0.0 .*> 0"),
        ("youngs_modulus", -1.0, r"youngs_modulus = -1.0"),
        ("poisson_ratio", 0.5, r"poisson_ratio = 0.5 .*\(-1, 0.5\)"),
        ("restitution", 0.0, r"restitution = 0.0 .*\(0, 1\]"),
        ("restitution", 1.2, r"restitution = 1.2"),
        ("friction", -0.1, r"friction = -0.1"),
        ("rolling_friction", float("nan"), r"rolling_friction = nan"),
    ],
)
def test_material_validation(field, value, match):
    kw = dict(density=1000.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        sqdem.Material(**kw)


def test_half_angle_polynomials_match_libm():
    from numba import njit

    from sqdem.integrate import _half_angle_cos_sin

    f = njit(lambda a: _half_angle_cos_sin(a))
    for angle in np.concatenate([np.geomspace(1e-12, 3.0, 4000), -np.geomspace(1e-12, 3.0, 400), [0.0, 4e-3, 0.2]]):
        c, s = f(angle)
        assert abs(c - np.cos(angle / 2)) <= 2.3e-16 and abs(s - np.sin(angle / 2)) <= 2.3e-16 * max(abs(s), 1e-300)


def test_skin_set_by_the_first_particles_even_after_an_empty_start():
    sim = sqdem.Simulation(box=BIG, dt=1e-4, gravity=(0, 0, 0))
    sim.run(3)  # nothing to simulate yet
    sim.add_particles(TUMBLER, MAT, [[0.0, 0.0, 0.0]])
    sim.run(1)
    assert sim.neighbor.skin == pytest.approx(0.3 * TUMBLER.bounding_radius)
    sim2 = sqdem.Simulation(box=BIG, dt=1e-4, neighbor_skin=1e-3)
    sim2.add_particles(TUMBLER, MAT, [[0.0, 0.0, 0.0]])
    sim2.run(1)
    assert sim2.neighbor.skin == 1e-3
    with pytest.raises(ValueError, match="neighbor skin"):
        sqdem.Simulation(box=BIG, neighbor_skin=-1.0)
