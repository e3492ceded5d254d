"""Per-step cost of the step loop without contacts (gravity, rotation), for 1, 10^3 and
10^5 particles, on 1 and 2 threads.

Case: rounded boxes a, b, c = 1, 1.5, 2 mm, e1 = e2 = 4, random orientations, on a cubic
lattice of spacing 10 mm (no pairs within reach: the step loop runs its neighbour and
contact machinery on an empty list), periodic in x and y, velocities and angular
velocities random (|v| < 0.02 m/s so that no two meet during the run, |w| < 50 rad/s),
dt = 1e-5 s, gravity -9.81 z, default rotation integrator. Time = wall time of
sim.run(steps) after a warm-up run (JIT compilation excluded; reported separately).

    python benchmarks/bench_integrate.py
"""

import os
import platform
import subprocess
import sys
import time

import numba
import numpy as np

import sqdem
from sqdem.rotation import random_quaternions

MAT = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.5)
SHAPE = sqdem.Superquadric((1e-3, 1.5e-3, 2e-3), (4.0, 4.0))


def build(n, rng):
    side = max(int(np.ceil(n ** (1 / 3))), 3)
    spacing = 0.01
    grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)[:n]
    length = side * spacing
    sim = sqdem.Simulation(box=((0, 0, -1e3), (length, length, 1e3)), periodic=(True, True, False), dt=1e-5)
    sim.add_particles(SHAPE, MAT, (grid + 0.5) * spacing, random_quaternions(n, rng), rng.uniform(-0.01, 0.01, (n, 3)),
                      rng.uniform(-30, 30, (n, 3)))  # fmt: skip
    return sim


def measure(n, threads):
    numba.set_num_threads(threads)
    rng = np.random.default_rng(0)
    sim = build(n, rng)
    sim.run(10)  # warm-up
    steps = max(20, min(20000, int(2e6 // max(n, 1))))
    t0 = time.perf_counter()
    sim.run(steps)
    dt = (time.perf_counter() - t0) / steps
    return dt, dt / n


def main():
    if "--startup" in sys.argv:
        t0 = time.perf_counter()
        sim = build(10, np.random.default_rng(0))
        sim.run(1)
        print(f"{time.perf_counter() - t0:.3f}")
        return
    print(f"# {platform.machine()}, {os.cpu_count()} vCPU, Python {platform.python_version()}, "
          f"NumPy {np.__version__}, Numba {numba.__version__}")  # fmt: skip
    print("| particles | threads | µs per step | ns per particle-step | particle-steps/s |")
    print("| --- | --- | --- | --- | --- |")
    for n in (1, 1000, 100_000):
        for threads in (1, 2):
            if threads > numba.config.NUMBA_NUM_THREADS:
                continue
            step, per = measure(n, threads)
            print(f"| {n} | {threads} | {step * 1e6:.1f} | {per * 1e9:.1f} | {1 / per:.3g} |")
    # start-up: a fresh process, first step (JIT from the on-disk cache after the first run)
    for label in ("first process start (cache may be cold)", "second process start (cache warm)"):
        out = subprocess.run([sys.executable, __file__, "--startup"], capture_output=True, text=True, check=True)
        print(f"\n{label}: build + first step {float(out.stdout):.2f} s", end="")
    print()


if __name__ == "__main__":
    main()
