"""Normal force against overlap for a pair of superquadrics (1 mm, e = 4) meeting
face to face, edge to face and corner to face, and for volume-equivalent spheres,
measured through the step loop (elastic, frictionless, head-on at 0.5 m/s); writes
docs/img/force_overlap.png.

    python docs/scripts/force_overlap.py
"""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sqdem  # noqa: E402
from sqdem.rotation import axis_angle_to_quat, quat_multiply  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
MAT = sqdem.Material(2500.0, 5e6, 0.3, 1.0, 0.0)
CUBE = sqdem.Superquadric((1e-3, 1e-3, 1e-3), (4.0, 4.0))
BALL = sqdem.Superquadric.sphere((3 * CUBE.volume / (4 * np.pi)) ** (1 / 3))


def loading_curve(shape, q_moving):
    """(overlap, force) while the bodies approach (head-on along x at 0.5 m/s)."""
    sim = sqdem.Simulation(box=((-0.1,) * 3, (0.1,) * 3), dt=2e-7, gravity=(0, 0, 0))
    ra = shape.support([1.0, 0, 0])[1]  # reach of the first body along +x
    rb = shape.support(sqdem.rotation_matrix(q_moving).T @ [-1.0, 0, 0])[1]  # the second's along -x
    sim.add_particles(shape, MAT, [[-ra - 1e-7, 0, 0]], velocities=[[0.25, 0, 0]])
    sim.add_particles(shape, MAT, [[rb + 1e-7, 0, 0]], orientations=[q_moving], velocities=[[-0.25, 0, 0]])
    overlaps, forces, last = [], [], 0.0
    for _ in range(20000):
        sim.run(1)
        c = sim.contacts
        if len(c["overlap"]):
            if c["overlap"][0] < last:
                break  # unloading from here on
            last = c["overlap"][0]
            overlaps.append(last)
            forces.append(c["force"][0])
    return np.array(overlaps), np.array(forces)


def main():
    edge = axis_angle_to_quat([0, 0, 1.0], np.pi / 4)
    corner = quat_multiply(axis_angle_to_quat([0, 1.0, 0], np.arctan(1 / np.sqrt(2))), edge)
    identity = np.array([1.0, 0, 0, 0])
    cases = [("face to face", CUBE, identity), ("edge to face", CUBE, edge), ("corner to face", CUBE, corner),
             ("volume-equivalent spheres", BALL, identity)]  # fmt: skip
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for label, shape, q in cases:
        d, f = loading_curve(shape, q)
        ax.loglog(d * 1e6, f, label=label)
        print(f"{label}: max overlap {d.max() * 1e6:.2f} um, force {f.max():.4f} N")
    ref = np.geomspace(1e-1, 30, 10)
    ax.loglog(ref, 1e-3 * ref**1.5, "k:", label="slope 3/2")
    ax.set_xlabel("overlap (µm)")
    ax.set_ylabel("normal force (N)")
    ax.set_title("Hertz with the curvature radius: rounded cubes e = 4, 1 mm")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "force_overlap.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
