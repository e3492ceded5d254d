"""Writes the LIGGGHTS include files of the "drum" benchmark: <prefix>.vars (box, drum
radius, length, rotation period, the sphere/superquadric switches) and <prefix>.atoms (the
initial particles).

The initial state is sqdem's: sqdem.bench.drum_initial(shape) -> (positions (n, 3),
orientations (n, 4) w, x, y, z body -> world, velocities (n, 3)). Where this sqdem has no
drum_initial yet (or with --lattice), a stand-in is written instead and said so: the lowest
N = 2000 sites (by z, then x, then y) of a simple-cubic lattice through the origin
(spacing 2.7 mm, 3.1 mm for e8) with x^2 + z^2 < (R - r_b - 0.5 mm)^2 and
|y| < L/2 - r_b - 0.5 mm (r_b the shape's bounding radius), random orientations
(sqdem.rotation.random_quaternions, seed 1), at rest.

    python make_drum_init.py e4 [--prefix drum_e4] [--lattice]
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from lig_common import SHAPES, style_vars, write_atoms, write_vars  # noqa: E402

RADIUS = 0.040  # m
LENGTH = 0.020  # m, end plates at y = +-LENGTH / 2
OMEGA = math.sqrt(0.1 * 9.81 / RADIUS)  # rad/s about +y: Froude number omega^2 R / g = 0.1
N = 2000


def lattice_initial(shape: str, n: int = N):
    """The stand-in start (see the module's docstring)."""
    from sqdem.bench import SHAPES as SQ
    from sqdem.rotation import random_quaternions

    rb = float(SQ[shape].bounding_radius)
    s = 3.1e-3 if shape == "e8" else 2.7e-3
    rmax, ymax = RADIUS - rb - 5e-4, 0.5 * LENGTH - rb - 5e-4
    k = np.arange(-int(RADIUS / s) - 1, int(RADIUS / s) + 2)
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * s
    keep = (g[:, 0] ** 2 + g[:, 2] ** 2 < rmax**2) & (np.abs(g[:, 1]) < ymax)
    g = g[keep]
    g = g[np.lexsort((g[:, 1], g[:, 0], g[:, 2]))]  # by z, then x, then y
    if len(g) < n:
        raise ValueError(f"only {len(g)} lattice sites fit, {n} wanted")
    x = g[:n]
    q = random_quaternions(n, np.random.default_rng(1))
    return x, q, np.zeros((n, 3))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shape", choices=sorted(SHAPES))
    ap.add_argument("--prefix", default=None, help="output prefix (default drum_<shape>)")
    ap.add_argument("--lattice", action="store_true", help="write the stand-in lattice even if drum_initial exists")
    a = ap.parse_args()
    import sqdem.bench as bench

    if not a.lattice and hasattr(bench, "drum_initial"):
        x, q, v = (np.asarray(t, float) for t in bench.drum_initial(a.shape))
        source = f"sqdem.bench.drum_initial({a.shape!r})"
    else:
        x, q, v = lattice_initial(a.shape)
        source = "STAND-IN lattice of make_drum_init.py (sqdem.bench.drum_initial not used)"
        print(f"warning: {source}", file=sys.stderr)
    prefix = a.prefix or f"drum_{a.shape}"
    m = RADIUS + 5e-3
    values = {
        "xlo": -m,
        "xhi": m,
        "ylo": -0.5 * LENGTH - 5e-3,
        "yhi": 0.5 * LENGTH + 5e-3,
        "zlo": -m,
        "zhi": m,
        "radius": RADIUS,
        "length": LENGTH,
        "omega": OMEGA,
        "period": 2.0 * math.pi / OMEGA,
        "nparticles": len(x),
        **style_vars(a.shape),
    }
    note = f"{source}: {len(x)} particles; drum R = {RADIUS} m, L = {LENGTH} m, omega = {OMEGA:.6g} rad/s about +y"
    write_vars(prefix + ".vars", values, note)
    write_atoms(prefix + ".atoms", a.shape, x, q, v, None, note)
    print(f"{prefix}.vars, {prefix}.atoms: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
