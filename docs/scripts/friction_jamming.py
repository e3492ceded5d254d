"""The jammed solid fraction and contact number of monodisperse spheres against friction,
by stress-controlled compression from a dilute gas at each friction coefficient (the
protocol of Silbert, Soft Matter 6, 2918, 2010: compressing a frictional gas, rather than
quenching it frictionless-fast and switching friction on): docs/validation.md and
docs/analysis.md, "Packings and jamming".

500 spheres (R = 1 mm, E = 10 MPa, restitution 0.2), random at phi = 0.2 in a periodic box,
at rest; sqdem.prepare.compress to p / E* = 1e-5 (strain rate at most RATE, velocities x
0.9 every 20 steps), at rest there by its PressureRule. Reported per friction coefficient:
phi, Z with the frictional rattlers (fewer than 2 contacts) excluded, their count, the
steps and the time. At p / E* = 1e-5 phi lies above phi_J by a few thousandths (the
frictionless 500 spheres: 0.6401 at jamming).

    python docs/scripts/friction_jamming.py [--frictions 0 0.1 0.5 1] [--particles 500] >> friction.jsonl
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import sqdem
from sqdem import insert
from sqdem.analysis import FRICTIONAL_RATTLER_CONTACTS, Packing, coordination
from sqdem.prepare import compress

RATE = 1.0  # 1/s, the servo's largest strain rate (compress's default)
PRESSURE = 1e-5


def jam(friction: float, n: int, seed: int) -> dict:
    material = sqdem.Material(1000.0, 1e7, 0.3, 0.2, friction)
    ball = sqdem.Superquadric.sphere(1e-3)
    side = (n * ball.volume / 0.2) ** (1.0 / 3.0)
    sim = sqdem.Simulation(box=((0, 0, 0), (side,) * 3), periodic=(True, True, True), dt=1e-5, gravity=(0, 0, 0))
    placed = insert.pack(insert.Box((0, 0, 0), (side,) * 3), [ball], n, np.random.default_rng(seed))
    sim.add_particles(ball, material, placed.positions)
    start = time.perf_counter()
    out = compress(sim, PRESSURE, rate=RATE)
    z = coordination(Packing.of(sim), min_contacts=FRICTIONAL_RATTLER_CONTACTS)
    return {"friction": friction, "particles": n, "solid_fraction": out["solid_fraction"],
            "reduced_pressure": out["reduced_pressure"], "z": z["z"], "rattlers": z["rattlers"],
            "stopped": out["stopped"], "steps": out["steps"], "seconds": time.perf_counter() - start}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frictions", type=float, nargs="+", default=[0.0, 0.1, 0.5, 1.0])
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for mu in args.frictions:
        print(json.dumps(jam(mu, args.particles, args.seed)), flush=True)


if __name__ == "__main__":
    main()
