"""MPI decomposition (sqdem.mpi): the processor grid, and ghost, forward, reverse and
exchange communication run under mpiexec on 1, 2, 4 and (oversubscribed) 6 ranks."""

import pathlib
import shutil
import subprocess
import sys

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


@pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")
@pytest.mark.parametrize("ranks", [1, 2, 4, 6])
@pytest.mark.parametrize("periodic", ["xyz", "xy", "none"])
def test_ghosts_forward_reverse_exchange_under_mpiexec(ranks, periodic):
    out = subprocess.run([_mpiexec(), "-n", str(ranks), sys.executable, str(CHECKS), periodic], capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    assert f"ALL OK {ranks} ranks" in out.stdout, out.stdout
