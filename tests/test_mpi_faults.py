"""MPI faults (issue 19, item 7) under mpiexec on 2 ranks: a health failure stops every rank
with one message and exit status 3; a rank killed by SIGKILL ends the run (mpiexec takes the
others down: no hang) and the run resumes on another number of processes from the last
checkpoint, ending where an uninterrupted run does."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sqdem
from sqdem.health import EXIT_STATUS

from .test_mpi import CASE, _close, _mpiexec, _sqdem

pytestmark = pytest.mark.skipif(_mpiexec() is None, reason="no mpiexec (install the mpi extra)")

#: rank 1 kills itself (SIGKILL, as the kernel's OOM killer would) once past step 150
KILL_RANK_1 = """
import os, signal, sys
from sqdem import cli, mpi
from sqdem.simulation import Simulation
advance = Simulation._advance
def dying(self, steps):
    if mpi.launched_rank() == 1 and self.step >= 150:
        os.kill(os.getpid(), signal.SIGKILL)
    advance(self, steps)
Simulation._advance = dying
sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_health_failure_on_two_ranks_is_one_message_and_status_3(tmp_path):
    case = tmp_path / "blow.toml"
    case.write_text(CASE.read_text().replace("dt = 1e-5", "dt = 1e-3\nallow_large_dt = true", 1))
    proc = _sqdem(2, "run", case, "--out", tmp_path / "o", "--quiet")
    assert proc.returncode == EXIT_STATUS, proc.stderr[-3000:]
    stopped = [line for line in proc.stderr.splitlines() if line.startswith("sqdem: stopped:")]
    assert len(stopped) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert re.search(r"step \d+: \S+ check failed: .*particle\(s\) \d+ at ", stopped[0]), stopped[0]


def test_a_killed_rank_ends_the_run_and_it_resumes_on_one_process(tmp_path):
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    out = tmp_path / "killed"
    proc = subprocess.run([_mpiexec(), "-n", "2", sys.executable, "-c", KILL_RANK_1, "run", str(CASE), "--out",
                           str(out), "--quiet"], capture_output=True, text=True, timeout=120, env=env)  # fmt: skip
    assert proc.returncode != 0  # (mpich's hydra: "BAD TERMINATION ... KILLED BY SIGNAL: 9")
    from sqdem.io.checkpoint import latest_checkpoint

    assert latest_checkpoint(out).name == "checkpoint_000000100.npz"  # the last one written before the kill
    reference = tmp_path / "whole"
    assert _sqdem(0, "run", CASE, "--out", reference, "--quiet").returncode == 0
    resumed = _sqdem(0, "run", CASE, "--out", out, "--resume", "--quiet")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    _close(sqdem.load_state(out), sqdem.load_state(reference), 1e-9)
    assert np.array_equal(sqdem.load_state(out).ids, sqdem.load_state(reference).ids)
    assert Path(out / "thermo.csv").read_text().count("\n400,") <= 1
