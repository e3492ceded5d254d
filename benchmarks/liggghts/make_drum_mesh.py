"""Writes the drum of the "drum" benchmark as an ASCII STL (m): a cylinder shell of radius
R about the y axis through the origin, from y = -L/2 to +L/2, closed by two end plates
(discs, fan-triangulated from their centres), all one mesh so that they turn together.

    python make_drum_mesh.py [--radius 0.04] [--length 0.02] [--around 360] [--along 1] [-o drum.stl]

--around facets around (the polygon's vertices lie on the circle: with 360 the flats sit at
most R (1 - cos(0.5 deg)) = 1.5 um inside it, under the overlaps of the bed, a few um);
--along rows of facets along the axis.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def drum_triangles(radius: float, length: float, around: int, along: int) -> np.ndarray:
    """(m, 3, 3) triangles; the shell's and plates' normals point into the drum."""
    phi = np.linspace(0.0, 2.0 * np.pi, around + 1)[:-1]
    ring = np.column_stack([radius * np.cos(phi), np.zeros(around), radius * np.sin(phi)])
    ys = np.linspace(-0.5 * length, 0.5 * length, along + 1)
    tris = []
    for k in range(along):
        a = ring + [0.0, ys[k], 0.0]
        b = ring + [0.0, ys[k + 1], 0.0]
        for i in range(around):
            j = (i + 1) % around
            tris.append((a[i], b[i], a[j]))
            tris.append((a[j], b[i], b[j]))
    for y, sign in ((-0.5 * length, 1.0), (0.5 * length, -1.0)):
        c = np.array([0.0, y, 0.0])
        r = ring + [0.0, y, 0.0]
        for i in range(around):
            j = (i + 1) % around
            tris.append((c, r[i], r[j]) if sign > 0 else (c, r[j], r[i]))
    t = np.array(tris, dtype=float)
    # orient every facet's normal towards the inside (the axis for the shell, +-y for the plates)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    centre = t.mean(axis=1)
    inward = np.where(
        np.abs(centre[:, 1:2]) > 0.5 * length - 1e-12,
        np.column_stack([np.zeros(len(t)), -np.sign(centre[:, 1]), np.zeros(len(t))]),
        -centre * [1.0, 0.0, 1.0],
    )
    flip = np.einsum("ij,ij->i", n, inward) < 0.0
    t[flip] = t[flip][:, [0, 2, 1]]
    return t


def write_stl(path: str, tris: np.ndarray, name: str = "drum") -> None:
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    with open(path, "w") as f:
        f.write(f"solid {name}\n")
        for t, nn in zip(tris, n, strict=True):
            f.write(f"  facet normal {nn[0]:.9e} {nn[1]:.9e} {nn[2]:.9e}\n    outer loop\n")
            for v in t:
                f.write(f"      vertex {v[0]:.12e} {v[1]:.12e} {v[2]:.12e}\n")
            f.write("    endloop\n  endfacet\n")
        f.write(f"endsolid {name}\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radius", type=float, default=0.04)
    ap.add_argument("--length", type=float, default=0.02)
    ap.add_argument("--around", type=int, default=360)
    ap.add_argument("--along", type=int, default=1)
    ap.add_argument("-o", "--output", default="drum.stl")
    a = ap.parse_args()
    t = drum_triangles(a.radius, a.length, a.around, a.along)
    write_stl(a.output, t)
    print(f"{a.output}: {len(t)} facets (R = {a.radius} m, L = {a.length} m, {a.around} around)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
