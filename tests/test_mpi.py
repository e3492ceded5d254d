"""MPI decomposition (sqdem.mpi): the processor grid, and ghost, forward, reverse and
exchange communication run under mpiexec on 1, 2, 4 and (oversubscribed) 6 ranks."""

import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sqdem.mpi import Decomposition, processor_grid

CHECKS = pathlib.Path(__file__).parent / "mpi_checks.py"


def _mpiexec() -> str | None:
    here = pathlib.Path(sys.executable).parent / "mpiexec"  # the mpich wheel's, in this environment
    return str(here) if here.exists() else shutil.which("mpiexec")


@pytest.mark.parametrize(("lengths", "nprocs", "expected"), [
    ((1, 1, 1), 1, (1, 1, 1)),
    ((1, 1, 1), 8, (2, 2, 2)),
    ((10, 1, 1), 4, (4, 1, 1)),
    ((1, 1, 10), 2, (1, 1, 2)),
    ((1, 1, 1), 4, (2, 2, 1)),
    ((0.0974, 0.0974, 0.047), 2, (2, 1, 1)),  # the bed benchmark's box: cut across, not along z
])  # fmt: skip
def test_processor_grid(lengths, nprocs, expected):
    assert processor_grid(lengths, nprocs) == expected


def test_processor_grid_minimises_subdomain_surface():
    """Every factorisation of 12 over a 3 x 2 x 1 box: the chosen one has the least area."""
    lx, ly, lz = 3.0, 2.0, 1.0
    best = processor_grid((lx, ly, lz), 12)

    def area(g):
        return lx / g[0] * ly / g[1] + ly / g[1] * lz / g[2] + lx / g[0] * lz / g[2]

    others = [(a, b, 12 // (a * b)) for a in range(1, 13) for b in range(1, 13) if 12 % (a * b) == 0]
    assert best[0] * best[1] * best[2] == 12
    assert area(best) <= min(area(g) for g in others) + 1e-12


def test_processor_grid_bad_input():
    with pytest.raises(ValueError, match="nprocs = 0"):
        processor_grid((1, 1, 1), 0)
    with pytest.raises(ValueError, match="box lengths"):
        processor_grid((1, 0, 1), 2)


def test_decomposition_neighbours_and_owner():
    dec = Decomposition((0, 0, 0), (2, 1, 1), (True, False, False), (2, 1, 1), 0)
    assert dec.neighbor(0, -1) == (1, 2.0)  # across the periodic face: positions + L
    assert dec.neighbor(0, 1) == (1, 0.0)
    assert dec.neighbor(1, -1) == (-1, 0.0)  # a wall face
    assert list(dec.owner([[0.5, 0.5, 0.5], [1.5, 0.2, 0.9], [1.0, 0.0, 0.0]])) == [0, 1, 1]
    assert dec.cut_axes == (0,)
    # one slab along a periodic axis: the rank is its own neighbour both ways (a self-exchange)
    dec = Decomposition((0, 0, 0), (2, 1, 1), (False, True, False), (2, 1, 1), 1)
    assert dec.neighbor(1, -1) == (1, 1.0) and dec.neighbor(1, 1) == (1, -1.0)
    assert dec.neighbor(0, 1) == (-1, 0.0) and dec.neighbor(0, -1) == (0, 0.0)


def test_make_comm_in_one_process_is_the_whole_box_with_the_local_transport():
    from sqdem.comm import GhostComm, LocalTransport
    from sqdem.domain import Domain
    from sqdem.mpi import make_comm

    comm = make_comm(Domain((0, 0, 0), (1, 2, 3), (True, False, False)))
    assert isinstance(comm, GhostComm) and isinstance(comm.transport, LocalTransport)
    assert (comm.rank, comm.size, comm.parallel, comm.dec.grid) == (0, 1, False, (1, 1, 1))
    assert np.array_equal(comm.dec.sub_hi, [1, 2, 3]) and comm.dec.periodic == (True, False, False)
    with pytest.raises(ValueError, match="needs 2 MPI processes"):
        make_comm(Domain((0, 0, 0), (1, 1, 1)), grid=(2, 1, 1))


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
@pytest.mark.parametrize(("ranks", "periodic"), [
    (r, p) for r in (1, 2, 4) for p in ("xyz", "xy", "none")
] + [(6, "xyz")] + [pytest.param(6, p, marks=pytest.mark.long) for p in ("xy", "none")])  # fmt: skip
# (six ranks oversubscribe two cores, 6-7 s each: the fully periodic grid in the default suite, the others
# with -m long, to keep CI within its 20 minutes)
def test_ghosts_forward_reverse_exchange_under_mpiexec(ranks, periodic):
    out = subprocess.run([_mpiexec(), "-n", str(ranks), sys.executable, str(CHECKS), periodic], capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    assert f"ALL OK {ranks} ranks" in out.stdout, out.stdout


SIM_CHECKS = pathlib.Path(__file__).parent / "mpi_sim_checks.py"


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
@pytest.mark.parametrize(
    ("case", "ranks"),
    [(c, 2) for c in ("settle", "periodic", "slide", "lost", "mesh", "grow", "compress")]
    # the patch model's sliding stacks: 58 s of the default suite on 2026-12-25's slower machine
    + [pytest.param("blocks", 2, marks=pytest.mark.long)]
    # 4 and 8 ranks oversubscribe a 2-core machine (15-65 s each, 2-4 minutes in all): with the longest
    # validations, run by hand outside CI's 20 minutes
    + [pytest.param(c, 4, marks=pytest.mark.long) for c in ("settle", "periodic", "slide", "lost", "mesh")]
    + [pytest.param("periodic", 8, marks=pytest.mark.long)],
)  # 2 x 2 x 2: cuts along every axis
def test_parallel_runs_agree_with_serial(case, ranks):
    """Whole simulations on 2 and 4 ranks against the same script in one process (see
    mpi_sim_checks.py for the cases and the tolerances)."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([_mpiexec(), "-n", str(ranks), sys.executable, str(SIM_CHECKS), case], capture_output=True,
                         text=True, timeout=600, env=env)  # fmt: skip
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    assert f"ALL OK {case} {ranks} ranks" in out.stdout, out.stdout


CASE = pathlib.Path(__file__).parent / "data" / "cases" / "small.toml"


def _sqdem(ranks, *args):
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    launch = [_mpiexec(), "-n", str(ranks)] if ranks else []
    return subprocess.run([*launch, sys.executable, "-m", "sqdem.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=600, env=env)  # fmt: skip


def _close(a, b, tol):
    assert np.array_equal(a.ids, b.ids) and a.step == b.step
    for name in ("positions", "velocities", "orientations", "angular_velocities"):
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=tol, err_msg=name)


@pytest.mark.slow  # (a long validation: 10-20 s; CI runs it with the others)
@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
def test_mpiexec_sqdem_run_resume_and_restart_on_other_counts(tmp_path):
    """`mpiexec -n 2 sqdem run`: the same particles as one process (pour, random packing,
    wall), one VTK piece per rank listed as the parts of each time, the per-rank counts
    in the thermo; stopped and resumed on 2 ranks, and its checkpoint continued on 1 and
    on 4 processes, it ends where the uninterrupted run does."""
    import xml.etree.ElementTree as ET

    import sqdem
    from sqdem.io.plot import read_thermo

    serial, par = tmp_path / "serial", tmp_path / "p2"
    assert _sqdem(0, "run", CASE, "--out", serial, "--quiet").returncode == 0
    proc = _sqdem(2, "run", CASE, "--out", par, "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("step 400 of 400") == 1  # rank 0 alone speaks
    reference = sqdem.load_state(serial)
    _close(sqdem.load_state(par), reference, 1e-9)
    parts = [(d.get("timestep"), d.get("part")) for d in ET.parse(par / "centres.pvd").getroot().iter("DataSet")]
    assert parts[-2:] == [("0.004", "0"), ("0.004", "1")]
    assert (par / "vtk" / "particles_00000400_p0001.vtp").exists()
    thermo = read_thermo(par / "thermo.csv")
    assert thermo["particles"][-1] == len(reference.ids)
    assert np.all(thermo["rank_particles_min"] <= thermo["particles"] / 2)
    assert np.all(thermo["rank_particles_max"] >= thermo["particles"] / 2)

    main = par / "checkpoints" / "checkpoint_000000400.npz"  # each rank wrote its own particles; rank 0 the rest
    with np.load(main) as data:
        assert int(data["sim/parts"]) == 2 and not any(k.startswith("sim/store.field.") for k in data.files)
    with np.load(main.with_name("checkpoint_000000400.part00001.npz")) as data:
        assert 0 < len(data["sim/store.field.id"]) < len(reference.ids)

    resumed = tmp_path / "resumed"
    assert _sqdem(2, "run", CASE, "--out", resumed, "--steps", 250, "--quiet").returncode == 0
    assert _sqdem(2, "run", CASE, "--out", resumed, "--resume", "--quiet").returncode == 0
    _close(sqdem.load_state(resumed), reference, 1e-9)
    for ranks in (0, 4):  # the 2-rank checkpoint at step 300 continued on 1 and on 4 processes
        other = tmp_path / f"other{ranks}"
        shutil.copytree(par, other)
        (other / "checkpoints" / "checkpoint_000000400.npz").unlink()  # as if the run died writing step 400:
        assert (other / "checkpoints" / "checkpoint_000000400.part00000.npz").exists()  # its parts are orphans
        proc = _sqdem(ranks, "run", CASE, "--out", other, "--resume", "--quiet")
        assert proc.returncode == 0, proc.stderr[-3000:]
        _close(sqdem.load_state(other), reference, 1e-9)
        # the orphans are gone; step 300 keeps its 2 parts, the new step 400 has one per rank
        assert len(list((other / "checkpoints").glob("*.part*.npz"))) == 2 + ranks


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
def test_mpiexec_bad_input_is_one_line_and_status_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulation]\ndt = -1\nsteps = 10\n")
    proc = _sqdem(2, "run", bad)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "simulation.dt = -1.0 is out of range" in proc.stderr


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
def test_api_example_runs_unchanged_under_mpiexec():
    """examples/settling_api.py (periodic in x and y, a floor) under mpiexec -n 2 prints
    what it prints in one process: the same energies, contacts and bed height."""
    script = pathlib.Path(__file__).parents[1] / "examples" / "settling_api.py"
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    one = subprocess.run([sys.executable, str(script), "--steps", "2000"], capture_output=True, text=True,
                         timeout=600, env=env)  # fmt: skip
    two = subprocess.run([_mpiexec(), "-n", "2", sys.executable, str(script), "--steps", "2000"], capture_output=True,
                         text=True, timeout=600, env=env)  # fmt: skip
    assert one.returncode == 0 and two.returncode == 0, two.stderr[-3000:]
    assert len(one.stdout.splitlines()) == 4 and two.stdout == one.stdout


EDGE_CHECKS = pathlib.Path(__file__).parent / "mpi_edge_checks.py"


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
def test_particles_on_periodic_faces_settle_on_one_rank():
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([_mpiexec(), "-n", "2", sys.executable, str(EDGE_CHECKS), "face"], capture_output=True,
                         text=True, timeout=120, env=env)  # fmt: skip
    assert out.returncode == 0 and "ALL OK face" in out.stdout, out.stderr[-3000:]


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
def test_an_error_on_one_rank_stops_every_rank():
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([_mpiexec(), "-n", "2", sys.executable, str(EDGE_CHECKS), "fail"], capture_output=True,
                         text=True, timeout=120, env=env)  # fmt: skip
    assert out.returncode != 0 and "NOT REACHED" not in out.stdout
    assert "a hook failed on rank 1" in out.stderr
