"""The simplified JKR cohesion (sqdem.contact.laws.cohesion) against the analytic statics of
Hertz repulsion plus an attraction k_c 2 pi R* delta: the net attraction
A(delta) = 2 pi R* k_c delta - 4/3 E* sqrt(R*) delta^(3/2) peaks at the pull-off force
(2/3) pi^3 R*^2 k_c^3 / E*^2. References here are written out independently of the code
(root finding on A(delta) = load with SciPy)."""

import math

import numpy as np
import pytest
from scipy import optimize

import sqdem
from sqdem.io.case import build, load_case

RADIUS = 1e-3  # m
DENSITY = 2500.0  # kg/m^3
YOUNG, POISSON = 1e6, 0.3  # Pa
GRAVITY = 9.81  # m/s^2
SPHERE = sqdem.Superquadric((RADIUS, RADIUS, RADIUS), (2, 2))
MASS = DENSITY * 4.0 / 3.0 * math.pi * RADIUS**3
WEIGHT = MASS * GRAVITY


def e_star_same() -> float:
    return 1.0 / (2.0 * (1.0 - POISSON**2) / YOUNG)


def pull_off(r_eff: float, e_star: float, k_c: float) -> float:
    """max over delta of A(delta), by numerical maximisation (not the closed form)."""
    res = optimize.minimize_scalar(lambda d: -attraction(d, r_eff, e_star, k_c), bounds=(0.0, 1e-3 * r_eff * 100),
                                   method="bounded", options={"xatol": 1e-16})  # fmt: skip
    return -res.fun


def attraction(delta: float, r_eff: float, e_star: float, k_c: float) -> float:
    return 2.0 * math.pi * r_eff * k_c * delta - 4.0 / 3.0 * e_star * math.sqrt(r_eff) * delta**1.5


def k_c_for(ratio: float, r_eff: float, e_star: float) -> float:
    """The cohesion energy density whose pull-off force is ``ratio`` x the weight."""
    return optimize.brentq(lambda k: pull_off(r_eff, e_star, k) - ratio * WEIGHT, 1.0, 1e7, xtol=1e-9)


def test_pull_off_closed_form_matches_the_numerical_maximum():
    e_star = e_star_same()
    for k_c in (1e3, 2e4):
        closed = sqdem.contact.laws.cohesion.pull_off_force(RADIUS, e_star, k_c)
        assert closed == pytest.approx(pull_off(RADIUS, e_star, k_c), rel=1e-7)


def hang(ratio: float, steps: int):
    """A sphere just touching a ceiling under gravity, its material cohesive so that the
    pull-off force is ``ratio`` x its weight; started at rest at the overlap of largest
    attraction."""
    e_star = e_star_same()
    k_c = k_c_for(ratio, RADIUS, e_star)
    mat = sqdem.Material(DENSITY, YOUNG, POISSON, restitution=0.3, friction=0.3, cohesion_energy_density=k_c)
    sim = sqdem.Simulation(box=((-0.01, -0.01, -0.02), (0.01, 0.01, 0.001)), dt=1e-5, gravity=(0, 0, -GRAVITY))
    delta_peak = optimize.minimize_scalar(lambda d: -attraction(d, RADIUS, e_star, k_c), bounds=(0.0, 0.1 * RADIUS),
                                          method="bounded", options={"xatol": 1e-16}).x  # fmt: skip
    sim.add_particles(SPHERE, mat, [[0.0, 0.0, -RADIUS + delta_peak]])
    sim.add_wall((0, 0, 0), (0, 0, -1), mat)  # the ceiling; particles below it
    sim.run(steps)
    return sim, e_star, k_c


def test_sphere_hangs_under_a_ceiling_at_the_stable_root():
    sim, e_star, k_c = hang(3.0, 4000)
    # the stable equilibrium: A(delta) = W on the falling branch (beyond the peak)
    peak = optimize.minimize_scalar(lambda d: -attraction(d, RADIUS, e_star, k_c), bounds=(0.0, 0.1 * RADIUS),
                                    method="bounded", options={"xatol": 1e-16}).x  # fmt: skip
    stable = optimize.brentq(lambda d: attraction(d, RADIUS, e_star, k_c) - WEIGHT, peak, 0.1 * RADIUS, xtol=1e-16)
    w = sim.wall_contacts
    assert len(w["overlap"]) == 1
    assert w["overlap"][0] == pytest.approx(stable, rel=1e-3)
    # the net normal force on the particle holds its weight: attractive (negative) and equal to W
    assert w["force"][0] == pytest.approx(-WEIGHT, rel=1e-3)
    assert sim.wall_loads()[0, 2] == pytest.approx(-WEIGHT, rel=1e-3)  # the ceiling is pulled down by W
    assert abs(sim.state()["velocities"][0, 2]) < 1e-6


def test_sphere_falls_when_pull_off_is_below_its_weight():
    sim, _, _ = hang(0.8, 3000)
    assert len(sim.wall_contacts["overlap"]) == 0
    z, vz = sim.state()["positions"][0, 2], sim.state()["velocities"][0, 2]
    assert vz < -0.2 and z < -RADIUS - 1e-3  # free fall: after 30 ms about 0.29 m/s and 4 mm


def test_no_cohesion_falls_at_once():
    mat = sqdem.Material(DENSITY, YOUNG, POISSON, restitution=0.3, friction=0.3)
    sim = sqdem.Simulation(box=((-0.01, -0.01, -0.02), (0.01, 0.01, 0.001)), dt=1e-5, gravity=(0, 0, -GRAVITY))
    sim.add_particles(SPHERE, mat, [[0.0, 0.0, -RADIUS + 1e-6]])
    sim.add_wall((0, 0, 0), (0, 0, -1), mat)
    sim.run(1)
    assert sim.wall_contacts["force"][0] > 0.0  # repulsion only


@pytest.mark.parametrize("restitution", [0.9])
def test_two_spheres_pulled_apart_need_the_pull_off_force(restitution):
    """Quasi-static pull-off: opposite loads P(t) = rate t on two cohesive spheres (no
    gravity); they part at P = pull-off force (within 1%)."""
    e_star, r_eff = e_star_same(), RADIUS / 2
    k_c = 2e4
    expected = pull_off(r_eff, e_star, k_c)
    mat = sqdem.Material(DENSITY, YOUNG, POISSON, restitution=restitution, friction=0.0, cohesion_energy_density=k_c)
    sim = sqdem.Simulation(box=((-0.01, -0.01, -0.01), (0.01, 0.01, 0.01)), dt=1e-5, gravity=(0, 0, 0))
    # start at the load-free equilibrium A(delta0) = 0, at rest
    delta0 = optimize.brentq(lambda d: attraction(d, r_eff, e_star, k_c), 1e-12, 1e-3, xtol=1e-18)
    half = RADIUS - delta0 / 2
    sim.add_particles(SPHERE, mat, [[-half, 0.0, 0.0], [half, 0.0, 0.0]])
    ramp_time = 0.4  # s to reach the expected pull-off force: slow against the contact's ~2 ms period
    rate = expected / ramp_time  # N/s

    def pull(t, ids, x, v, q, w):
        f = np.zeros((len(ids), 3))
        f[:, 0] = np.where(x[:, 0] > 0.0, 1.0, -1.0) * rate * t
        return f

    sim.add_force(pull)
    parted_at, most = None, 0.0
    for _ in range(int(2 * ramp_time / 1e-5 / 10)):
        sim.run(10)
        if len(sim.contacts["overlap"]) == 0:
            parted_at = sim.time
            break
        most = max(most, -sim.contacts["force"][0])  # the largest net attraction the contact held
    assert parted_at is not None, "the spheres never parted"
    assert most == pytest.approx(expected, rel=1e-2)
    # they part only once the load exceeds the pull-off force (then within the escape time)
    assert expected <= rate * parted_at <= 1.03 * expected


def test_set_pair_and_case_file_key(tmp_path):
    a = sqdem.Material(DENSITY, YOUNG, POISSON, 0.5, 0.3, cohesion_energy_density=100.0)
    b = sqdem.Material(DENSITY, YOUNG, POISSON, 0.5, 0.3)
    sim = sqdem.Simulation(box=((0, 0, 0), (1, 1, 1)))
    ia, ib = sim._material_index(a), sim._material_index(b)
    assert sim.pair_property("cohesion_energy_density", ia, ia) == pytest.approx(100.0)
    assert sim.pair_property("cohesion_energy_density", ia, ib) == 0.0  # geometric mean
    assert sim.contact_law.cohesion == "sjkr"
    sim.set_pair(a, b, cohesion_energy_density=50.0)
    assert sim.pair_property("cohesion_energy_density", ib, ia) == 50.0
    with pytest.raises(ValueError, match="cohesion_energy_density"):
        sqdem.Material(DENSITY, YOUNG, POISSON, 0.5, 0.3, cohesion_energy_density=-1.0)
    with pytest.raises(ValueError, match="cohesion_energy_density"):
        sim.set_pair(a, b, cohesion_energy_density=math.nan)
    case = tmp_path / "c.toml"
    case.write_text("""
[simulation]
dt = 1e-5
steps = 10
[domain]
box = [[0, 0, 0], [0.01, 0.01, 0.01]]
[materials.glue]
density = 2500
youngs_modulus = 1e6
poisson_ratio = 0.3
restitution = 0.5
friction = 0.3
cohesion_energy_density = 250.0
[materials.steel]
density = 7800
youngs_modulus = 2e11
poisson_ratio = 0.3
restitution = 0.5
friction = 0.3
[[pairs]]
materials = ["glue", "steel"]
cohesion_energy_density = 125.0
[templates.s]
semi_axes = [1e-3, 1e-3, 1e-3]
material = "glue"
""")
    sim = build(load_case(case))
    glue = next(k for k, m in enumerate(sim.materials) if m.cohesion_energy_density == 250.0)
    assert sim.pair_property("cohesion_energy_density", glue, glue) == 250.0
    bad = case.read_text().replace("cohesion_energy_density = 250.0", "cohesion_energy_density = -3")
    case.write_text(bad)
    with pytest.raises(ValueError, match="cohesion_energy_density"):
        load_case(case)
