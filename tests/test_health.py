"""Health checks (sqdem.health): a run whose physics has gone wrong stops and says so, naming
the step, the particles and the likely cause; `sqdem run` then exits with status 3."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sqdem
from sqdem.health import EXIT_STATUS, HEALTH_EVERY, HealthError

ROOT = Path(__file__).resolve().parents[1]
BOX = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
MAT = sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.5)
BALL = sqdem.Superquadric.sphere(1e-3)


def _sim(**kw):
    return sqdem.Simulation(box=BOX, dt=1e-6, gravity=(0.0, 0.0, 0.0), **kw)


def test_a_non_finite_state_stops_the_run_naming_the_particle():
    """A force hook that returns NaN for particle 1: the run stops at the first check (step
    HEALTH_EVERY) with a HealthError naming particle 1 (not 0) and the check."""
    sim = _sim()
    sim.add_particles(BALL, MAT, [[0, 0, 0], [0.5, 0, 0]])
    sim.add_force(lambda t, ids, x, v, q, w: np.where(ids[:, None] == 1, np.nan, 0.0) * np.ones_like(x))
    pattern = (rf"step {HEALTH_EVERY}: non-finite check failed: .* particle\(s\) 1 at \[nan, nan, nan\] m; likely "
               r"cause: dt = 1% of the Rayleigh time")  # fmt: skip
    with pytest.raises(HealthError, match=pattern) as err:
        sim.run(100)
    assert err.value.check == "non-finite" and err.value.ids.tolist() == [1] and sim.step == HEALTH_EVERY


def test_an_overlap_beyond_the_limit_stops_the_run_or_warns(caplog):
    """Two balls placed 58% into each other (of the radius; the limit 30%): stop, naming both;
    with max_overlap_fraction = 0.7 nothing; with on_failure = "warn" one warning and the run
    goes on to its end."""
    import logging

    placed = [[0, 0, 0], [1.42e-3, 0, 0]]
    sim = _sim()
    sim.add_particles(BALL, MAT, placed)
    pattern = (r"overlap check failed: at step 1 an overlap of 5\d% of the smaller particle's smallest semi-axis \(the "
               r"limit, max_overlap_fraction: 30%\); particle\(s\) 0 at .*, 1 at ")  # fmt: skip
    with pytest.raises(HealthError, match=pattern):
        sim.run(50)
    loose = _sim(max_overlap_fraction=0.7)
    loose.add_particles(BALL, MAT, placed)
    loose.run(50)
    warned = _sim(on_failure="warn")
    warned.add_particles(BALL, MAT, placed)
    with caplog.at_level(logging.WARNING, logger="sqdem"):
        warned.run(50)
    assert warned.step == 50 and caplog.text.count("overlap check failed") == 1


def test_a_particle_through_a_wall_is_tunnelling_and_a_transient_overlap_is_not_missed():
    """A ball at 300 m/s crosses a floor within one step (dt 20 us, 6 mm a step; dt is 23% of
    its Rayleigh time): checked after that step (a run's last is always checked) the run
    stops naming it and the wall. Run on, the floor throws it back before the check at step
    HEALTH_EVERY; the overlap of its first steps (516% of its radius) was seen all the same
    (every step's deepest contact is kept for the next check)."""
    for steps, check in ((1, "tunnelling"), (100, "overlap")):
        sim = sqdem.Simulation(box=BOX, dt=2e-5, gravity=(0.0, 0.0, 0.0))
        sim.add_particles(BALL, MAT, [[0, 0, 2e-3]], velocities=[[0, 0, -300.0]])
        sim.add_wall([0, 0, 0], [0, 0, 1], MAT)
        with pytest.raises(HealthError, match=rf"{check} check failed") as err:
            sim.run(steps)
        if check == "tunnelling":
            assert "(wall 0: a plane through [0, 0, 0] m with normal [0, 0, 1])" in str(err.value)
            assert sim.step == 1
        else:
            assert sim.step == HEALTH_EVERY and err.value.ids.tolist() == [0]
            assert re.search(r"at step [12] an overlap of 5\d\d% of the smaller particle's smallest semi-axis",
                             str(err.value))  # fmt: skip


def test_kinetic_energy_from_nowhere_is_a_blow_up():
    """Balls at rest with nothing to move them, then their speeds scaled 100 x behind the
    simulation's back (as a bug would): the energy check names the fastest; gravity's
    and the walls' supply is allowed (a ball falling in a box with a moving floor)."""
    sim = _sim()
    sim.add_particles(BALL, MAT, [[0, 0, 0], [0.5, 0, 0]], velocities=[[0.01, 0, 0], [0.02, 0, 0]])
    sim.run(HEALTH_EVERY)
    sim.store.array("v")[:] *= 100.0
    with pytest.raises(HealthError, match=r"energy check failed: the kinetic energy grew to .* since the last check, "
                                          r"more than 10 x what gravity, the walls and the particles added could "
                                          r"supply; particle\(s\) 0 at .*, 1 at"):  # fmt: skip
        sim.run(HEALTH_EVERY)
    fall = sqdem.Simulation(box=BOX, dt=2e-5, gravity=(0.0, 0.0, -9.81))
    fall.add_particles(BALL, MAT, [[0, 0, 0.95]])
    fall.add_wall([0, 0, -0.95], [0, 0, 1], MAT, velocity=(0.5, 0, 0))
    fall.run(10000)  # 0.2 s of fall from rest, the floor sliding at 0.5 m/s
    assert fall.state()["velocities"][0, 2] < -1.9


def test_health_options_are_checked_and_kept_in_checkpoints(tmp_path):
    from sqdem.io.checkpoint import load_simulation, write_checkpoint

    with pytest.raises(ValueError, match=r"on_failure = 'explode' is not one of \['stop', 'warn'\]"):
        _sim(on_failure="explode")
    with pytest.raises(ValueError, match=r"max_overlap_fraction = 0.0 is out of range: it must be > 0 and <= 1"):
        _sim(max_overlap_fraction=0.0)
    sim = _sim(on_failure="warn", max_overlap_fraction=0.5)
    sim.add_particles(BALL, MAT, [[0, 0, 0]])
    back = load_simulation(write_checkpoint(tmp_path / "c.npz", sim))
    assert (back.on_failure, back.max_overlap_fraction) == ("warn", 0.5)


def test_a_blowing_up_case_exits_with_status_3_and_keeps_its_last_good_checkpoint(tmp_path):
    """examples/settling.toml at dt = 2e-3 s (19 x its Rayleigh time, allowed): `sqdem run`
    stops at the first failed check with one line naming the step, the check, particles
    and the cause (dt against the Rayleigh time), exit status 3; the checkpoints are those
    written before (the initial one only), and the failing state is the last frame."""
    text = (ROOT / "examples" / "settling.toml").read_text()
    text = re.sub(r"^dt = .*$", "dt = 2e-3\nallow_large_dt = true", text, count=1, flags=re.M)
    case = tmp_path / "blow.toml"
    case.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "sqdem.cli", "run", str(case), "--out", str(tmp_path / "o"),
                           "--quiet"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == EXIT_STATUS, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("sqdem: stopped:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.search(r"step \d+: \S+ check failed: .*particle\(s\).* likely cause: dt = \d+% of the Rayleigh time",
                     lines[0]), lines[0]  # fmt: skip
    step = int(re.search(r"step (\d+):", lines[0]).group(1))
    frames = sorted((tmp_path / "o" / "vtk").glob("centres_*.vtu"))
    assert int(re.search(r"(\d+)", frames[-1].stem).group(1)) == step
    assert all(int(re.search(r"(\d+)", p.stem).group(1)) < step for p in (tmp_path / "o" / "checkpoints").glob("*.npz"))


def test_losses_past_max_lost_stop_the_run():
    """Six of ten balls thrown out of an open box: with max_lost = 0.5 (a fraction) the run
    stops once the sixth is out, naming the count and ids; with max_lost = 6 (a count) or
    unset it goes on, the losses counted."""
    def thrown(**kw):
        sim = sqdem.Simulation(box=((-0.02, -0.02, -0.02), (0.02, 0.02, 0.02)), dt=1e-5, gravity=(0, 0, 0), **kw)
        x = np.column_stack([np.linspace(-0.015, 0.015, 10), np.zeros(10), np.zeros(10)])
        v = np.zeros((10, 3))
        v[:6, 1] = 10.0  # 20 mm to the side at 10 m/s: out by step 200
        sim.add_particles(BALL, MAT, x, velocities=v)
        return sim

    with pytest.raises(HealthError, match=r"lost check failed: 6 of the 10 particles added left the box, more than "
                                          r"max_lost = 0.5; the last ids lost: \[1, 2, 3, 4, 5\]"):  # fmt: skip
        thrown(max_lost=0.5).run(400)
    for kw in ({"max_lost": 6}, {}):
        sim = thrown(**kw)
        sim.run(400)
        assert sim.lost_particles == 6
    with pytest.raises(ValueError, match=r"max_lost = 2.5 is out of range"):
        thrown(max_lost=2.5)


SHEET = (np.array([[-1e-2, -1e-2, 0.0], [1e-2, -1e-2, 0.0], [1e-2, 1e-2, 0.0], [-1e-2, 1e-2, 0.0]]),
         np.array([[0, 1, 2], [0, 2, 3]]))  # a 20 mm square sheet at z = 0: an open mesh, no solid side


def _sheet_case(position, velocity, sheet_velocity=(0.0, 0.0, 0.0), periodic=(False, False, False), gravity=0.0):
    sim = sqdem.Simulation(box=BOX, periodic=periodic, dt=2e-5, gravity=(0.0, 0.0, gravity))
    sim.add_particles(BALL, MAT, [position], velocities=[velocity])
    sim.add_mesh(SHEET, MAT, velocity=sheet_velocity)
    return sim


def test_a_particle_through_a_mesh_sheet_is_tunnelling():
    """A mesh has no solid side, so the check follows each centre's path between checks: a
    ball at 300 m/s (6 mm a step, 1 mm radius) is through the 20 mm sheet in one step; a
    sheet at 300 m/s goes through a ball at rest. Both stop the run naming the mesh, its
    face and the ball, whether checked after that step or HEALTH_EVERY steps later."""
    cases = (((0.0, 0.0, 2e-3), (0.0, 0.0, -300.0), (0.0, 0.0, 0.0)),  # the ball through the sheet
             ((3e-3, -4e-3, 2e-3), (0.0, 0.0, 0.0), (0.0, 0.0, 300.0)))  # the sheet through the ball
    for position, velocity, sheet_velocity in cases:
        for steps in (1, HEALTH_EVERY):
            sim = _sheet_case(position, velocity, sheet_velocity)
            with pytest.raises(HealthError, match=r"tunnelling check failed: a particle went through a wall \(wall "
                                                  r"0: the mesh 'arrays' of 2 triangles\): its centre crossed its face "
                                                  r"[01] since step 0") as err:  # fmt: skip
                sim.run(steps)
            assert err.value.ids.tolist() == [0] and sim.step == steps
    # another ball lost through the box's side in the same interval: the rows then and now differ
    sim = _sheet_case((0.0, 0.0, 2e-3), (0.0, 0.0, -300.0))
    sim.add_particles(BALL, MAT, [[0.0, 0.999, 0.5]], velocities=[[0.0, 300.0, 0.0]])
    with pytest.raises(HealthError, match=r"tunnelling check failed: .* its centre crossed its face") as err:
        sim.run(HEALTH_EVERY)
    assert err.value.ids.tolist() == [0] and sim.lost_particles == 1


def test_paths_beside_along_and_with_a_mesh_are_not_tunnelling():
    """No false alarms: a ball passing beside the sheet's edge at 300 m/s (2 mm clear of it),
    one resting on it under gravity, one carried along with the moving sheet, and one that
    leaves a periodic box through its top face above the sheet and comes in at the bottom
    (its wrapped jump crosses the sheet's plane inside the sheet: the path is the minimum
    image, 2 mm a step, not the 2 m jump)."""
    runs = [_sheet_case((1.2e-2, 0.0, 2e-3), (0.0, 0.0, -300.0)),
            _sheet_case((0.0, 0.0, 1e-3 - 2e-6), (0.0, 0.0, 0.0), gravity=-9.81),
            _sheet_case((0.0, 0.0, 2e-3), (0.0, 0.0, 300.0), sheet_velocity=(0.0, 0.0, 300.0)),
            _sheet_case((0.0, 0.0, 0.999), (0.0, 0.0, 100.0), periodic=(False, False, True))]
    for sim in runs:
        sim.run(3 * HEALTH_EVERY + 1)
    assert runs[1].state()["positions"][0, 2] > 0.5e-3  # (resting on the sheet, not through it)
    assert -0.9 < runs[3].state()["positions"][0, 2] < -0.85  # (wrapped once: through the top face)


def test_a_mesh_smaller_than_the_particles_is_warned_of(caplog):
    """The 20 mm sheet scaled by 0.001 (an STL in metres read as millimetres) under a 2 mm
    ball: one warning naming the mesh, its size and the scale; at scale 1, none."""
    for scale, warned in ((1e-3, True), (1.0, False)):
        sim = sqdem.Simulation(box=BOX, dt=1e-5, gravity=(0.0, 0.0, 0.0))
        sim.add_mesh(SHEET, MAT, scale=scale)
        sim.add_particles(BALL, MAT, [[0.0, 0.0, 0.5]])
        caplog.clear()
        sim.run(1)
        found = [r.getMessage() for r in caplog.records if "is its scale right" in r.getMessage()]
        assert bool(found) == warned
        if warned:
            assert found[0].startswith("mesh wall 0 ('arrays') is 2.83e-05 m across, less than the largest particle")
