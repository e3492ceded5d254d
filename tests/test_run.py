"""`sqdem run` end to end: output files that VTK reads, thermo, checkpoints, resume
(bit-identical, also after SIGKILL in the middle of writing a checkpoint)."""

import csv
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import sqdem
from sqdem.io.checkpoint import latest_checkpoint
from sqdem.io.runner import THERMO_COLUMNS

CASE = Path(__file__).parent / "data" / "cases" / "small.toml"


def _run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "sqdem.cli", "run", *map(str, args), "--quiet"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def _same_state(a, b):
    assert a.step == b.step and a.time == b.time
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    _run(CASE, "--out", out)
    return out


def test_output_files_open_in_vtk(uninterrupted):
    vtk = pytest.importorskip("vtk")
    out = uninterrupted
    rows = list(csv.DictReader(open(out / "thermo.csv")))
    assert tuple(rows[0]) == THERMO_COLUMNS
    assert [int(r["step"]) for r in rows] == list(range(0, 401, 50))
    final = sqdem.load_state(out)
    assert int(rows[-1]["particles"]) == final.n_particles == 110  # 30 packed + pours of 20 at steps 0, 100, 200, 300
    series = ET.parse(out / "particles.pvd").getroot().find("Collection")
    files = [d.get("file") for d in series]
    assert [float(d.get("timestep")) for d in series] == pytest.approx([0, 1e-3, 2e-3, 3e-3, 4e-3])
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(out / files[-1]))
    reader.Update()
    poly = reader.GetOutput()
    res = 6  # the default resolution: 6 r^2 + 2 vertices and 12 r^2 triangles per particle
    assert poly.GetNumberOfPoints() == 110 * (6 * res * res + 2)
    assert poly.GetNumberOfPolys() == 110 * 12 * res * res
    pd = poly.GetPointData()
    for name, comps in (("id", 1), ("velocity", 3), ("angular_velocity", 3), ("force", 3), ("shape", 3),
                        ("blockiness", 2), ("type", 1)):  # fmt: skip
        arr = pd.GetArray(name)
        assert arr is not None and arr.GetNumberOfComponents() == comps, name
    ids = np.array([pd.GetArray("id").GetValue(k) for k in range(poly.GetNumberOfPoints())])
    assert sorted(set(ids.tolist())) == final.ids.tolist()
    ugrid = vtk.vtkXMLUnstructuredGridReader()
    ugrid.SetFileName(str(out / files[-1].replace("particles", "centres").replace(".vtp", ".vtu")))
    ugrid.Update()
    grid = ugrid.GetOutput()
    assert grid.GetNumberOfPoints() == grid.GetNumberOfCells() == 110
    pts = np.array([grid.GetPoint(k) for k in range(110)])
    np.testing.assert_allclose(pts, final.positions, rtol=0, atol=1e-12)


def test_resume_is_bit_identical(uninterrupted, tmp_path):
    _run(CASE, "--out", tmp_path, "--steps", 250)  # stops between checkpoints (every 100 steps)
    assert sqdem.load_state(tmp_path).step == 250  # (a checkpoint is written where a run stops)
    _run(CASE, "--out", tmp_path, "--resume")
    _same_state(sqdem.load_state(tmp_path), sqdem.load_state(uninterrupted))
    assert (tmp_path / "thermo.csv").read_text().splitlines()[1:-1] != []
    full = [r.split(",")[:9] for r in (uninterrupted / "thermo.csv").read_text().splitlines()]
    resumed = [r.split(",")[:9] for r in (tmp_path / "thermo.csv").read_text().splitlines()]
    assert resumed == full  # the same lines (but the wall time), none twice


KILL_IN_CHECKPOINT = """
import os, signal, sys
import numpy as np
from sqdem import cli
from sqdem.io import checkpoint
calls = 0
real = np.savez
def torn_savez(fh, **arrays):
    global calls
    calls += 1
    if calls == 3:  # the third checkpoint: write part of it, then die like kill -9
        real(fh, **dict(list(arrays.items())[: len(arrays) // 2]))
        fh.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    real(fh, **arrays)
checkpoint.np.savez = torn_savez
sys.exit(cli.main(sys.argv[1:]))
"""


def test_sigkill_during_a_checkpoint_resumes_from_the_last_good_one(uninterrupted, tmp_path):
    proc = subprocess.run([sys.executable, "-c", KILL_IN_CHECKPOINT, "run", str(CASE), "--out", str(tmp_path),
                           "--quiet"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == -9, proc.stderr
    folder = tmp_path / "checkpoints"
    assert (folder / "checkpoint_000000300.npz.tmp").exists()  # the torn file
    assert latest_checkpoint(tmp_path).name == "checkpoint_000000200.npz"  # the last good one
    _run(CASE, "--out", tmp_path, "--resume")
    assert not list(folder.glob("*.tmp"))
    _same_state(sqdem.load_state(tmp_path), sqdem.load_state(uninterrupted))


def test_resume_survives_a_damaged_latest_checkpoint(uninterrupted, tmp_path):
    """The newest checkpoint damaged (bytes overwritten mid-file): --resume warns naming it,
    takes the one before, and ends bit-identical to the uninterrupted run."""
    _run(CASE, "--out", tmp_path, "--steps", 250)
    newest = tmp_path / "checkpoints" / "checkpoint_000000250.npz"
    data = bytearray(newest.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
    newest.write_bytes(bytes(data))
    proc = _run(CASE, "--out", tmp_path, "--resume")
    assert "checkpoint_000000250.npz" in proc.stderr and "resuming from an earlier checkpoint" in proc.stderr
    assert "Traceback" not in proc.stderr
    _same_state(sqdem.load_state(tmp_path), sqdem.load_state(uninterrupted))


def test_a_checkpoint_whose_arrays_do_not_match_its_checksum_is_refused(tmp_path):
    """A file that unzips cleanly but whose arrays were changed (one position moved) is
    refused with a message naming it, not read."""
    from sqdem.io.checkpoint import write_checkpoint

    sim = sqdem.Simulation.from_case(CASE)
    sim.run(10)
    path = write_checkpoint(tmp_path / "c.npz", sim)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["sim/store.field.x"] = arrays["sim/store.field.x"].copy()
    arrays["sim/store.field.x"][0, 0] += 1e-3
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(ValueError, match=r"edited.npz is damaged: its arrays do not match its checksum"):
        sqdem.load_state(tmp_path / "edited.npz")


def test_resume_needs_a_checkpoint_and_the_same_case(tmp_path):
    proc = _run(CASE, "--out", tmp_path, "--resume", check=False)
    assert proc.returncode == 2 and "no readable checkpoint" in proc.stderr
    _run(CASE, "--out", tmp_path, "--steps", 100)
    other = tmp_path / "other.toml"
    other.write_text(CASE.read_text().replace("dt = 1e-5", "dt = 2e-5"))
    proc = _run(other, "--out", tmp_path, "--resume", check=False)
    assert proc.returncode == 2 and "different case" in proc.stderr and "dt" in proc.stderr


def test_load_state_equals_sim_state(tmp_path):
    """In the library: from_case, run, write a checkpoint, load_state gives sim.state()."""
    from sqdem.io.checkpoint import write_checkpoint

    sim = sqdem.Simulation.from_case(CASE)
    sim.run(120)
    path = write_checkpoint(tmp_path / "c.npz", sim)
    _same_state(sqdem.load_state(path), sim.state())
    torn = tmp_path / "torn.npz"
    torn.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="cannot be read"):
        sqdem.load_state(torn)


def test_pours_are_independent_of_how_the_run_is_chunked():
    """A pour inserts at its event steps whatever the chunks of sim.run are: 7 x 50 steps
    and 350 steps end bit-identical, with 20 particles per event (rate 2e4/s x 1 ms)."""
    a, b = sqdem.Simulation.from_case(CASE), sqdem.Simulation.from_case(CASE)
    for _ in range(7):
        a.run(50)
    b.run(350)
    _same_state(a.state(), b.state())
    assert a.n_particles == 30 + 20 * 4  # events at steps 0, 100, 200, 300
    assert a.pours[0].pour.inserted == 80


def test_results_do_not_depend_on_the_thread_count():
    """Above the parallel threshold, 1 and 2 Numba threads give bit-identical runs (forces
    are gathered per particle in a fixed order, detection counts per fixed chunk)."""
    import numba

    from sqdem.bench import build_bed

    states = []
    for threads in (1, 2):
        numba.set_num_threads(threads)
        try:
            sim = build_bed("e4", 7, 6)  # 294 particles, above the 256-row threshold
            sim.run(300)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        assert sim.stats["contacts"] > 100
        states.append(sim.state())
    _same_state(*states)


@pytest.mark.parametrize("shape, model", [
    ("e4", "point"),
    # (the threaded patch kernels' compile: 106 s of the default suite on 2026-12-25's slower machine)
    pytest.param("e8", "patch", marks=pytest.mark.long),
])  # fmt: skip
def test_the_threaded_and_serial_kernels_agree(monkeypatch, shape, model):
    """Every kernel compiled twice (serial, threaded) gives the same run: all threaded
    (threshold 0) and all serial end bit-identical, with either contact model (the patch's
    wall loop does the most per contact). (The thread-count test above runs the threaded
    variants both times: a write the threaded variant drops would pass it.)"""
    from sqdem import _jit
    from sqdem.bench import build_bed

    states = []
    for threshold in (0, 10**12):
        monkeypatch.setattr(_jit, "PARALLEL_THRESHOLD", threshold)
        sim = build_bed(shape, 4, 3)  # 48 particles falling onto the floor and each other
        sim.contact_model = model
        sim.run(2500)
        assert sim.stats["contacts"] > 1000
        states.append(sim.state())
    _same_state(*states)


def test_sorting_particles_by_cell_changes_only_round_off():
    """Above SORT_MIN_PARTICLES the store is reordered by cell at each re-neighbouring;
    states (by id) agree with an unsorted run to round-off, contacts are the same."""
    from sqdem.bench import build_bed

    runs = []
    for sort in (True, False):
        sim = build_bed("sphere", 15, 10)  # 2250 particles
        if not sort:
            sim.SORT_MIN_PARTICLES = 10**9
        sim.run(150)
        runs.append(sim)
    a, b = runs
    assert not np.array_equal(a.store.array("id"), np.sort(a.store.array("id")))  # it did reorder
    assert a.stats["contacts"] == b.stats["contacts"] and a.stats["neighbor_builds"] > 1
    sa, sb = a.state(), b.state()
    np.testing.assert_array_equal(sa.ids, sb.ids)
    np.testing.assert_allclose(sa.positions, sb.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sa.velocities, sb.velocities, rtol=0, atol=1e-9)


def test_progress_bar_and_plain_lines(tmp_path, capsys):
    """On a terminal (progress=True) a tqdm bar with the thermo lines written through it;
    otherwise plain thermo lines on stdout."""
    from sqdem.io.case import load_case
    from sqdem.io.runner import Runner

    Runner(load_case(CASE), tmp_path / "bar", stop_step=100, progress=True).run()
    out, err = capsys.readouterr()
    assert "100/100" in err and ("step/s" in err or "s/step" in err)
    Runner(load_case(CASE), tmp_path / "plain", stop_step=100, progress=False).run()
    out, err = capsys.readouterr()
    assert "100/100" not in err
    assert [line.split()[1] for line in out.splitlines()] == ["0", "50", "100"]
