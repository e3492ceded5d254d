"""sqdem.analysis against lattices with known answers and brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sqdem
from sqdem.analysis import Packing, coordination, cubatic_order, fabric, nematic_order, solid_fraction, stress
from sqdem.insert import Box, Sphere
from sqdem.rotation import random_quaternions, rotation_matrix

FCC = math.pi / (3.0 * math.sqrt(2.0))  # 0.74048


def _packing(positions, shapes, kinds=None, orientations=None, lo=(-1, -1, -1), hi=(1, 1, 1), periodic=(0, 0, 0)):
    n = len(positions)
    q = np.tile([1.0, 0, 0, 0], (n, 1)) if orientations is None else orientations
    return Packing(np.arange(n), np.asarray(positions, dtype=float), q,
                   np.zeros(n, dtype=np.int64) if kinds is None else kinds, shapes, np.asarray(lo, dtype=float),
                   np.asarray(hi, dtype=float), np.asarray(periodic, dtype=bool))  # fmt: skip


#: the case-file tables of the run tests: a glass material and a 1 mm ball of it
GLASS_BALL = """[materials.glass]
density = 2500.0
youngs_modulus = 1e7
poisson_ratio = 0.3
restitution = 0.5
friction = 0.5
[templates.ball]
semi_axes = [1e-3, 1e-3, 1e-3]
material = "glass"
"""


def _grid(n: int, spacing: float) -> np.ndarray:
    k = np.arange(n) * spacing
    return np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)


def _fcc(cells: int, a: float) -> np.ndarray:
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * a
    return (_grid(cells, a)[:, None, :] + basis[None]).reshape(-1, 3)


def test_a_simple_cubic_superball_lattice_has_the_solid_fraction_v_over_d_cubed():
    """Superballs (a = 1 mm, e = 4) on a simple cubic lattice of spacing d = 2.1 mm, the
    region a box of 5 x 5 x 5 cells whose faces cut particles through their centres: phi =
    V / d^3 exactly; the estimate within 4 of its standard errors, which are below 1e-3."""
    ball = sqdem.Superquadric((1e-3,) * 3, (4.0, 4.0))
    d = 2.1e-3
    packing = _packing(_grid(8, d) - d, [ball])
    m = solid_fraction(packing, Box((0, 0, 0), (5 * d, 5 * d, 5 * d)))
    exact = ball.volume / d**3
    assert 0.0 < m.error < 1e-3
    assert abs(m.value - exact) < 4 * m.error


@pytest.mark.parametrize("stretch", [1.0, 1.7])
def test_fcc_spheres_and_stretched_fcc_ellipsoids_fill_0_7405(stretch):
    """Touching spheres on an FCC lattice, and the same lattice and spheres stretched 1.7 x
    along x (ellipsoids): phi = pi / (3 sqrt 2) over any box of whole unit cells, at any
    offset (here cutting particles anywhere)."""
    r = 1e-3
    a = 2.0 * math.sqrt(2.0) * r
    shape = sqdem.Superquadric((stretch * r, r, r))
    x = _fcc(7, a) - 2 * a
    x[:, 0] *= stretch
    lo = np.array([0.37 * a * stretch, 0.21 * a, 0.11 * a])
    region = Box(lo, lo + np.array([3 * a * stretch, 3 * a, 3 * a]))
    m = solid_fraction(_packing(x, [shape]), region, samples=8192)
    assert abs(m.value - FCC) < 4 * m.error and m.error < 2e-3


def test_a_random_set_agrees_with_brute_force_monte_carlo():
    """40 randomly turned superquadrics of two kinds placed without overlap (bounding
    spheres apart), a sphere region cutting many: against 400 000 uniform points in the
    region each tested against every particle, within 4 combined standard errors."""
    rng = np.random.default_rng(5)
    shapes = [sqdem.Superquadric((1.5e-3, 1e-3, 0.7e-3), (6.0, 3.0)), sqdem.Superquadric((1e-3,) * 3, (2.0, 2.0))]
    x, kinds = [], []
    while len(x) < 40:
        p, k = rng.uniform(-6e-3, 6e-3, 3), int(rng.integers(2))
        if all(np.linalg.norm(p - y) > shapes[k].bounding_radius + shapes[kk].bounding_radius for y, kk in
               zip(x, kinds, strict=True)):  # fmt: skip
            x.append(p)
            kinds.append(k)
    x, kinds = np.array(x), np.array(kinds)
    q = random_quaternions(len(x), rng)
    packing = _packing(x, shapes, kinds, q)
    region = Sphere((0.5e-3, 0, 0), 5e-3)
    m = solid_fraction(packing, region, samples=20000)
    points = region.sample(rng, 400_000)
    hit = np.zeros(len(points), dtype=bool)
    for i in range(len(x)):
        body = (points - x[i]) @ rotation_matrix(q[i])
        hit |= shapes[kinds[i]].inside_outside(body) < 1.0
    brute = hit.mean()
    brute_error = math.sqrt(brute * (1 - brute) / len(points))
    assert 0.05 < brute < 0.5
    assert abs(m.value - brute) < 4 * math.hypot(m.error, brute_error)


def _lattice_sim(positions, box, radius=1e-3):
    sim = sqdem.Simulation(box=box, periodic=(True, True, True), dt=1e-6, gravity=(0, 0, 0))
    sim.add_particles(sqdem.Superquadric.sphere(radius), sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.0), positions)
    sim.run(0)
    return sim


def test_lattice_coordination_fabric_and_the_virial_stress_of_a_compressed_lattice():
    """Periodic simple cubic (spacing d = 1.998 mm, r = 1 mm) and FCC lattices of spheres,
    compressed so neighbours touch: Z = 6 and 12, fabric I/3, no rattlers; the simple cubic
    lattice's stress is F/d^2 on the diagonal with F Hertz's 4/3 E* sqrt(R*) delta^(3/2)
    (R* = r/2, E* = E / (2 (1 - nu^2))), within 1e-9, and 0 off it."""
    r, d, n = 1e-3, 1.998e-3, 4
    sim = _lattice_sim(_grid(n, d) + 0.5 * d, ((0, 0, 0), (n * d,) * 3))
    packing = Packing.of(sim)
    c = coordination(packing)
    assert (c["z"], c["rattlers"], c["contacts"]) == (6.0, 0, 3 * n**3)
    np.testing.assert_allclose(fabric(packing), np.eye(3) / 3, atol=1e-12)
    e_star = 1e7 / (2 * (1 - 0.3**2))
    force = 4.0 / 3.0 * e_star * math.sqrt(r / 2) * (2 * r - d) ** 1.5
    np.testing.assert_allclose(stress(packing), np.eye(3) * force / d**2, rtol=1e-9, atol=1e-9 * force / d**2)
    a = 2 * math.sqrt(2) * r * 0.999
    fcc = Packing.of(_lattice_sim(_fcc(3, a) + 0.25 * a, ((0, 0, 0), (3 * a,) * 3)))
    assert coordination(fcc)["z"] == 12.0
    np.testing.assert_allclose(fabric(fcc), np.eye(3) / 3, atol=1e-12)


def test_rattlers_are_removed_repeatedly():
    """A chain hanging off a simple cubic lattice (a sphere touching the lattice, a second
    touching only the first): both are rattlers (fewer than 4 contacts), Z = 6 without
    them; counted in, Z = 2 (3 * 64 + 2) / 66."""
    r, d, n = 1e-3, 1.998e-3, 4
    box = ((0, 0, 0), (n * d, n * d, n * d + 10e-3))
    sim = sqdem.Simulation(box=box, periodic=(True, True, False), dt=1e-6, gravity=(0, 0, 0))
    mat = sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.0)
    top = (n - 0.5) * d
    sim.add_particles(sqdem.Superquadric.sphere(r), mat, np.vstack([_grid(n, d) + 0.5 * d,
                      [[0.5 * d, 0.5 * d, top + d], [0.5 * d, 0.5 * d, top + 2 * d]]]))  # fmt: skip
    sim.run(0)
    packing = Packing.of(sim)
    lattice_contacts = 3 * n**3 - n**2  # (z is not periodic: the top layer has no neighbour above)
    assert coordination(packing, rattlers=True)["contacts"] == lattice_contacts + 2
    free = coordination(packing)
    assert free["rattlers"] == 2 and free["contacts"] == lattice_contacts


def test_orientational_order_of_aligned_and_random_particles():
    """S2 = 1 and P4 = 1 for particles all turned alike (any common rotation, director and
    cubatic axis found); for 2000 uniformly random ones S2 < 4 / sqrt(N) and P4 < 0.1."""
    rng = np.random.default_rng(3)
    cube = sqdem.Superquadric((1e-3, 1e-3, 1.5e-3), (8.0, 8.0))
    common = random_quaternions(1, rng)[0]
    aligned = _packing(rng.uniform(-0.5, 0.5, (300, 3)), [cube], orientations=np.tile(common, (300, 1)))
    s2, director = nematic_order(aligned)
    axis = rotation_matrix(common)[:, 2]
    assert s2 == pytest.approx(1.0, abs=1e-12) and abs(abs(director @ axis) - 1.0) < 1e-12
    p4, n = cubatic_order(aligned)
    assert p4 == pytest.approx(1.0, abs=1e-8)
    assert np.max(np.abs(rotation_matrix(common).T @ n)) == pytest.approx(1.0, abs=1e-6)
    random = _packing(rng.uniform(-0.5, 0.5, (2000, 3)), [cube], orientations=random_quaternions(2000, rng))
    s2_random, _ = nematic_order(random)
    assert 0.0 < s2_random < 4.0 / math.sqrt(2000)
    assert cubatic_order(random)[0] < 0.1


def test_orientation_histograms_of_random_and_tilted_particles():
    """The density of |cos theta| between a body axis and a direction: flat (1) for
    uniformly random orientations (20 000 of them: every one of 10 bins within 5 standard
    errors of 1); for particles whose z axis is turned by 40 degrees from the direction,
    every one in the bin of cos 40 degrees; the x axis of those, turned about x, lies at 90
    degrees (|cos| = 0: the first bin)."""
    from sqdem.analysis import orientation_histogram

    rng = np.random.default_rng(8)
    cube = sqdem.Superquadric((1e-3, 1e-3, 1.5e-3), (8.0, 8.0))
    n = 20000
    random = _packing(rng.uniform(-0.5, 0.5, (n, 3)), [cube], orientations=random_quaternions(n, rng))
    edges, density, counts = orientation_histogram(random, axis=2, direction=(0.0, 0.0, 1.0), bins=10)
    assert counts.sum() == n and np.allclose(np.diff(edges), 0.1) and edges[0] == 0.0 and edges[-1] == 1.0
    p = 0.1  # each bin's share for a flat density; its count is binomial
    np.testing.assert_array_less(np.abs(density - 1.0), 5.0 * math.sqrt(p * (1 - p) / n) / p)
    half = math.radians(20.0)  # turned by 40 degrees about x
    q = np.tile([math.cos(half), math.sin(half), 0.0, 0.0], (300, 1))
    tilted = _packing(rng.uniform(-0.5, 0.5, (300, 3)), [cube], orientations=q)
    _, density, counts = orientation_histogram(tilted, axis=2, bins=10)
    assert counts[int(math.cos(math.radians(40.0)) * 10)] == 300 and density.max() == pytest.approx(10.0)
    assert orientation_histogram(tilted, axis=0, direction=(0.0, 1.0, 0.0), bins=10)[2][0] == 300
    with pytest.raises(ValueError, match=r"direction = \[0.0, 0.0, 0.0\] must not be zero"):
        orientation_histogram(tilted, direction=(0.0, 0.0, 0.0))


@pytest.mark.long  # (89 s of the default suite on 2026-12-25's slower machine, which kept CI above 20 minutes)
def test_a_packing_of_a_state_taken_earlier_measures_that_state():
    """States taken during a run (sim.state()) measured afterwards with the simulation's
    shapes and masses: the state at the start and at the end give the solid fraction, the
    bed height and the velocity profile that a Packing of the simulation gave at those
    moments (to round-off); a state with an id the simulation lacks is an error naming it."""
    from sqdem.analysis import bed_height, velocity_profile

    sim = sqdem.Simulation(box=((0, 0, 0), (7.8e-3, 7.8e-3, 0.02)), periodic=(True, True, False), dt=1e-5)
    glass = sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.5)
    sim.add_wall((0, 0, 0), (0, 0, 1), glass)
    sim.add_particles(sqdem.Superquadric((1e-3, 1e-3, 1.2e-3), (4.0, 4.0)), glass,
                      np.array(_grid(3, 2.6e-3)) + [1.3e-3, 1.3e-3, 1.7e-3], random_quaternions(27,
                      np.random.default_rng(2)))  # fmt: skip
    taken, live = [], []
    for steps in (0, 600):
        sim.run(steps)
        taken.append(sim.state())
        live.append(Packing.of(sim))
    for state, packing in zip(taken, live, strict=True):
        again = Packing.of_state(state, sim)
        assert bed_height(again).value == pytest.approx(bed_height(packing).value, rel=1e-12)
        edges = np.linspace(0.0, 0.008, 5)
        np.testing.assert_allclose(velocity_profile(again, 2, edges)["velocity"],
                                   velocity_profile(packing, 2, edges)["velocity"], rtol=1e-12, atol=1e-15)  # fmt: skip
    assert not np.allclose(taken[0].positions, taken[1].positions)  # (the bed settled in between)
    wrong = sqdem.Simulation(box=((0, 0, 0), (1, 1, 1)), dt=1e-5)
    wrong.add_particles(sqdem.Superquadric.sphere(1e-3), glass, [[0.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match=r"state particle id 1 is not in the simulation \(26 of 27"):
        Packing.of_state(taken[0], wrong)


def test_profiles_bed_height_velocities_and_mass_flow():
    """A simple cubic bed of 6 layers of spheres (d = 2.1 mm) in a 10-layer box: the solid
    fraction of slabs of whole layers is V/d^3 in the bed and 0 above, the bed height 6 d
    (1%); a sphere on a cylinder's axis gives annuli holding the volume of the sphere's
    shells cut by coaxial cylinders, V(rho) = V - 4/3 pi (R^2 - rho^2)^(3/2); velocities of
    two slabs give their means and granular temperatures; mass crossing a plane is counted
    both ways and for a particle that left."""
    from sqdem.analysis import bed_height, mass_flow, radial_profile, solid_fraction_profile, velocity_profile

    r, d, n = 1e-3, 2.1e-3, 5
    ball = sqdem.Superquadric.sphere(r)
    k = np.arange(n) * d
    x = np.stack(np.meshgrid(k, k, np.arange(6) * d, indexing="ij"), axis=-1).reshape(-1, 3) + 0.5 * d
    packing = _packing(x, [ball], lo=(0, 0, 0), hi=(n * d, n * d, 10 * d), periodic=(1, 1, 0))
    centres, values, errors = solid_fraction_profile(packing, 2, np.arange(11) * d)
    exact = ball.volume / d**3
    assert np.all(np.abs(values[:6] - exact) < 4 * errors[:6] + 1e-12) and np.all(values[6:] == 0.0)
    assert bed_height(packing).value == pytest.approx(6 * d, rel=0.01)
    one = _packing([[0, 0, 0]], [sqdem.Superquadric.sphere(2e-3)])
    edges = np.array([0.0, 0.5e-3, 1e-3, 1.5e-3, 2e-3, 3e-3])
    _, values, errors = radial_profile(one, (0, 0, 0), (0, 0, 1), 6e-3, edges, samples=40000)
    big = sqdem.Superquadric.sphere(2e-3).volume
    held = big - 4.0 / 3.0 * np.pi * np.clip(4e-6 - edges**2, 0, None) ** 1.5
    ring = np.pi * np.diff(edges**2) * 6e-3
    assert np.all(np.abs(values * ring - np.diff(held)) < 4 * errors * ring + 1e-15)
    moving = _packing([[0, 0, 0.1], [0, 0, 0.2], [0, 0, 0.7]], [ball])
    moving.masses = np.array([1.0, 3.0, 2.0])
    moving.velocities = np.array([[1.0, 0, 0], [3.0, 0, 0], [0, 0, -1.0]])
    prof = velocity_profile(moving, 2, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(prof["velocity"][0], [2.5, 0, 0])
    assert prof["temperature"][0] == pytest.approx((1 * 1.5**2 + 3 * 0.5**2) / 4 / 3)
    assert prof["temperature"][1] == 0.0 and prof["count"].tolist() == [2, 1]
    later = _packing([[0, 0, -0.1], [0, 0, 0.2]], [ball])
    later.ids = np.array([0, 2])  # (particle 1 left the box; 2 went down through z = 0.5 ... and 0 crossed z = 0)
    later.positions = np.array([[0, 0, -0.1], [0, 0, 0.3]])
    assert mass_flow(moving, later, (0, 0, 0.0), (0, 0, 1)) == pytest.approx(1.0 + 3.0)
    assert mass_flow(moving, later, (0, 0, 0.5), (0, 0, 1)) == pytest.approx(2.0)


def test_sqdem_analyze_writes_json_csv_and_a_plot(tmp_path, capsys):
    """`sqdem analyze RUN_DIR` on a small run (27 spheres settling on a floor): step_N.json with the
    summary (particles, profile, bed height, coordination, order), the profile CSV and PNG;
    --step of a missing checkpoint is a one-line error, status 2."""
    import json

    from sqdem.cli import main

    case = tmp_path / "bed.toml"
    rows = "\n".join(f"[[particles]]\ntemplate = \"ball\"\nposition = [{x:.6g}, {y:.6g}, {z:.6g}]\n"
                     for x, y, z in _grid(3, 2.05e-3) + [1.05e-3, 1.05e-3, 1.1e-3])  # fmt: skip
    case.write_text(f"""[simulation]
dt = 1e-5
steps = 2000
[domain]
box = [[0, 0, 0], [6.15e-3, 6.15e-3, 0.02]]
periodic = [true, true, false]
{GLASS_BALL}[[walls]]
point = [0, 0, 0]
normal = [0, 0, 1]
material = "glass"
{rows}""")
    out = tmp_path / "run"
    assert main(["run", str(case), "--out", str(out), "--quiet"]) == 0
    assert main(["analyze", str(out)]) == 0
    result = json.loads((out / "analysis" / "step_2000.json").read_text())
    assert result["particles"] == 27 and result["step"] == 2000
    assert result["bed_height_m"] == pytest.approx(3 * 2e-3, rel=0.02)  # (three layers of touching 2 mm balls)
    assert result["coordination"]["contacts"] > 0 and "cubatic_order" in result
    assert sum(result["orientation_histogram"]["density"]) == pytest.approx(10.0)  # (10 bins, mean 1)
    for name in ("profile_step_2000.csv", "profile_step_2000.png"):
        assert (out / "analysis" / name).exists()
    assert main(["analyze", str(out), "--step", "7"]) == 2
    assert "--step = 7: no checkpoint of that step" in capsys.readouterr().err
    # the output series, frame by frame: the last frame is the final state (read back from VTK)
    from sqdem.io.analyze import load_series
    from sqdem.io.checkpoint import load_simulation

    assert main(["analyze", str(out), "--series"]) == 0
    series = np.genfromtxt(out / "analysis" / "series.csv", delimiter=",", names=True)
    frames = list(load_series(out))
    assert len(series) == len(frames) == 51 and series["step"][-1] == 2000 and frames[-1][1] == 2000
    final = load_simulation(out)
    assert series["kinetic_energy_j"][-1] == pytest.approx(final.kinetic_energy()[0], rel=1e-9)
    assert series["kinetic_energy_j"][0] == 0.0 and series["kinetic_energy_j"].max() > 1e-7  # (at rest, fell, settled)
    assert series["box_solid_fraction"][-1] == pytest.approx(27 * 4 / 3 * np.pi * 1e-9 / (6.15e-3**2 * 0.02),
                                                             rel=1e-9)  # fmt: skip
    assert series["bed_height_m"][-1] == pytest.approx(result["bed_height_m"], rel=1e-9)
    np.testing.assert_allclose(frames[-1][2].positions, final.state().positions, rtol=0, atol=1e-15)
    assert main(["analyze", str(out), "--series", "--step", "7"]) == 2


def test_a_case_follows_the_mass_flow_through_a_plane_and_measures_its_rate(tmp_path):
    """20 balls in a column falling at 2 m/s (no gravity, 3 mm apart) through the plane z =
    0 of a case's [analysis] flow: flow.csv holds, at each thermo line, the mass above the
    plane, which is m times the number of balls whose centre z_k - v t is still >= 0 (to
    the 10 digits written; the balls that leave the box below are removed and change
    nothing), and the end state's analysis reports the steady rate m v / spacing within 1%
    (the series is a staircase); the run stopped at step 1500 and resumed writes the same
    flow.csv as the uninterrupted one. A flow in `what` without a plane is an error naming
    analysis.what."""
    import json

    from sqdem.io.case import CaseError, case_from_text
    from sqdem.io.runner import Runner

    speed, spacing, n = 2.0, 3e-3, 20
    heights = 0.5e-3 + spacing * np.arange(n)
    rows = "\n".join(f"[[particles]]\ntemplate = \"ball\"\nposition = [0.0, 0.0, {z:.9g}]\n"
                     f"velocity = [0.0, 0.0, {-speed}]\n" for z in heights)  # fmt: skip
    text = f"""[simulation]
dt = 1e-5
steps = 3200
gravity = [0.0, 0.0, 0.0]
[domain]
box = [[-0.01, -0.01, -0.05], [0.01, 0.01, 0.13]]
{GLASS_BALL}[output]
thermo_every = 50
checkpoint_every = 500
frame_every = 3200
surfaces = false
{rows}"""
    analysis = """[analysis]
what = ["flow", "profile"]
flow_point = [0.0, 0.0, 0.0]
flow_normal = [0.0, 0.0, 1.0]
"""
    case = case_from_text(text + analysis, tmp_path / "column.toml")
    Runner(case, tmp_path / "whole", quiet=True, progress=False).run()
    Runner(case, tmp_path / "parts", stop_step=1500, quiet=True, progress=False).run()
    Runner(case, tmp_path / "parts", resume=True, quiet=True, progress=False).run()
    whole = (tmp_path / "whole" / "flow.csv").read_text()
    assert (tmp_path / "parts" / "flow.csv").read_text() == whole
    series = np.loadtxt(tmp_path / "whole" / "flow.csv", delimiter=",", skiprows=1)
    mass = 2500.0 * 4.0 / 3.0 * np.pi * 1e-9
    above = np.array([(heights - speed * t >= 0.0).sum() for t in series[:, 0]])
    assert len(series) == 65 and above[0] == n and above[-1] == 0
    np.testing.assert_allclose(series[:, 2], mass * above, rtol=1e-9)  # (written to 10 digits)
    result = json.loads((tmp_path / "whole" / "analysis" / "step_3200.json").read_text())
    assert result["flow"]["rate_kg_s"] == pytest.approx(mass * speed / spacing, rel=0.01)
    assert result["flow_plane"] == {"point_m": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]}
    assert "profile" in result and "coordination" not in result
    with pytest.raises(CaseError, match=r"analysis.what.*names 'flow', which needs flow_point"):
        case_from_text(text + '[analysis]\nwhat = ["flow"]\n', tmp_path / "bad.toml")
    with pytest.raises(CaseError, match=r"analysis.what.*'heat', which is not one of"):
        case_from_text(text + '[analysis]\nwhat = ["heat"]\n', tmp_path / "bad.toml")


def _heap_sites(spacing, radius, degrees, top, cone=True):
    """Sites of a simple cubic lattice (spacing, m) whose particles (tops ``top`` m above
    their centres) lie under the surface z = H - tan(theta) r of a cone about the z axis
    (r the distance from it) or of a slope (r = x), H = tan(theta) radius."""
    k = np.arange(-int(radius / spacing) - 1, int(radius / spacing) + 2) * spacing
    xx, yy, zz = np.meshgrid(k, k, np.arange(0, int(radius / spacing) + 2) * spacing, indexing="ij")
    sites = np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()])
    r = np.hypot(sites[:, 0], sites[:, 1]) if cone else sites[:, 0] + radius
    slope = math.tan(math.radians(degrees))
    return sites[(sites[:, 2] + top <= slope * (radius - r)) & (r <= radius)]


@pytest.mark.parametrize("degrees", [25.0, 35.0])
def test_the_angle_of_repose_of_a_built_cone_is_its_angle(degrees):
    """Spheres (R = 1 mm) on a cubic lattice of 2 mm filling a cone of half-width 40 mm
    whose surface descends at theta (25 and 35 degrees) from its apex: the fitted angle is
    theta within 1 degree (measured 24.4 and 34.6: the lattice's staircase is the error),
    and the fit's standard error (measured 1.4 and 1.1 degrees: the staircase's scatter
    about the line) covers the deviation."""
    from sqdem.analysis import angle_of_repose

    sites = _heap_sites(2e-3, 0.04, degrees, 1e-3)
    assert len(sites) > 1000
    measured = angle_of_repose(_packing(sites, [sqdem.Superquadric.sphere(1e-3)]))
    assert measured.value == pytest.approx(degrees, abs=1.0)
    assert 0.0 < measured.error < 2.0
    assert abs(measured.value - degrees) < measured.error


def test_the_angle_of_repose_of_a_slope_of_tumbled_cubes_uses_their_tops():
    """Randomly oriented e = 8 cubes (a = 1 mm; their tops 1-1.7 mm above their centres)
    on a 3.6 mm lattice under a plane slope of 30 degrees along x (a pile across a periodic
    box): the angle along x is 30 degrees within 1.5; the heap's axis through the centroid
    would measure a cone (a different, wrong answer for a slope: over 5 degrees off)."""
    from sqdem.analysis import angle_of_repose

    cube = sqdem.Superquadric((1e-3,) * 3, (8.0, 8.0))
    sites = _heap_sites(3.6e-3, 0.06, 30.0, 1.8e-3, cone=False)
    q = random_quaternions(len(sites), np.random.default_rng(4))
    packing = _packing(sites, [cube], orientations=q)
    assert angle_of_repose(packing, direction=(1, 0, 0)).value == pytest.approx(30.0, abs=1.5)
    assert abs(angle_of_repose(packing).value - 30.0) > 5.0


def test_the_angle_of_repose_needs_a_surface_to_fit():
    """A lone particle has no slope to fit: the error names the bins found and the least."""
    from sqdem.analysis import angle_of_repose

    with pytest.raises(ValueError, match="1 bins within fit_range.*at least 4"):
        angle_of_repose(_packing([[0.0, 0.0, 0.0]], [sqdem.Superquadric.sphere(1e-3)]))
    with pytest.raises(ValueError, match="fit_range"):
        angle_of_repose(_packing([[0.0, 0.0, 0.0]], [sqdem.Superquadric.sphere(1e-3)]), fit_range=(0.8, 0.2))
