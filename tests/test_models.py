"""Normal contact force: Hertz against analytic impacts, restitution, conservation."""

import numpy as np
import pytest
from scipy import integrate

import sqdem
from sqdem.contact import laws
from sqdem.contact.laws import hertz
from sqdem.materials import effective_modulus, rayleigh_time
from sqdem.rotation import random_quaternions

BOX = ((-0.1, -0.1, -0.1), (0.1, 0.1, 0.1))


def _head_on(shape_a, shape_b, mat, speed, dt, axis=(1.0, 0.0, 0.0), reach=None, **kw):
    """Two bodies approaching along ``axis`` at +-speed/2, just apart; returns
    (max overlap, contact duration, relative speed after, sim, peak force)."""
    axis = np.asarray(axis, dtype=float)
    # (the laws are validated up to 10 m/s, where the overlap passes the health check's
    # default 30% of the radius)
    sim = sqdem.Simulation(box=BOX, dt=dt, gravity=(0, 0, 0), max_overlap_fraction=1.0, **kw)
    ra, rb = reach if reach is not None else (shape_a.bounding_radius, shape_b.bounding_radius)
    sim.add_particles(shape_a, mat, [-axis * (ra + 1e-7)], velocities=[axis * speed / 2])
    sim.add_particles(shape_b, mat, [axis * (rb + 1e-7)], velocities=[-axis * speed / 2])
    max_overlap, duration, peak = _run_through_contact(sim, lambda: sim.contacts)
    v = sim.state()["velocities"]
    return max_overlap, duration, float((v[1] - v[0]) @ axis), sim, peak


def _run_through_contact(sim, contacts):
    """Step until a contact has begun and ended; (max overlap, duration, peak force)."""
    max_overlap, steps, started, peak = 0.0, 0, False, 0.0
    for _ in range(200_000):
        sim.run(1)
        c = contacts()
        if len(c["overlap"]):
            started = True
            steps += 1
            max_overlap = max(max_overlap, c["overlap"].max())
            peak = max(peak, c["force"].max())
        elif started:
            break
    return max_overlap, steps * sim.dt, peak


def test_hertz_spheres_head_on_matches_analytic():
    r, mat = 1e-3, sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)
    ball = sqdem.Superquadric.sphere(r)
    m = ball.mass(mat.density)
    e_star = effective_modulus(5e6, 0.3, 5e6, 0.3)
    for speed in (0.05, 1.0):
        delta_max, t_c = hertz.reference(r / 2, e_star, m / 2, speed)
        overlap, duration, v_after, _, _ = _head_on(ball, ball, mat, speed, dt=t_c / 2000)
        assert overlap == pytest.approx(delta_max, rel=1e-3)
        assert duration == pytest.approx(t_c, rel=2e-3)
        assert v_after == pytest.approx(speed, rel=1e-3)  # elastic: rebounds at the same speed


def test_hooke_spheres_head_on_matches_analytic():
    """Hooke (linear) spheres: at the characteristic velocity the maximum overlap equals
    Hertz's analytic one (that is how LIGGGHTS sets k_n); the spring is then
    k = m* v^2 / delta^2, and at any speed the contact lasts pi sqrt(m*/k) and reaches
    v sqrt(m*/k) (harmonic oscillator)."""
    r, mat = 1e-3, sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)
    ball = sqdem.Superquadric.sphere(r)
    m_eff = ball.mass(mat.density) / 2
    e_star = effective_modulus(5e6, 0.3, 5e6, 0.3)
    v_char = 0.5
    delta_char, _ = hertz.reference(r / 2, e_star, m_eff, v_char)
    k = m_eff * v_char**2 / delta_char**2
    t_c = np.pi * np.sqrt(m_eff / k)
    for speed in (0.02, v_char, 3.0):
        overlap, duration, v_after, _, _ = _head_on(ball, ball, mat, speed, dt=t_c / 2000, normal_model="hooke",
                                                    hooke_velocity=v_char)  # fmt: skip
        assert overlap == pytest.approx(speed * np.sqrt(m_eff / k), rel=1e-3)
        assert duration == pytest.approx(t_c, rel=2e-3)
        assert v_after == pytest.approx(speed, rel=1e-3)


@pytest.mark.parametrize("normal_model", ["hertz", "hooke"])
@pytest.mark.parametrize("restitution", [0.1, 0.5, 0.9])
def test_restitution_achieved_across_speeds(restitution, normal_model):
    mat = sqdem.Material(2500.0, 5e6, 0.3, restitution, 0.0)
    ball = sqdem.Superquadric.sphere(1e-3)
    achieved = []
    for speed in (0.01, 0.1, 1.0, 10.0):
        m = ball.mass(mat.density)
        # (the Hooke contact at speed v lasts as long as Hertz's at the characteristic 1 m/s)
        _, t_c = hertz.reference(0.5e-3, effective_modulus(5e6, 0.3, 5e6, 0.3), m / 2,
                                        speed if normal_model == "hertz" else 1.0)  # fmt: skip
        _, _, v_after, _, _ = _head_on(ball, ball, mat, speed, dt=t_c / 1000, normal_model=normal_model)
        achieved.append(v_after / speed)
    np.testing.assert_allclose(achieved, restitution, rtol=0.01)


def test_restitution_on_a_wall_and_mixing():
    steel = sqdem.Material(7800.0, 2e8, 0.3, 0.8, 0.0)
    rubber = sqdem.Material(1100.0, 5e6, 0.45, 0.4, 0.0)
    ball = sqdem.Superquadric.sphere(2e-3)
    sim = sqdem.Simulation(box=BOX, dt=2e-7, gravity=(0, 0, 0))
    sim.add_particles(ball, rubber, [[0, 0, 2.001e-3]], velocities=[[0, 0, -0.5]])
    sim.add_wall([0, 0, 0], [0, 0, 1], steel)
    sim.run(20000)
    v = sim.state()["velocities"][0, 2]
    assert v == pytest.approx(0.5 * np.sqrt(0.8 * 0.4), rel=0.01)  # geometric-mean mixing rule
    sim2 = sqdem.Simulation(box=BOX, dt=2e-7, gravity=(0, 0, 0))
    sim2.add_particles(ball, rubber, [[0, 0, 2.001e-3]], velocities=[[0, 0, -0.5]])
    sim2.add_wall([0, 0, 0], [0, 0, 1], steel)
    sim2.set_pair(rubber, steel, restitution=0.7)
    sim2.run(20000)
    assert sim2.state()["velocities"][0, 2] == pytest.approx(0.35, rel=0.01)
    assert sim.stats["wall_contacts"] > 0


def test_liggghts_head_on_case():
    """LIGGGHTS' figures with its default radius (volume-equivalent), damping and force
    limit (limitForce off: the damped force may pull at the end): a = b = 2 mm, c = 4 mm,
    e = 4, E = 1e7 Pa, nu = 0.3, e = 0.5, +-0.1 m/s, 2500 kg/m^3: peak force 0.0880 N,
    897 us of contact, restitution 0.500 (LIGGGHTS' closed-form damping). With the force
    clipped (sqdem's default) the overlap lasts 890 us, the force 730 us, and the pair
    rebounds at 0.550."""
    shape = sqdem.Superquadric((2e-3, 2e-3, 4e-3), (4.0, 4.0))
    mat = sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.5)
    for limit in (False, True):
        _, duration, v_after, sim, peak = _head_on(shape, shape, mat, 0.2, 1e-7, axis=np.array([0, 0, 1.0]),
                                                   reach=(4e-3, 4e-3), contact_radius="volume_equivalent",
                                                   damping="liggghts", limit_normal_force=limit)  # fmt: skip
        assert peak == pytest.approx(0.0880, rel=0.005)
        if not limit:
            assert duration == pytest.approx(897e-6, rel=0.002)
            assert v_after / 0.2 == pytest.approx(0.500, abs=1e-3)
        else:
            assert duration == pytest.approx(890e-6, rel=0.002)
            assert v_after / 0.2 == pytest.approx(0.550, abs=2e-3)


def test_ellipsoid_tip_on_wall_uses_tip_curvature():
    """An ellipsoid falling tip-first on a wall: Hertz with the tip's radius of curvature
    b^2/a (the default curvature radius), not the volume-equivalent radius."""
    a, b = 3e-3, 1e-3
    ell = sqdem.Superquadric((b, b, a))
    mat = sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)
    speed = 0.2
    m = ell.mass(mat.density)
    e_star = effective_modulus(5e6, 0.3, 5e6, 0.3)
    delta_max, t_c = hertz.reference(b * b / a, e_star, m, speed)
    sim = sqdem.Simulation(box=BOX, dt=t_c / 2000, gravity=(0, 0, 0))
    sim.add_particles(ell, mat, [[0, 0, a + 1e-8]], velocities=[[0, 0, -speed]])
    sim.add_wall([0, 0, 0], [0, 0, 1], mat)
    overlap, duration, _ = _run_through_contact(sim, lambda: sim.wall_contacts)
    assert overlap == pytest.approx(delta_max, rel=2e-3)
    assert duration == pytest.approx(t_c, rel=3e-3)
    assert sim.state()["velocities"][0, 2] == pytest.approx(speed, rel=1e-3)


ELASTIC = sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)


def _oblique_collision(rng, contact_radius="curvature", mat=ELASTIC):
    """Two rotated, spinning blocky superquadrics, apart at the start, about to collide
    (elastic and frictionless by default); returns the simulation."""
    shapes = [
        sqdem.Superquadric((1e-3, 0.6e-3, 1.4e-3), (6.0, 3.0)),
        sqdem.Superquadric((0.8e-3, 1.2e-3, 1e-3), (2.0, 8.0)),
    ]
    q = random_quaternions(2, rng)
    sim = sqdem.Simulation(box=BOX, dt=2e-7, gravity=(0, 0, 0), contact_radius=contact_radius)
    sim.add_particles(shapes[0], mat, [[-1.5e-3, 0.3e-3, 0.1e-3]], [q[0]], [[0.3, 0.0, 0.02]], [[5, -3, 2.0]])
    sim.add_particles(shapes[1], mat, [[1.5e-3, -0.2e-3, 0.0]], [q[1]], [[-0.3, 0.05, 0.0]], [[-2, 4, 1.0]])
    sim.run(0)
    assert not len(sim.contacts["overlap"])  # no stored elastic energy at the start
    return sim


@pytest.mark.parametrize("contact_radius", ["curvature", "volume_equivalent"])
def test_oblique_elastic_collision_conserves_energy(rng, contact_radius):
    """Kinetic energy before and after the collision (both bodies apart, so no elastic
    energy is stored) agree to 1e-6 (the requirement is 1%), in five random trials."""
    for trial in range(5):
        sim = _oblique_collision(rng, contact_radius)
        e0 = sum(sim.kinetic_energy())
        touched = False
        for _ in range(400):
            sim.run(50)
            touched |= bool(len(sim.contacts["overlap"]))
            if touched and not len(sim.contacts["overlap"]):
                break
        assert touched and not len(sim.contacts["overlap"]), trial
        assert sim.stats["contacts"] > 500, trial
        assert sum(sim.kinetic_energy()) == pytest.approx(e0, rel=1e-6), trial


def test_oblique_collision_conserves_momenta(rng):
    """With damping, friction and rolling resistance off-centre forces and couples act."""
    mat = sqdem.Material(2500.0, 5e6, 0.3, 0.6, 0.5, rolling_friction=0.1)
    for trial in range(3):
        sim = _oblique_collision(rng, mat=mat)
        shapes = sim.shapes
        m = np.array([shapes[0].mass(mat.density), shapes[1].mass(mat.density)])

        def momenta(st, m=m):
            p = (m[:, None] * st["velocities"]).sum(axis=0)
            parts = np.cross(st["positions"], m[:, None] * st["velocities"]) + st["angular_momenta"]
            return p, parts.sum(axis=0), np.abs(parts).sum()

        st0 = sim.state()
        p0, l0, l_scale = momenta(st0)
        sim.run(20000)
        p1, l1, _ = momenta(sim.state())
        assert sim.stats["contacts"] > 100, trial  # they did collide
        np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-14 * np.abs(m[:, None] * st0["velocities"]).sum())
        np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-11 * l_scale)  # round-off of 20 000 steps


# --- damping_beta against the collision integrated here, in SI units -------------------------
#: the head-on collision of two 1 mm glass balls (E = 5 MPa, nu = 0.3): R* = r/2, m* = m/2
_R_EFF = 0.5e-3
_E_EFF = 1.0 / (2.0 * (1.0 - 0.3**2) / 5e6)
_M_EFF = 2500.0 * 4.0 / 3.0 * np.pi * 1e-3**3 / 2.0


def _hertz_force(beta):
    """sqdem's damped Hertz law (its contact-model docstring), written out (N):
    4/3 E* sqrt(R* d) d + 2 sqrt(5/6) |beta| sqrt(2 E* sqrt(R* d) m*) d', before the clip."""

    def force(d, rate):
        root = np.sqrt(_R_EFF * d)
        return 4.0 / 3.0 * _E_EFF * root * d + 2.0 * np.sqrt(5.0 / 6.0) * abs(beta) * np.sqrt(
            2.0 * _E_EFF * root * _M_EFF) * rate  # fmt: skip

    return force


def _hooke_force(beta, velocity=1.0):
    """LIGGGHTS' hooke law (N): k d + 2 |beta| sqrt(k m*) d', with k the spring whose maximum
    overlap at ``velocity`` is Hertz's: k = 16/15 sqrt(R*) E* (15 m* v^2 / (16 sqrt(R*) E*))^(1/5)."""
    root_r = np.sqrt(_R_EFF)
    k = 16.0 / 15.0 * root_r * _E_EFF * (15.0 * _M_EFF * velocity**2 / (16.0 * root_r * _E_EFF)) ** 0.2

    def force(d, rate):
        return k * d + 2.0 * abs(beta) * np.sqrt(k * _M_EFF) * rate

    return force


def _collision_restitution(force, speed, clip=True):
    """Rebound over impact speed of m* d'' = -F(d, d') from d = 0, d' = speed (m/s), with
    the force clipped at zero (``clip``: no tension; once it would pull, the bodies fly apart
    at constant speed) or not (the linear spring-dashpot of the closed form), integrated by
    DOP853 until the overlap d is back to 0: the relative speed there over the impact speed."""

    def rhs(_t, y):
        f = force(max(y[0], 0.0), y[1])
        return [y[1], -(max(f, 0.0) if clip else f) / _M_EFF]

    def back(_t, y):
        return y[0]

    back.terminal, back.direction = True, -1
    delta_max = (15.0 * _M_EFF * speed**2 / (16.0 * _E_EFF * np.sqrt(_R_EFF))) ** 0.4  # Hertz's, undamped
    sol = integrate.solve_ivp(rhs, (0.0, 1e4 * delta_max / speed), [0.0, speed], method="DOP853", events=back,
                              rtol=1e-12, atol=[1e-12 * delta_max, 1e-12 * speed])  # fmt: skip
    assert sol.status == 1, sol.message  # ended at the event: the bodies parted
    return -sol.y_events[0][0][1] / speed


@pytest.mark.parametrize("normal_model", ["hertz", "hooke"])
def test_damping_law_written_here_is_the_simulations(normal_model):
    """The force laws integrated here are the ones the simulation applies: the normal force
    of two of these balls overlapping by d at overlap rate d' (approaching: > 0; parting
    fast: the clip gives 0), from run(0) (the current state's forces)."""
    mat = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.0)
    beta = laws.damping_beta(0.5, "calibrated", normal_model)
    law = (_hertz_force if normal_model == "hertz" else _hooke_force)(beta)
    for d, rate in ((1e-6, 0.3), (2e-5, -0.01), (5e-6, 0.0), (1e-6, -3.0)):
        sim = sqdem.Simulation(box=BOX, dt=1e-7, gravity=(0, 0, 0), normal_model=normal_model, hooke_velocity=1.0)
        sim.add_particles(sqdem.Superquadric.sphere(1e-3), mat, [[-1e-3 + d / 2, 0, 0], [1e-3 - d / 2, 0, 0]],
                          velocities=[[rate / 2, 0, 0], [-rate / 2, 0, 0]])  # fmt: skip
        sim.run(0)
        assert sim.contacts["overlap"][0] == pytest.approx(d, rel=1e-9)
        assert sim.contacts["force"][0] == pytest.approx(max(law(d, rate), 0.0), rel=1e-9, abs=1e-15), (d, rate)
    assert law(1e-6, -3.0) < 0.0  # (the last one was clipped)


@pytest.mark.parametrize("model", ["hertz", "hooke"])
@pytest.mark.parametrize("restitution", [0.02, 0.3, 0.5, 0.9])
def test_calibrated_damping_gives_its_restitution(model, restitution):
    """damping_beta's beta (default "calibrated"), put in the collision integrated here (SI
    units, the no-tension clip), rebounds at the requested restitution at every impact speed
    (Hertz: the damping is built to be scale-free; Hooke: a linear law is). The tolerance is
    30x the agreement measured (3e-10: the two integrations' errors)."""
    beta = laws.damping_beta(restitution, "calibrated", model)
    assert beta < 0.0
    law = _hertz_force if model == "hertz" else _hooke_force
    for speed in (0.01, 1.0, 10.0):
        assert _collision_restitution(law(beta), speed) == pytest.approx(restitution, abs=1e-8), speed


def _clipped_linear_restitution(z):
    """Closed form of the clipped linear spring-dashpot x'' = -x - 2 z x' (x(0) = 0, x'(0) = 1):
    under-damped (z < 1), x = exp(-z t) sin(w t)/w with w = sqrt(1 - z^2), and the force
    x + 2 z x' = exp(-z t) ((1 - 2 z^2) sin(w t)/w + 2 z cos(w t)) first vanishes at
    w t = pi - atan2(2 z w, 1 - 2 z^2); over-damped, the same with sinh, cosh, w = sqrt(z^2 - 1):
    tanh(w t) = 2 z w / (2 z^2 - 1). The restitution is -x' there (the bodies then part)."""
    if z < 1.0:
        w = np.sqrt(1.0 - z * z)
        t = (np.pi - np.arctan2(2.0 * z * w, 1.0 - 2.0 * z * z)) / w
        return -np.exp(-z * t) * (np.cos(w * t) - z / w * np.sin(w * t))
    w = np.sqrt(z * z - 1.0)
    t = np.arctanh(2.0 * z * w / (2.0 * z * z - 1.0)) / w
    return -np.exp(-z * t) * (np.cosh(w * t) - z / w * np.sinh(w * t))


def test_calibrated_damping_matches_the_clipped_oscillator_closed_form():
    """The substitution x = (5 s^2 / 4)^(2/5) turns the phase-plane equation of the damped
    Hertz collision, dv/dx = -(x^(3/2) + sqrt(5) z x^(1/4) v)/v, into the linear one,
    dv/ds = -(s + 2 z v)/v, with the force zero at the same points: the Hertz law with LIGGGHTS'
    damping has exactly the restitution of a linear spring-dashpot of damping ratio z = |beta|,
    clipped or not. So the calibrated beta of both models is the root of the closed form
    above (to the 1e-9 of damping_beta's integration and root finding)."""
    from scipy import optimize

    for e in (0.02, 0.05, 0.3, 0.5, 0.9):
        z = optimize.brentq(lambda z, e=e: _clipped_linear_restitution(z) - e, 1e-9, 20.0, xtol=1e-15, rtol=1e-15)
        for model in ("hertz", "hooke"):
            assert -laws.damping_beta(e, "calibrated", model) == pytest.approx(z, rel=1e-8), (e, model)
        # the identity itself, integrated: Hertz without the clip at LIGGGHTS' beta gives back e
        beta = laws.damping_beta(e, "liggghts")
        assert _collision_restitution(_hertz_force(beta), 1.0, clip=False) == pytest.approx(e, abs=1e-9)


def test_liggghts_damping_is_the_linear_closed_form():
    """damping="liggghts" is LIGGGHTS' beta = ln e / sqrt(ln^2 e + pi^2): for a linear
    spring-dashpot whose force may turn tensile the restitution is exp(-pi z / sqrt(1 - z^2))
    with damping ratio z = |beta|, so that collision (integrated here, unclipped) gives back e.
    With the no-tension clip the dashpot's pull at the end is lost and the rebound is faster:
    0.5 requested gives 0.550283 (the clipped oscillator's closed form; the integrated Hooke and
    Hertz collisions, the latter by the identity above); the calibrated beta is therefore stronger."""
    assert laws.damping_beta(1.0) == 0.0 and laws.damping_beta(1.0, "liggghts", "hooke") == 0.0
    for e in (0.1, 0.5, 0.9):
        beta = laws.damping_beta(e, "liggghts", "hooke")
        assert beta == laws.damping_beta(e, "liggghts", "hertz")  # the closed form knows no normal model
        z = -beta
        assert np.exp(-np.pi * z / np.sqrt(1 - z * z)) == pytest.approx(e, rel=1e-12)
        for speed in (0.1, 3.0):
            assert _collision_restitution(_hooke_force(beta), speed, clip=False) == pytest.approx(e, abs=1e-9)
            assert _collision_restitution(_hooke_force(beta), speed) == pytest.approx(_clipped_linear_restitution(z),
                                                                                      abs=1e-9)  # fmt: skip
        assert -laws.damping_beta(e, "calibrated", "hooke") > z
        assert -laws.damping_beta(e, "calibrated", "hertz") > z
    z = -laws.damping_beta(0.5, "liggghts")
    assert _clipped_linear_restitution(z) == pytest.approx(0.550283, abs=1e-6)
    for speed in (0.1, 3.0):
        assert _collision_restitution(_hertz_force(-z), speed) == pytest.approx(_clipped_linear_restitution(z),
                                                                                abs=1e-9)  # fmt: skip


def test_damping_beta_validation():
    with pytest.raises(ValueError, match="normal_model = 'linear'"):
        laws.damping_beta(0.5, "calibrated", "linear")
    with pytest.raises(ValueError, match="restitution = 0.0"):
        laws.damping_beta(0.0)
    with pytest.raises(ValueError, match="damping = 'lg'"):
        laws.damping_beta(0.5, "lg")


@pytest.mark.parametrize("degrees", [15.0, 35.0])
def test_blocky_particle_on_an_incline(degrees):
    """An e = 8 cube on a plane (gravity tilted by the slope angle), friction 0.5 (26.6 deg):
    below the friction angle it stays put, above it slides with g (sin t - mu cos t)."""
    theta, mu, g = np.radians(degrees), 0.5, 9.81
    mat = sqdem.Material(2500.0, 5e6, 0.3, 0.5, mu)
    cube = sqdem.Superquadric((1e-3, 1e-3, 1e-3), (8.0, 8.0))
    sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=2e-6, gravity=(g * np.sin(theta), 0, -g * np.cos(theta)))
    sim.add_particles(cube, mat, [[0, 0, 1e-3 - 1e-7]])
    sim.add_wall([0, 0, 0], [0, 0, 1], mat)
    times, xs = [], []
    for _ in range(50):
        sim.run(500)
        times.append(sim.time)
        xs.append(sim.state()["positions"][0, 0])
    times, xs = np.array(times), np.array(xs)
    late = times > 0.02
    accel = 2 * np.polyfit(times[late], xs[late], 2)[0]
    if np.tan(theta) < mu:
        assert abs(xs[-1]) < 1e-6 and abs(accel) < 1e-3  # static: only the spring's creep while settling
    else:
        assert accel == pytest.approx(g * (np.sin(theta) - mu * np.cos(theta)), rel=0.02)


def test_tangential_spring_survives_neighbour_list_rebuilds():
    """The same sliding contact with a skin that forces rebuilds every few steps and with
    one that never rebuilds: identical trajectories (the spring is carried by pair id)."""
    mat = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.3)
    ball = sqdem.Superquadric.sphere(1e-3)
    finals = []
    for skin in (2e-6, 5e-3):
        sim = sqdem.Simulation(box=BOX, dt=1e-6, gravity=(0, 0, 0), neighbor_skin=skin)
        sim.add_particles(ball, mat, [[0, 0, 0], [1.999e-3, 0, 0]], velocities=[[0, 0.02, 0], [0, -0.02, 0]])
        sim.add_force(lambda t, ids, x, v, q, w: np.outer(np.where(ids == 0, 1.0, -1.0), [5e-4, 0, 0]))
        sim.run(3000)
        finals.append((sim.state(), sim.stats["neighbor_builds"]))
    (a, builds_a), (b, builds_b) = finals
    assert builds_a > 20 and builds_b == 1
    np.testing.assert_allclose(a["velocities"], b["velocities"], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(a["angular_velocities"], b["angular_velocities"], rtol=1e-10, atol=1e-12)
    assert np.abs(a["angular_velocities"]).max() > 1.0  # friction did spin them up


def test_rolling_resistance_decelerates_a_rolling_ball():
    """Constant directional torque mu_r R F_n on a ball rolling without slipping on a
    floor: v falls linearly at (5/7) mu_r g; without rolling friction (the default) it
    keeps rolling."""
    g, mu_r, r = 9.81, 0.05, 1e-3
    ball = sqdem.Superquadric.sphere(r)
    slopes = {}
    for rolling in (0.0, mu_r):
        mat = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.5, rolling_friction=rolling)
        sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=2e-6, gravity=(0, 0, -g))
        sim.add_particles(
            ball, mat, [[0, 0, r - 1e-7]], velocities=[[0.05, 0, 0]], angular_velocities=[[0, 0.05 / r, 0]]
        )
        sim.add_wall([0, 0, 0], [0, 0, 1], mat)
        sim.run(2000)  # settle on the floor
        times, speeds = [], []
        for _ in range(20):
            sim.run(500)
            times.append(sim.time)
            speeds.append(sim.state()["velocities"][0, 0])
        slopes[rolling] = np.polyfit(times, speeds, 1)[0]
    assert abs(slopes[0.0]) < 1e-3
    assert slopes[mu_r] == pytest.approx(-5 / 7 * mu_r * g, rel=0.02)


def test_the_epsd2_rolling_spring_brakes_then_holds_a_spinning_ball():
    """A ball spinning about a horizontal axis on a frictionless floor (mu = 0: no
    tangential force, only the rolling couple). With rolling_model = "epsd2" the spring
    saturates at once and brakes the spin at mu_r R m g / I (I = 2/5 m R^2, as the constant
    torque); once stopped the spring holds it: the spin then oscillates at the spring's
    frequency sqrt(k_r / I), k_r = 8 G* sqrt(R delta) R^2 with delta the static Hertz
    overlap of the weight (LIGGGHTS' k_t R^2), undamped (epsd2 has no dashpot), and its
    rolling angle stays within the spring's slack, +-mu_r m g R / k_r. Under the constant
    torque ("cdt") the spin chatters about zero instead. Measured: braking 1226.25 rad/s^2
    (exact to 1e-14), period 1.0972 ms against 1.0968, angle range 7.51e-5 against twice
    the slack 7.47e-5 rad."""
    g, mu_r, r, density, youngs, nu = 9.81, 0.05, 1e-3, 2500.0, 5e6, 0.3
    ball = sqdem.Superquadric.sphere(r)
    mass = density * 4.0 / 3.0 * np.pi * r**3
    inertia = 0.4 * mass * r * r
    e_star = 1.0 / (2.0 * (1.0 - nu**2) / youngs)  # (a ball on a wall of its material)
    shear = youngs / (2.0 * (1.0 + nu))
    g_star = 1.0 / (2.0 * (2.0 - nu) / shear)
    delta = (3.0 * mass * g / (4.0 * e_star * np.sqrt(r))) ** (2.0 / 3.0)
    k_r = 8.0 * g_star * np.sqrt(r * delta) * r * r
    omega_n = np.sqrt(k_r / inertia)
    mat = sqdem.Material(density, youngs, nu, 0.5, 0.0, rolling_friction=mu_r)
    spins = {}
    for model in ("epsd2", "cdt"):
        sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=2e-6, gravity=(0, 0, -g), rolling_model=model)
        sim.add_particles(ball, mat, [[0, 0, r - delta]])
        sim.add_wall([0, 0, 0], [0, 0, 1], mat)
        sim.run(3000)  # at rest on the floor
        sim.store.array("angmom")[0] = (0.0, inertia * 2.0, 0.0)  # 2 rad/s about y
        t, w = [], []
        for _ in range(4000):
            sim.run(5)
            t.append(sim.time)
            w.append(sim.state()["angular_velocities"][0, 1])
        spins[model] = (np.array(t), np.array(w))
    t, w = spins["epsd2"]
    t_stop = t[np.argmax(w < 0.0)]
    braking = (t < t_stop) & (w > 0.3) & (w < 1.8)
    slope = np.polyfit(t[braking], w[braking], 1)[0]
    assert slope == pytest.approx(-mu_r * r * mass * g / inertia, rel=0.01)
    stopped = t > t_stop + 0.002
    after = t[stopped], w[stopped]
    angle = np.cumsum(after[1]) * (after[0][1] - after[0][0])
    assert np.ptp(angle) <= 2.0 * mu_r * mass * g * r / k_r * 1.05  # (within the slack, both ways)
    crossings = after[0][1:][np.diff(np.sign(after[1])) != 0]
    period = 2.0 * np.mean(np.diff(crossings))
    assert period == pytest.approx(2.0 * np.pi / omega_n, rel=0.02)
    t_cdt, w_cdt = spins["cdt"]
    assert np.sum(np.diff(np.sign(w_cdt[t_cdt > t_stop])) != 0) > 50  # (chatter about zero)


def test_time_step_guidance(caplog):
    """The Rayleigh time against the Rayleigh wave speed solved here from Rayleigh's
    equation (the fit in the code is within 0.5%), and a warning for a too-long step."""
    import logging

    from scipy import optimize

    nu, e_mod, rho, r = 0.3, 5e6, 2500.0, 1e-3
    shear = e_mod / (2 * (1 + nu))
    k2 = (1 - 2 * nu) / (2 * (1 - nu))  # (c_s / c_p)^2

    def rayleigh(x):  # x = (c_R / c_s)^2
        return x**3 - 8 * x**2 + 8 * (3 - 2 * k2) * x - 16 * (1 - k2)

    c_r = np.sqrt(optimize.brentq(rayleigh, 0.5, 0.99)) * np.sqrt(shear / rho)
    t_exact = np.pi * r / c_r
    assert rayleigh_time(r, rho, e_mod, nu) == pytest.approx(t_exact, rel=5e-3)
    mat = sqdem.Material(rho, e_mod, nu, 0.5, 0.5)
    sim = sqdem.Simulation(box=BOX, dt=5e-5, gravity=(0, 0, 0))
    sim.add_particles(sqdem.Superquadric.sphere(r), mat, [[0, 0, 0.01]])
    sim.add_wall([0, 0, 0], [0, 0, 1], mat)  # (a lone particle with nothing to touch is not checked)
    with caplog.at_level(logging.WARNING, logger="sqdem"):
        sim.run(1)
    assert "Rayleigh time" in caplog.text
    g = sim.time_step_guidance()
    assert g["dt_over_rayleigh"] == pytest.approx(5e-5 / rayleigh_time(r, rho, e_mod, nu))
    ok = sqdem.Simulation(box=BOX, dt=1e-6, gravity=(0, 0, 0))
    ok.add_particles(sqdem.Superquadric.sphere(r), mat, [[0, 0, 0.01]])
    ok.add_wall([0, 0, 0], [0, 0, 1], mat)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="sqdem"):
        ok.run(1)
    assert "Rayleigh time" not in caplog.text


def test_a_time_step_above_the_rayleigh_time_is_refused_unless_allowed(caplog):
    """dt above 100% of the Rayleigh time (a 1 mm ball, E = 5 MPa: t_R = 0.12 ms; dt = 0.2 ms) is
    a ValueError at the first step that has something to touch, naming dt, its share of the
    Rayleigh time, the limit and the way out; with allow_large_dt it runs, warned."""
    import logging

    mat = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.5)
    ball = sqdem.Superquadric.sphere(1e-3)
    for allow in (False, True):
        sim = sqdem.Simulation(box=BOX, dt=2e-4, gravity=(0, 0, 0), allow_large_dt=allow)
        sim.add_particles(ball, mat, [[0, 0, 0.01]])
        sim.add_wall([0, 0, 0], [0, 0, 1], mat)
        share = 100 * 2e-4 / rayleigh_time(1e-3, 2500.0, 5e6, 0.3)
        if not allow:
            with pytest.raises(ValueError, match=rf"dt = 0.0002 s is out of range: it is {share:.0f}% of the Rayleigh "
                                                 r"time .* at most 100% .*allow_large_dt = true"):  # fmt: skip
                sim.run(1)
            assert sim.step == 0
            continue
        with caplog.at_level(logging.WARNING, logger="sqdem"):
            sim.run(1)
        assert sim.step == 1 and "Rayleigh time" in caplog.text
        assert sim.config()["allow_large_dt"] is True


def test_bounded_walls_act_only_inside_their_bounds():
    """Three balls fall on a floor patch |x| <= 2 mm: the one above it rebounds, the one
    beside it falls past; a patch moving at 2 m/s along x is beside the third ball at the
    start and under it from the impact on (its bounds move with it)."""
    mat = sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)
    ball = sqdem.Superquadric.sphere(0.5e-3)
    sim = sqdem.Simulation(box=BOX, dt=1e-7, gravity=(0, 0, 0))
    sim.add_particles(ball, mat, [[0, 0, 0.6e-3], [5e-3, 0, 0.6e-3], [0, 0.05, 0.6e-3]], velocities=[[0, 0, -0.5]] * 3)
    sim.add_wall([0, 0, 0], [0, 0, 1], mat, bounds=((-2e-3, -0.01, -1), (2e-3, 0.01, 1)))
    # the impact starts at t = 0.2 ms; the moving patch then spans x in [-2.6, 0.2] mm
    sim.add_wall([0, 0, 0], [0, 0, 1], mat, velocity=(2.0, 0, 0), bounds=((-3e-3, 0.04, -1), (-0.2e-3, 0.06, 1)))
    sim.run(6000)
    assert len(sim.wall_contacts["ids"]) == 0
    v = sim.state()["velocities"][:, 2]
    np.testing.assert_allclose(v, [0.5, -0.5, 0.5], rtol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"normal": (0, 0, 0)}, "wall normal"),
        ({"point": (0, np.nan, 0)}, "wall point"),
        ({"bounds": ((0, 0, 1), (1, 1, 0))}, "wall bounds"),
        ({"bounds": (0, 1)}, "wall bounds"),
    ],
)
def test_wall_validation(kwargs, message):
    sim = sqdem.Simulation(box=BOX)
    args = {"point": (0, 0, 0), "normal": (0, 0, 1), "material": sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.5)}
    with pytest.raises(ValueError, match=message):
        sim.add_wall(**(args | kwargs))
