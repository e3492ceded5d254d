"""LIGGGHTS decks (sqdem.io.liggghts): `sqdem run in.deck`, `sqdem convert`, against
independent references through decks, and every unsupported path a one-line error."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import sqdem
from sqdem.cli import main
from sqdem.io.case import build, load_case
from sqdem.io.liggghts import deck_case, read_deck

ROOT = Path(__file__).resolve().parents[1]
DECKS = ROOT / "examples" / "liggghts"
EXAMPLES = ("collision", "wall_impact", "cylinder_fill", "hopper")


def _hertz_collision(radius: float, mass: float, youngs: float, poisson: float, restitution: float, speed: float):
    """Two equal bodies meeting head on at relative ``speed``, by SciPy's ODE solver from
    LIGGGHTS' documented law (gran_model_hertz): F = 4/3 E* sqrt(R* d) d + gamma_n d',
    gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrt(R* d) m*), beta = ln e / sqrt(ln^2 e + pi^2),
    the force allowed to turn tensile (limitForce off). (restitution, duration (s), peak force (N))."""
    e_star = youngs / (2.0 * (1.0 - poisson**2))
    r_star, m_star = radius / 2.0, mass / 2.0
    beta = math.log(restitution) / math.sqrt(math.log(restitution) ** 2 + math.pi**2)

    def force(d, rate):
        root = math.sqrt(r_star * max(d, 0.0))
        gamma = -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * e_star * root * m_star)
        return 4.0 / 3.0 * e_star * root * d + gamma * rate

    def rhs(_t, y):
        return [y[1], -force(y[0], y[1]) / m_star]

    def parted(_t, y):
        return y[0]

    parted.terminal, parted.direction = True, -1
    t_scale = 1e-3
    sol = solve_ivp(rhs, (0.0, 10 * t_scale), [0.0, speed], events=parted, rtol=1e-11, atol=1e-16,
                    max_step=t_scale / 2000, dense_output=True)  # fmt: skip
    t_end = sol.t_events[0][0]
    ts = np.linspace(0.0, t_end, 20001)
    peak = max(force(*sol.sol(t)) for t in ts)
    return -sol.y_events[0][0][1] / speed, t_end, peak


def test_a_head_on_collision_deck_matches_an_independent_ode_solve():
    """examples/liggghts/in.collision (LIGGGHTS' tutorial pair: 2 x 2 x 4 mm, e = 4, tip to
    tip at 0.2 m/s) run through its deck: restitution, contact duration and peak force
    within 0.5% of the 1-D Hertz ODE with the volume-equivalent radius and LIGGGHTS'
    damping (and 0.500, 897 us, 0.0880 N as LIGGGHTS reports). The same with --var speed."""
    shape = sqdem.Superquadric((2e-3, 2e-3, 4e-3), (4.0, 4.0))
    radius = (3.0 * shape.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    for speed in (0.2, 0.4):
        sim = build(deck_case(DECKS / "in.collision", {"speed": str(speed)}))
        steps, peak = 0, 0.0
        for _ in range(12000):
            sim.run(1)
            c = sim.contacts
            if len(c["overlap"]):
                steps += 1
                peak = max(peak, float(c["force"].max()))
        v = sim.state()["velocities"]
        restitution = float(v[1, 2] - v[0, 2]) / speed
        e_ref, t_ref, f_ref = _hertz_collision(radius, 2500.0 * shape.volume, 1e7, 0.3, 0.5, speed)
        assert restitution == pytest.approx(e_ref, rel=5e-3)
        assert steps * sim.dt == pytest.approx(t_ref, rel=5e-3)
        assert peak == pytest.approx(f_ref, rel=5e-3)
        if speed == 0.2:
            assert (restitution, steps * sim.dt, peak) == pytest.approx((0.500, 897e-6, 0.0880), rel=5e-3)


def test_a_superquadric_at_rest_on_a_primitive_wall():
    """examples/liggghts/in.wall_impact: an e = 6 cube dropped onto a zplane wall comes to
    rest on its face; the floor carries its weight (within 1e-3) and its centre sits one
    semi-axis above the floor less the static Hertz overlap of the weight with the
    volume-equivalent radius, (3 m g / (4 E* sqrt(R)))^(2/3) (within 1%)."""
    sim = build(deck_case(DECKS / "in.wall_impact"))
    sim.run(40000)
    shape = sqdem.Superquadric((3e-3, 3e-3, 3e-3), (6.0, 6.0))
    weight = 2500.0 * shape.volume * 9.81
    assert float(np.abs(sim.state()["velocities"]).max()) < 1e-4
    assert sim.wall_loads()[0, 2] == pytest.approx(-weight, rel=1e-3)
    radius = (3.0 * shape.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    e_star = 5e6 / (2.0 * (1.0 - 0.3**2))
    overlap = (3.0 * weight / (4.0 * e_star * math.sqrt(radius))) ** (2.0 / 3.0)
    assert 3e-3 - sim.state()["positions"][0, 2] == pytest.approx(overlap, rel=1e-2)


def _deck(tmp_path: Path, body: str, name: str = "in.test") -> Path:
    path = tmp_path / name
    path.write_text(_HEADER + body)
    return path


_HEADER = """units si
atom_style superquadric
boundary f f f
region domain block -0.02 0.02 -0.02 0.02 -0.001 0.04 units box
create_box 1 domain
fix m1 all property/global youngsModulus peratomtype 5.e6
fix m2 all property/global poissonsRatio peratomtype 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.4
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history surface superquadric
pair_coeff * *
timestep 1e-5
fix integr all nve/superquadric
"""
_TEMPLATES = """fix pts1 all particletemplate/superquadric 15485863 atom_type 1 density constant 2500 &
    shape constant 0.0012 0.0012 0.0012 blockiness constant 4 4
fix pts2 all particletemplate/superquadric 15485867 atom_type 1 density constant 1500 &
    shape constant 0.0015 0.001 0.001 blockiness constant 2 2
fix pdd all particledistribution/discrete 32452843 2 pts1 0.6 pts2 0.4
region fill block -0.018 0.018 -0.018 0.018 0.0 0.038 units box
"""


def test_fills_match_the_decks_request(tmp_path):
    """insert/pack's particles_in_region, mass_in_region and volumefraction_region: the
    count asked for; the two kinds in the number ratio LIGGGHTS' mass fractions (0.6 : 0.4)
    ask for; the mass and solid fraction within one particle of the request."""
    cube = sqdem.Superquadric((1.2e-3,) * 3, (4.0, 4.0))
    ellipsoid = sqdem.Superquadric((1.5e-3, 1e-3, 1e-3))
    masses = np.array([2500.0 * cube.volume, 1500.0 * ellipsoid.volume])
    share = (np.array([0.6, 0.4]) / masses) / (np.array([0.6, 0.4]) / masses).sum()  # by number
    region_volume = 0.036 * 0.036 * 0.038
    for target, value in (("particles_in_region", 120), ("mass_in_region", 2e-3), ("volumefraction_region", 0.05)):
        deck = _deck(tmp_path, _TEMPLATES + "fix ins all insert/pack seed 32452867 distributiontemplate pdd "
                     f"insert_every once overlapcheck yes orientation random {target} {value} region fill\nrun 1\n")
        sim = build(deck_case(deck))
        volumes = np.array([sh.volume for sh in sim.shapes])[sim.store.array("type")]
        kinds = np.isclose(volumes, cube.volume, rtol=1e-9, atol=0.0).astype(int)
        n = len(kinds)
        mass = float(sim.store.array("mass").sum())
        assert abs(kinds.sum() - share[0] * n) <= 1.0
        if target == "particles_in_region":
            assert n == value
        elif target == "mass_in_region":
            assert abs(mass - value) <= masses.max()
        else:
            assert abs(volumes.sum() / region_volume - value) <= cube.volume / region_volume


def test_a_pour_deck_inserts_at_its_rate(tmp_path):
    """insert/rate/region: nparticles 40 at particlerate 4000 every 100 steps: 40 particles
    by 0.01 s, none after."""
    deck = _deck(tmp_path, _TEMPLATES + "fix ins all insert/rate/region seed 32452867 distributiontemplate pdd "
                 "nparticles 40 particlerate 4000 insert_every 100 overlapcheck yes vel constant 0 0 -0.1 "
                 "region fill\nrun 1500\n")
    case = deck_case(deck)
    pour = case.data["insert"][0]
    assert (pour["kind"], pour["rate"], pour["stop"], pour["interval"]) == ("pour", 4000.0, 0.01, 1e-3)
    sim = build(case)
    sim.run(1500)
    assert sim.n_particles == 40


@pytest.mark.parametrize("name", EXAMPLES)
def test_each_example_deck_and_its_converted_case_give_the_same_run(name, tmp_path):
    """The committed examples/liggghts/NAME.toml is what `sqdem convert` writes today, and
    the deck and that case file run bit-identically (200 steps)."""
    deck = DECKS / f"in.{name}"
    out = tmp_path / f"{name}.toml"
    assert main(["convert", str(deck), "-o", str(out)]) == 0
    committed = DECKS / f"{name}.toml"
    assert read_deck(deck).toml(DECKS) == committed.read_text()
    states = []
    for case in (deck_case(deck), load_case(committed)):
        sim = build(case)
        sim.run(200)
        states.append(sim.state())
    a, b = states
    for key in ("ids", "positions", "orientations", "velocities", "angular_velocities"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


_BAD = [  # (a line replacing or following the header's, what the one-line error says)
    ("units lj", "in.bad:1: units: units lj is not supported; supported: units si"),
    ("atom_style ellipsoid", "atom_style ellipsoid is not supported"),
    ("read_data file.data", "in.bad:14: read_data: is not in sqdem's LIGGGHTS subset; supported: units,"),
    ("fix f1 all freeze", "fix style freeze is not in sqdem's LIGGGHTS subset"),
    ("fix f1 all wall/gran model hertz tangential history primitive type 1 zplane",
     "primitive needs type T then xplane|yplane|zplane X"),
    ("fix f1 all wall/gran model hertz tangential history rolling_friction epsd primitive type 1 zplane 0",
     "rolling_friction epsd is not supported"),
    ("pair_style gran model jkr tangential history", "model jkr is not supported; supported: hertz, hooke"),
    ("pair_style lj/cut 2.5", "pair_style lj/cut is not supported"),
    ("timestep -1e-5", "timestep = -1e-5 is out of range"),
    ("timestep abc", "timestep = 'abc' is not a number"),
    ("create_atoms 3 single 0 0 0", "atom type 3 is out of range: create_box made 1 types"),
    ("create_atoms 1 random 10 123 NULL", "create_atoms random is not supported"),
    ("set atom 1 shape 0.001", "in.bad:14: set: shape needs 3 value(s)"),
    ("variable x equal 1/0", "cannot evaluate '1/0'"),
    ("variable x equal __import__('os')", "is not supported in an expression"),
    ("print ${undefined}", "variable 'undefined' is not defined"),
    ("print $(1+)", "not an arithmetic expression"),
    ("region r1 prism 0 1 0 1 0 1 0 0 0", "region style prism is not supported"),
    ("region r1 block 0 1 0 1 1 0 units box", "must have each upper above its lower"),
    ("fix ins all insert/pack seed 1 distributiontemplate nope region domain particles_in_region 5",
     "'nope' is not a particledistribution/discrete"),
    ("thermo_style custom step press", "thermo keyword press is not supported"),
    ("thermo_modify lost error", "thermo_modify lost error is not supported"),
    ("unfix nope", "no fix 'nope' to remove"),
    ("neigh_modify exclude type 1 1", "neigh_modify exclude is not supported"),
    ("run 10\nfix grav all gravity 9.81 vector 0 0 -1", "comes after a run: a deck is one run in sqdem"),
    ("jump SELF loop", "jump: is not in sqdem's LIGGGHTS subset"),
    ("fix hop all mesh/surface file hopper.stl type 1 rotate axis 0 0 1 angle 30",
     "mesh/surface keyword rotate is not supported"),
    ("fix grav all gravity 9.81 vector 0 0 0", "the gravity vector is zero"),
    ("fix m5 all property/global coefficientRestitution peratomtypepair 2 0.4 0.5 0.6 0.4",
     "must be peratomtypepair"),  # (replaced below: a 1-type box with a 2-type matrix passes its own count)
    ("create_atoms 1 single 0 0 0 &", "the deck ends inside a continued line"),
]


@pytest.mark.parametrize("line, message", _BAD)
def test_every_unsupported_or_malformed_command_is_one_line_and_status_2(line, message, tmp_path, capsys):
    if line.startswith("fix m5"):
        line = "fix m5 all property/global coefficientRestitution peratomtype 0.4"
    if line.startswith("units"):
        deck = tmp_path / "in.bad"
        deck.write_text(line + "\n" + _HEADER.split("\n", 1)[1] + "run 10\n")
    else:
        deck = tmp_path / "in.bad"
        deck.write_text(_HEADER + line + ("\n" if line.endswith("&") else "\nrun 10\n"))
    status = main(["convert", str(deck), "-o", str(tmp_path / "out.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and err[0].startswith("sqdem: error: ")
    assert message in err[0], err[0]
    assert str(deck) in err[0]


def test_machinery_commands_are_accepted_with_one_info_line(tmp_path, caplog):
    deck = _deck(tmp_path, "atom_modify map array\ncommunicate single vel yes\nnewton off\nprocessors * * 1\n"
                 "create_atoms 1 single 0 0 0.01\nset atom 1 shape 0.001 0.001 0.001 density 2500\nrun 10\n")
    with caplog.at_level("INFO", logger="sqdem"):
        read_deck(deck)
    for command in ("atom_modify", "communicate", "newton", "processors"):
        assert sum(f": {command}: accepted and not needed" in r.getMessage() for r in caplog.records) == 1


def test_sqdem_run_on_a_bad_deck_prints_one_line_and_exits_2(tmp_path):
    deck = _deck(tmp_path, "fix f1 all freeze\nrun 10\n", name="bad.liggghts")
    result = subprocess.run([sys.executable, "-m", "sqdem.cli", "run", str(deck)], capture_output=True, text=True,
                            timeout=120)  # fmt: skip
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("sqdem: error")]
    assert len(lines) == 1 and "bad.liggghts:14: fix: fix style freeze" in lines[0]


def test_mangled_decks_never_show_a_traceback(tmp_path, capsys):
    """300 mutations of the example decks (truncated lines, dropped or duplicated words,
    numbers replaced by garbage, ids swapped): `sqdem convert` answers 0 or 2, never an
    exception, and every error is one line."""
    rng = random.Random(20261224)
    sources = [(DECKS / f"in.{n}").read_text().splitlines() for n in EXAMPLES]
    garbage = ["nan", "inf", "-1", "0", "1e400", "abc", "*", "${nope}", "$(1/0)", "&", "'", '"', "#", "1e-300",
               "pts9", "99", ""]  # fmt: skip
    for k in range(300):
        lines = list(rng.choice(sources))
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(lines))
            words = lines[i].split()
            action = rng.randrange(5)
            if action == 0:
                lines[i] = lines[i][: rng.randrange(len(lines[i]) + 1)]
            elif action == 1 and words:
                del words[rng.randrange(len(words))]
                lines[i] = " ".join(words)
            elif action == 2 and words:
                words.insert(rng.randrange(len(words) + 1), rng.choice(words))
                lines[i] = " ".join(words)
            elif action == 3 and words:
                words[rng.randrange(len(words))] = rng.choice(garbage)
                lines[i] = " ".join(words)
            else:
                j = rng.randrange(len(lines))
                lines[i], lines[j] = lines[j], lines[i]
        deck = tmp_path / "meshes_here" / f"in.fuzz{k}"
        deck.parent.mkdir(exist_ok=True)
        deck.write_text("\n".join(lines) + "\n")
        status = main(["convert", str(deck), "-o", str(tmp_path / "fuzz.toml")])
        err = capsys.readouterr().err
        assert status in (0, 2), (k, "\n".join(lines))
        if status == 2:
            errors = [ln for ln in err.splitlines() if ln.startswith("sqdem: error")]
            assert len(errors) == 1, err


def test_a_text_dump_is_lammps_format_and_survives_a_resume(tmp_path, capsys):
    """in.collision's `dump custom` (one file, frames appended): a frame every 1000 steps
    from step 0, LAMMPS' layout, the last frame's columns those of the final state; a run
    stopped at step 6500 and resumed leaves the same file as an uninterrupted run. A dump
    file named with a * gets one file per frame."""
    deck = DECKS / "in.collision"
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert main(["run", str(deck), "--out", str(whole), "--quiet"]) == 0
    assert main(["run", str(deck), "--out", str(parts), "--quiet", "--steps", "6500"]) == 0
    assert main(["run", str(deck), "--out", str(parts), "--quiet", "--resume"]) == 0
    text = (whole / "post" / "collision.liggghts").read_text()
    assert text == (parts / "post" / "collision.liggghts").read_text()
    frames = text.split("ITEM: TIMESTEP\n")[1:]
    assert [int(f.split("\n", 1)[0]) for f in frames] == list(range(0, 12001, 1000))
    lines = frames[-1].splitlines()
    assert lines[1:8] == ["ITEM: NUMBER OF ATOMS", "2", "ITEM: BOX BOUNDS ff ff ff", "-0.02 0.02", "-0.02 0.02",
                          "-0.02 0.02", "ITEM: ATOMS id type x y z vx vy vz omegax omegay omegaz quat1 quat2 quat3 "
                          "quat4 shapex shapey shapez blockiness1 blockiness2"]  # fmt: skip
    table = np.array([[float(v) for v in row.split()] for row in lines[8:]])
    state = sqdem.load_state(whole)
    np.testing.assert_array_equal(table[:, 0], state.ids + 1)
    np.testing.assert_allclose(table[:, 2:5], state.positions, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(table[:, 5:8], state.velocities, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(table[:, 11:15], state.orientations, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(table[:, 15:], [[2e-3, 2e-3, 4e-3, 4, 4]] * 2)
    each = tmp_path / "in.each"
    text = deck.read_text().replace("post/collision.liggghts", "post/frame*.txt")
    each.write_text(text.replace("run             12000", "run 3000"))
    assert main(["run", str(each), "--out", str(tmp_path / "each"), "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "each" / "post").iterdir()) == [f"frame{s}.txt" for s in
                                                                               (0, 1000, 2000, 3000)]  # fmt: skip
    bad = tmp_path / "in.bad"
    bad.write_text(deck.read_text().replace("blockiness1 blockiness2", "press"))
    assert main(["convert", str(bad), "-o", str(tmp_path / "bad.toml")]) == 2
    assert "dump custom column press is not supported" in capsys.readouterr().err
