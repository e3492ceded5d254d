"""Preparation protocols (sqdem.prepare) and Simulation.scale_particles."""

from __future__ import annotations

import numpy as np
import pytest

import sqdem
from sqdem import insert
from sqdem.prepare import grow, jamming_point, relax

MAT = sqdem.Material(1000.0, 1e7, 0.3, 0.2, 0.0)


def _gas(n=60, phi=0.2, seed=1, bidisperse=True):
    """n frictionless spheres (1 and 1.4 mm, half each) at solid fraction phi in a periodic box."""
    small, big = sqdem.Superquadric.sphere(1e-3), sqdem.Superquadric.sphere(1.4e-3)
    shapes = [small, big] if bidisperse else [small]
    volume = n / len(shapes) * sum(sh.volume for sh in shapes)
    side = (volume / phi) ** (1.0 / 3.0)
    sim = sqdem.Simulation(box=((0, 0, 0), (side,) * 3), periodic=(True, True, True), dt=1e-5, gravity=(0, 0, 0))
    placed = insert.pack(insert.Box((0, 0, 0), (side,) * 3), shapes, n, np.random.default_rng(seed))
    for k, sh in enumerate(shapes):
        sim.add_particles(sh, MAT, placed.positions[placed.template == k], velocities=np.full(
            (int((placed.template == k).sum()), 3), 0.01))  # fmt: skip
    return sim


def test_scaling_a_particle_scales_its_size_mass_and_inertia():
    """An ellipsoid scaled by 1.1: semi-axes and bounding radius x 1.1, mass x 1.1^3,
    inertia x 1.1^5 (the values of a new particle of that size, to round-off), velocities
    and angular velocities kept; with hold_mass the mass stays and the inertia goes x 1.1^2."""
    shape = sqdem.Superquadric((2e-3, 1e-3, 1e-3))
    for hold in (False, True):
        sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=1e-5, gravity=(0, 0, 0))
        sim.add_particles(shape, MAT, [[0, 0, 0]], velocities=[[0.1, 0, 0]], angular_velocities=[[0, 0, 3.0]])
        mass, inertia = sim.store.array("mass").copy(), sim.store.array("inertia").copy()
        sim.scale_particles(1.1, hold_mass=hold)
        big = sqdem.Superquadric((2.2e-3, 1.1e-3, 1.1e-3))
        np.testing.assert_allclose(sim.store.array("semi_axes")[0], big.semi_axes, rtol=1e-15)
        assert sim.store.array("bounding_radius")[0] == pytest.approx(big.bounding_radius, rel=1e-15)
        assert sim.shapes == [sqdem.Superquadric(tuple(1.1 * a for a in shape.semi_axes))]
        np.testing.assert_allclose(sim.store.array("mass"), mass * (1.0 if hold else 1.1**3), rtol=1e-14)
        np.testing.assert_allclose(sim.store.array("inertia"), inertia * 1.1 ** (2 if hold else 5), rtol=1e-14)
        if not hold:
            assert sim.store.array("mass")[0] == pytest.approx(MAT.density * big.volume, rel=1e-12)
        sim.run(1)
        np.testing.assert_allclose(sim.state()["angular_velocities"][0], [0, 0, 3.0], rtol=1e-12)
        np.testing.assert_allclose(sim.state()["velocities"][0], [0.1, 0, 0], rtol=1e-12)
    with pytest.raises(ValueError, match=r"factor = -1 is out of range"):
        sim.scale_particles(-1)


def _spheroid_pairs(side, centres, quats):
    """Oblate spheroids (1, 1, 0.5 mm) at rest in a periodic cube of ``side`` m."""
    sim = sqdem.Simulation(box=((0, 0, 0), (side,) * 3), periodic=(True, True, True), dt=1e-6, gravity=(0, 0, 0))
    sim.add_particles(sqdem.Superquadric((1e-3, 1e-3, 0.5e-3)), MAT, centres, quats)
    return sim


@pytest.mark.parametrize("change", ["grow", "compress"])
def test_a_gap_closed_by_growth_or_compression_is_a_contact_at_once(change):
    """Pairs of tilted oblate spheroids 20-60 um apart (one across the periodic boundary),
    found apart by a step (whose motion bound then skips them while they do not move), then
    grown by 5% or with the box compressed by 5%: every gap so closed is a contact at the
    next force evaluation, with the overlap a fresh simulation of the new state finds (to
    1e-9), not found later when it has become deep (the oblate spheroids grown to jamming
    spun up to 1000 rad/s from such contacts)."""
    from sqdem.rotation import random_quaternions

    side = 0.02
    q = random_quaternions(6, np.random.default_rng(3))
    centres = np.array([[0.005, 0.005, 0.005], [0.0, 0.0, 0.0], [0.012, 0.01, 0.01], [0.0, 0.0, 0.0],
                        [0.0185, 0.015, 0.008], [0.0, 0.0, 0.0]])  # fmt: skip
    for k in (1, 3, 5):  # each partner along x, 20 (k + 1) / 2 um past touching (bisected)
        touching, apart = 0.5e-3, 3e-3
        while apart - touching > 1e-9:
            gap = 0.5 * (touching + apart)
            centres[k] = centres[k - 1] + [gap, 0.0, 0.0]
            probe = _spheroid_pairs(side, centres[[k - 1, k]] % side, q[[k - 1, k]])
            probe.run(0)
            touching, apart = (gap, apart) if len(probe.contacts["overlap"]) else (touching, gap)
        centres[k] = centres[k - 1] + [apart + 20e-6 * (k + 1) / 2, 0.0, 0.0]
    centres %= side
    assert centres[5, 0] < 0.002  # (the last pair across the boundary)
    sim = _spheroid_pairs(side, centres, q)
    sim.run(2)
    assert not len(sim.contacts["overlap"])
    if change == "grow":
        sim.scale_particles(1.05)
        fresh = _spheroid_pairs(side, centres, q)
        fresh.scale_particles(1.05)
    else:
        sim.scale_box([0.95, 0.95, 0.95])
        mapped = side / 2 + 0.95 * (centres - side / 2)
        fresh = sqdem.Simulation(box=((0.0005,) * 3, (side - 0.0005,) * 3), periodic=(True, True, True), dt=1e-6,
                                 gravity=(0, 0, 0))  # fmt: skip
        fresh.add_particles(sqdem.Superquadric((1e-3, 1e-3, 0.5e-3)), MAT, mapped, q)
    sim.run(0)
    fresh.run(0)
    expected = fresh.contacts
    assert len(expected["overlap"]) == 3
    got = sim.contacts
    order = np.argsort(got["ids_i"] + 10 * got["ids_j"]), np.argsort(expected["ids_i"] + 10 * expected["ids_j"])
    np.testing.assert_allclose(got["overlap"][order[0]], expected["overlap"][order[1]], rtol=1e-9)


def test_growth_reaches_its_target_and_resumes_bit_identically(tmp_path):
    """60 spheres grown from phi = 0.2 to 0.45 and on to 0.5: the targets reached to
    round-off, nothing lost, orientations unit; grown to 0.45, checkpointed, read back and
    grown on to 0.5 it ends where the uninterrupted run does, bit for bit."""
    from sqdem.io.checkpoint import load_simulation, write_checkpoint

    runs = []
    for resume in (False, True):
        sim = _gas()
        first = grow(sim, rate=50.0, target_solid_fraction=0.45)
        assert first["stopped"] == "target" and first["solid_fraction"] == pytest.approx(0.45, rel=1e-12)
        if resume:
            write_checkpoint(tmp_path / "mid.npz", sim)
            sim = load_simulation(tmp_path / "mid.npz")
        second = grow(sim, rate=50.0, target_solid_fraction=0.5)
        assert second["solid_fraction"] == pytest.approx(0.5, rel=1e-12)
        assert sim.n_particles == 60 and sim.lost_particles == 0
        np.testing.assert_allclose(np.linalg.norm(sim.state()["orientations"], axis=1), 1.0, rtol=1e-12)
        runs.append(sim.state())
    for key in ("positions", "velocities", "orientations", "angular_velocities"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)


def test_relaxing_a_compressed_packing_balances_its_forces():
    """60 spheres grown past jamming (phi = 0.75) and relaxed by damped dynamics: the mean
    net force falls below 1e-3 of the mean contact force, and the pressure stays (jammed)."""
    sim = _gas()
    grow(sim, rate=50.0, target_solid_fraction=0.75)
    state = relax(sim)
    assert state["balanced"] and state["reduced_pressure"] > 1e-4


@pytest.mark.long
@pytest.mark.parametrize("bidisperse, phi_j, tolerance", [(False, 0.640, 0.005), (True, 0.64, 0.01)])
def test_frictionless_spheres_jam_at_the_literatures_solid_fraction_and_isostatic_z(bidisperse, phi_j, tolerance):
    """500 frictionless spheres (monodisperse, or 1 : 1.4 by size, half each), quenched from
    phi = 0.2 by damped growth, then brought down through reduced pressures 1e-3 ... 2.6e-5
    (sqdem.prepare.jamming_point): phi_J = 0.640 +- 0.005 and 0.64 +- 0.01, and the jammed
    contact number Z_c (rattlers excluded) within 2% of the isostatic 6 (O'Hern et al.,
    Phys. Rev. E 68, 011306, 2003). Measured 2026-12-24: monodisperse 0.6401, Z_c 5.894;
    bidisperse 0.6474, Z_c 5.887 (about 100 s each on the AMD EPYC, 2 threads)."""
    result = jamming_point(_gas(500, bidisperse=bidisperse))
    assert result["solid_fraction"] == pytest.approx(phi_j, abs=tolerance)
    assert result["error"] < tolerance
    assert result["coordination"] == pytest.approx(6.0, rel=0.02)


def _cubic_lattice(spacing, cells=4, radius=1e-3):
    """cells^3 spheres of ``radius`` (m) on a simple cubic lattice of ``spacing`` (m) filling
    a periodic box."""
    k = (np.arange(cells) + 0.5) * spacing
    sites = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
    sim = sqdem.Simulation(box=((0, 0, 0), (cells * spacing,) * 3), periodic=(True,) * 3, dt=4e-6,
                           gravity=(0, 0, 0))  # fmt: skip
    sim.add_particles(sqdem.Superquadric.sphere(radius), MAT, sites)
    return sim


def test_compressing_a_cubic_lattice_reaches_hertz_pressure():
    """A simple cubic lattice of 64 spheres (R = 1 mm, 2.05 mm apart) compressed by the
    servo to p / E* = 1e-4: it stops within the rule's 2% of the target, at rest, the lattice
    kept; and the pressure is Hertz's at the spacing it reached, F(2R - d) / d^2 with F =
    4/3 E* sqrt(R/2) delta^1.5 (measured: equal to 1e-12)."""
    from sqdem.prepare import PressureRule, compress

    sim = _cubic_lattice(2.05e-3)
    out = compress(sim, 1e-4, rate=2.0)
    assert out["stopped"] == "pressure"
    assert abs(out["reduced_pressure"] - 1e-4) <= PressureRule().tolerance * 1e-4
    e_star = MAT.youngs_modulus / (2.0 * (1.0 - MAT.poisson_ratio**2))
    d = out["box"][0] / 4
    hertz = 4.0 / 3.0 * e_star * np.sqrt(0.5e-3) * (2e-3 - d) ** 1.5
    assert out["reduced_pressure"] == pytest.approx(hertz / d**2 / e_star, rel=1e-9)
    assert out["box"][0] == out["box"][1] == out["box"][2]
    spacing = np.diff(np.sort(np.unique(np.round(sim.state()["positions"][:, 0], 9))))
    np.testing.assert_allclose(spacing, d, rtol=1e-6)


def test_compressing_a_cubic_lattice_along_one_axis_moves_that_length_alone():
    """The same lattice compressed along z alone to sigma_zz / E* = 1e-4: x and y keep
    their 2.05 mm (no contacts across them), and sigma_zz is Hertz's force at the z
    spacing over the x-y cell's area, F(2R - d_z) / d_x^2 (to 1e-9), within 2% of the
    target."""
    from sqdem.analysis import Packing, stress
    from sqdem.prepare import compress

    sim = _cubic_lattice(2.05e-3)
    out = compress(sim, 1e-4, axes="z", rate=2.0)
    assert out["stopped"] == "pressure"
    assert out["box"][:2] == [4 * 2.05e-3] * 2
    e_star = MAT.youngs_modulus / (2.0 * (1.0 - MAT.poisson_ratio**2))
    d_z = out["box"][2] / 4
    hertz = 4.0 / 3.0 * e_star * np.sqrt(0.5e-3) * (2e-3 - d_z) ** 1.5
    sigma = np.diag(stress(Packing.of(sim))) / e_star
    assert sigma[2] == pytest.approx(hertz / 2.05e-3**2 / e_star, rel=1e-9)
    assert sigma[2] == pytest.approx(1e-4, rel=0.02)
    assert abs(sigma[0]) < 1e-9 and abs(sigma[1]) < 1e-9


@pytest.mark.long
def test_servo_compression_jams_a_gas_and_one_axis_compression_moves_one_length():
    """60 frictionless bidisperse spheres from phi = 0.2 compressed isotropically to p / E*
    = 1e-5 (20-55 s: the packing creeps as it rearranges at the target): at rest at the
    target, nothing lost, phi near the jamming point (measured 0.629; this mixture's phi_J
    is 0.6474 for 500, docs/analysis.md, and 60 jam lower); then along z alone to 1e-4: the
    x and y lengths stay and sigma_zz reaches the target (the lateral stresses rise with it:
    1.1e-4 and 1.2e-4 measured, a jammed packing's response, not asserted)."""
    from sqdem.analysis import Packing, stress
    from sqdem.prepare import compress

    sim = _gas()
    out = compress(sim, 1e-5, rate=5.0)
    assert out["stopped"] == "pressure" and len(sim.state()["ids"]) == 60
    assert 0.60 < out["solid_fraction"] < 0.66
    lengths = np.array(out["box"])
    out = compress(sim, 1e-4, axes="z", rate=2.0)
    assert out["stopped"] == "pressure"
    assert out["box"][:2] == lengths[:2].tolist() and out["box"][2] < lengths[2]
    e_star = MAT.youngs_modulus / (2.0 * (1.0 - MAT.poisson_ratio**2))
    sigma = np.diag(stress(Packing.of(sim))) / e_star
    assert sigma[2] == pytest.approx(1e-4, rel=0.02)
    assert min(sigma[0], sigma[1]) > 1e-5  # (compressing z loads the packing across too)


def test_compress_refuses_what_it_cannot_do():
    """Each refusal names the parameter, its value and the range."""
    from sqdem.prepare import compress

    sim = _cubic_lattice(2.05e-3)
    with pytest.raises(ValueError, match=r"pressure = -1.0 is out of range"):
        compress(sim, -1.0)
    with pytest.raises(ValueError, match=r"axes = 'w' must name distinct axes"):
        compress(sim, 1e-4, axes="w")
    with pytest.raises(ValueError, match=r"keep = 0 is out of range"):
        compress(sim, 1e-4, keep=0)
    walled = sqdem.Simulation(box=((0, 0, 0), (1, 1, 1)), periodic=(True, True, False), dt=1e-5)
    with pytest.raises(ValueError, match=r"not periodic along z"):
        compress(walled, 1e-4)
    with pytest.raises(ValueError, match=r"factors = \[1.0, 1.0, 0.9\].*not periodic along z"):
        walled.scale_box([1.0, 1.0, 0.9])


PREPARED_CASE = """
[simulation]
dt = 1e-5
steps = 200
gravity = [0.0, 0.0, 0.0]
seed = 2
[domain]
box = [[0.0, 0.0, 0.0], [0.0101, 0.0101, 0.0101]]
periodic = [true, true, true]
[materials.m]
density = 1000.0
youngs_modulus = 1e7
poisson_ratio = 0.3
restitution = 0.2
friction = 0.0
[templates.ball]
semi_axes = [1e-3, 1e-3, 1e-3]
material = "m"
[[insert]]
kind = "random"
templates = ["ball"]
count = 40
region = { shape = "box", lo = [0.0, 0.0, 0.0], hi = [0.0101, 0.0101, 0.0101] }
[output]
checkpoint_every = 100
frame_every = 100
surfaces = false
"""


def _prepared(tmp_path, prepare: str):
    from sqdem.io.case import case_from_text

    return case_from_text(PREPARED_CASE + prepare, tmp_path / "case.toml")


def test_a_case_grows_its_packing_first_then_runs_its_steps_and_resumes(tmp_path):
    """A case's [prepare] grow to a solid fraction of 0.3 (from 0.16): prepare.json holds
    the target reached (to round-off) and the step it ended at, the case's 200 steps follow
    it, and a run stopped after the protocol and resumed ends bit-identical to the whole run."""
    import json

    from sqdem.io.runner import Runner

    case = _prepared(tmp_path, '[prepare]\nprotocol = "grow"\nrate = 20.0\ntarget_solid_fraction = 0.3\n')
    whole = Runner(case, tmp_path / "whole", quiet=True)
    whole.run()
    result = json.loads((tmp_path / "whole" / "prepare.json").read_text())
    assert result["stopped"] == "target" and result["solid_fraction"] == pytest.approx(0.3, rel=1e-12)
    assert whole.sim.step == result["step"] + 200
    Runner(case, tmp_path / "cut", stop_step=100, quiet=True).run()
    resumed = Runner(case, tmp_path / "cut", resume=True, quiet=True)
    resumed.run()
    a, b = resumed.sim.state(), whole.sim.state()
    assert a.step == b.step
    for k in ("positions", "velocities", "orientations"):
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.parametrize("prepare", [
    'protocol = "grow"\nrate = 20.0\ntarget_solid_fraction = 0.3\n',
    'protocol = "compress"\nrate = 5.0\npressure = 1e-5\nmax_steps = 1500\n',
    pytest.param('protocol = "jamming_point"\n', marks=pytest.mark.long),  # (100-220 s; the API's below is quick)
], ids=["grow", "compress", "jamming_point"])  # fmt: skip
def test_a_case_stopped_during_its_protocol_resumes_it_bit_identically(tmp_path, prepare):
    """A case's grow (to phi = 0.3), compress (1500 steps of the servo) and jamming_point
    (-m long) write checkpoints during the protocol, with its counters; resumed from one
    halfway through (the later ones removed, as after a crash), the run ends bit-identical
    to the uninterrupted one, with the same prepare.json."""
    import json
    import shutil

    from sqdem.io.checkpoint import checkpoint_path
    from sqdem.io.runner import Runner

    case = _prepared(tmp_path, "[prepare]\n" + prepare)
    case.data["output"]["keep_checkpoints"] = 100
    whole = Runner(case, tmp_path / "whole", quiet=True)
    whole.run()
    ended = json.loads((tmp_path / "whole" / "prepare.json").read_text())["step"]
    during = sorted(int(p.stem.split("_")[-1]) for p in (tmp_path / "whole" / "checkpoints").glob("*.npz"))
    during = [k for k in during if 0 < k < ended]
    assert len(during) >= 5, during
    cut = during[len(during) // 2]
    shutil.copytree(tmp_path / "whole", tmp_path / "cut")
    for p in (tmp_path / "cut").glob("prepare.json"):
        p.unlink()
    for p in (tmp_path / "cut" / "checkpoints").glob("*.npz"):
        if int(p.stem.split("_")[-1]) > cut:
            p.unlink()
    assert checkpoint_path(tmp_path / "cut" / "checkpoints", cut).exists()
    resumed = Runner(case, tmp_path / "cut", resume=True, quiet=True)
    resumed.run()
    assert (tmp_path / "cut" / "prepare.json").read_text() == (tmp_path / "whole" / "prepare.json").read_text()
    a, b = resumed.sim.state(), whole.sim.state()
    assert a.step == b.step == ended + 200
    for k in ("positions", "velocities", "orientations", "angular_velocities"):
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.slow  # (15 s)
def test_jamming_point_resumed_from_its_quench_or_its_descent_ends_bit_identically(tmp_path):
    """jamming_point (40 spheres, pressures 1e-3, 4e-4, 1.6e-4) checkpointed at a pause in
    its quench's growth, in its quench's relaxation and in its descent's, each read back and
    resumed with the pause's counters: the same phi_J, states and steps, and the same final
    state, bit for bit."""
    import json

    from sqdem.io.checkpoint import load_simulation, read_checkpoint, write_checkpoint

    pressures = (1e-3, 4e-4, 1.6e-4)
    sim = _gas(40)
    wanted, taken = {("quench", "grow"): 10, ("quench", "relax"): 100, ("descend", "relax"): 3}, {}
    seen: dict = {}

    def pause(counters):
        where = (counters["stage"], counters["inner"]["kind"])
        seen[where] = seen.get(where, 0) + 1
        if seen[where] == wanted.get(where):
            taken[where] = write_checkpoint(tmp_path / f"{where[0]}_{where[1]}.npz", sim,
                                            {"counters": np.array(json.dumps(counters))})  # fmt: skip

    whole = jamming_point(sim, pressures=pressures, pause=pause)
    assert set(taken) == set(wanted), seen
    for where, path in taken.items():
        again = load_simulation(path)
        counters = json.loads(str(read_checkpoint(path)[2]["counters"]))
        resumed = jamming_point(again, pressures=pressures, resume=counters)
        assert resumed == whole, where
        for key in ("positions", "velocities", "orientations"):
            np.testing.assert_array_equal(again.state()[key], sim.state()[key], err_msg=f"{where} {key}")


@pytest.mark.parametrize("prepare, message", [
    ('protocol = "compress"\n', r"prepare.pressure is required for protocol = 'compress'"),
    ('protocol = "grow"\nrate = 5.0\n', r"protocol = 'grow' needs target_solid_fraction or pressure"),
    ('protocol = "grow"\ntarget_solid_fraction = 0.5\naxes = "z"\n', r"prepare.axes does not apply to protocol = 'gr"),
    ('protocol = "compress"\npressure = 1e-4\naxes = "zz"\n', r"prepare.axes = 'zz' must name distinct axes"),
    ('protocol = "shake"\n', r"prepare.protocol"),
])  # fmt: skip
def test_a_prepare_table_is_checked(tmp_path, prepare, message):
    """Each mistake in [prepare] is a CaseError naming the key."""
    from sqdem.io.case import CaseError

    with pytest.raises(CaseError, match=message):
        _prepared(tmp_path, "[prepare]\n" + prepare)
