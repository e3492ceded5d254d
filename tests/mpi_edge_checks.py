"""Edge cases of MPI runs under ``mpiexec -n 2`` (driven by test_mpi.py; argv[1] names one).

* ``face``: particles exactly on, and one ulp inside, the faces of a periodic box whose
  lower corner is not 0 (where x + L and x - L round onto the other face): they must
  settle on one rank each (debug_checks), not bounce between the end ranks forever;
* ``fail``: a force hook that raises on rank 1 only: every rank must stop (MPI_Abort),
  not wait forever for rank 1 in the next collective.

Rank 0 prints "ALL OK <case>" on success.
"""

import sys

import numpy as np
from mpi4py import MPI

from sqdem import Material, Simulation, Superquadric

case = sys.argv[1]
grain = Material(2500.0, 5e7, 0.3, 0.6, 0.5)
ball = Superquadric((0.005, 0.005, 0.005), (2.0, 2.0))
if case == "face":
    lo, hi = -0.1, 0.2
    xs = [hi, np.nextafter(hi, -1.0), lo, np.nextafter(lo, 1.0), -0.10000000000000003]
    sim = Simulation(((lo, 0.0, 0.0), (hi, 0.1, 0.1)), periodic=(True, False, False), gravity=(0, 0, 0),
                     processor_grid=(2, 1, 1), debug_checks=True)  # fmt: skip
    sim.add_particles(ball, grain, [[x, 0.02 + 0.015 * k, 0.05] for k, x in enumerate(xs)],
                      velocities=[[(-1) ** k * 0.5, 0, 0] for k in range(len(xs))])  # fmt: skip
    sim.run(50)
    st = sim.state()
    assert len(st.ids) == len(xs) and np.all((st.positions[:, 0] >= lo) & (st.positions[:, 0] < hi))
    if MPI.COMM_WORLD.rank == 0:
        print("ALL OK face", flush=True)
elif case == "fail":
    sim = Simulation(((0.0, 0.0, 0.0), (0.2, 0.1, 0.1)), processor_grid=(2, 1, 1))
    sim.add_particles(ball, grain, [[0.05, 0.05, 0.05], [0.15, 0.05, 0.05]])

    def hook(time, ids, x, v, q, omega):
        if MPI.COMM_WORLD.rank == 1 and time > 1e-4:
            raise RuntimeError("a hook failed on rank 1")
        return np.zeros_like(x)

    sim.add_force(hook)
    sim.run(100)
    print("NOT REACHED", flush=True)
