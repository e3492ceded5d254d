"""Soak (issue 19, item 6): a small flowing case (40 spheres in a rotating drum,
tests/data/cases/soak.toml) run for 10^5 steps (`-m slow`, in CI) or 10^6 (`-m long`) with
a checkpoint every 10^4 steps: the process's resident memory is flat after its warm-up, its
open files do not grow, the checkpoint folder stays bounded; and a run stopped at the middle
and resumed ends bit-identical to the uninterrupted one."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import sqdem

CASE = Path(__file__).parent / "data" / "cases" / "soak.toml"
#: resident memory may wander this much (bytes) after the warm-up (the allocator's pools)
RSS_SLACK = 8 * 2**20


def _sample(pid: int, folder: Path) -> tuple[int, int, int] | None:
    """(resident bytes, open file descriptors, files in the checkpoint folder) of a process."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        rss = int(next(line for line in status.splitlines() if line.startswith("VmRSS:")).split()[1]) * 1024
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, StopIteration):
        return None
    files = len(list(folder.iterdir())) if folder.is_dir() else 0
    return rss, fds, files


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc")
@pytest.mark.parametrize("steps", [pytest.param(10**5, marks=pytest.mark.slow),
                                   pytest.param(10**6, marks=pytest.mark.long)])  # fmt: skip
def test_a_long_run_keeps_memory_files_and_checkpoints_bounded_and_resumes_bit_identically(tmp_path, steps):
    case = tmp_path / "soak.toml"
    case.write_text(CASE.read_text().replace("steps = 1000000", f"steps = {steps}"))
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    whole = tmp_path / "whole"
    proc = subprocess.Popen([sys.executable, "-m", "sqdem.cli", "run", str(case), "--out", str(whole), "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    samples, start = [], time.monotonic()
    while proc.poll() is None:
        got = _sample(proc.pid, whole / "checkpoints")
        if got is not None:
            samples.append((time.monotonic() - start, *got))
        time.sleep(0.2)
    assert proc.returncode == 0, proc.stderr.read()[-3000:]
    elapsed = samples[-1][0]
    steady = np.array([s[1:] for s in samples if s[0] > 0.4 * elapsed])  # after the compiles and the first steps
    assert len(steady) > 10
    rss, fds, files = steady[:, 0], steady[:, 1], steady[:, 2]
    print(f"soak of {steps} steps, {elapsed:.0f} s: resident {rss.min() / 2**20:.1f}-{rss.max() / 2**20:.1f} MiB after "
          f"{0.4 * elapsed:.0f} s, open files {fds.min()}-{fds.max()}, checkpoint files <= {files.max()}")  # fmt: skip
    assert rss.max() - rss.min() < RSS_SLACK, (rss.min(), rss.max())
    assert fds.max() - fds.min() <= 2, (fds.min(), fds.max())  # (a checkpoint's file while it is written)
    assert files.max() <= 3  # keep_checkpoints = 2, and the one being written
    assert sorted(p.name for p in (whole / "checkpoints").iterdir()) == [
        f"checkpoint_{steps - 10**4:09d}.npz", f"checkpoint_{steps:09d}.npz"]  # fmt: skip

    halves = tmp_path / "halves"
    for extra in (("--steps", str(steps // 2)), ("--resume",)):
        done = subprocess.run([sys.executable, "-m", "sqdem.cli", "run", str(case), "--out", str(halves), "--quiet",
                               *extra], env=env, capture_output=True, text=True, timeout=3600)  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
    a, b = sqdem.load_state(whole), sqdem.load_state(halves)
    assert a.step == b.step == steps
    for name in ("ids", "positions", "velocities", "orientations", "angular_velocities", "angular_momenta"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
