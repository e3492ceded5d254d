"""Example: 200 rounded cubes (1 mm, e = 4) poured onto a floor in a box periodic in x, y.

Hertz normal force (restitution 0.5) with Mindlin friction (0.5): the bed settles.
Prints energy, contacts and detection statistics every 1000 steps.

    python examples/settling_api.py [--steps N] [--out DIR]
    mpiexec -n 2 python examples/settling_api.py      (the same script on 2 processes)
"""

import argparse
import pathlib

import numpy as np

import sqdem
from sqdem.rotation import random_quaternions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000, help="time steps of 10 us (default 10000)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("."), help="unused for now")
    args = parser.parse_args()

    rng = np.random.default_rng(1)
    glass = sqdem.Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3, restitution=0.5, friction=0.5)
    cube = sqdem.Superquadric(semi_axes=(1e-3, 1e-3, 1e-3), blockiness=(4.0, 4.0))
    side = 0.0135
    sim = sqdem.Simulation(box=((0, 0, -0.01), (side, side, 0.05)), periodic=(True, True, False), dt=1e-5)
    lattice = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(8), indexing="ij"), -1).reshape(-1, 3)
    positions = (lattice + 0.5) * 2.7e-3 + [0, 0, 1e-3]
    sim.add_particles(cube, glass, positions, random_quaternions(len(positions), rng),
                      velocities=rng.uniform(-0.1, 0.1, (len(positions), 3)))  # fmt: skip
    sim.add_wall(point=(0, 0, 0), normal=(0, 0, 1), material=glass)
    if sim.comm.rank == 0:
        print(f"{'step':>6} {'E_kin trans (J)':>16} {'E_kin rot (J)':>14} {'contacts':>9} {'max overlap/a':>14} "
              f"{'bed top (m)':>11}")  # fmt: skip
    # kinetic_energy, totals, max_overlap_ratio and state are collective under MPI (every
    # rank calls them and gets the global value); rank 0 prints
    while sim.step < args.steps:
        sim.run(min(1000, args.steps - sim.step))
        trans, rot = sim.kinetic_energy()
        totals, overlap = sim.totals(), sim.max_overlap_ratio()
        top = sim.state()["positions"][:, 2].max()
        if sim.comm.rank == 0:
            print(f"{sim.step:6d} {trans:16.3e} {rot:14.3e} {totals['contacts']:9d} {overlap:14.4f} {top:11.5f}")
    totals = sim.totals()
    if sim.comm.rank == 0:
        print(f"{totals['fallbacks']} fallbacks, {totals['unconverged']} unconverged; {totals['lost']} particles lost")


if __name__ == "__main__":
    main()
