"""Requested versus achieved restitution (sphere pairs, Hertz, calibrated and LIGGGHTS
damping) for impact speeds 0.01-10 m/s; writes docs/img/restitution.png and prints the table.

    python docs/scripts/restitution.py
"""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sqdem  # noqa: E402
from sqdem.contact import models  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BALL = sqdem.Superquadric.sphere(1e-3)


def achieved(e, speed, damping):
    mat = sqdem.Material(2500.0, 5e6, 0.3, e, 0.0)
    m = BALL.mass(mat.density)
    _, t_c = models.hertz_reference(0.5e-3, models.effective_modulus(5e6, 0.3, 5e6, 0.3), m / 2, speed)
    sim = sqdem.Simulation(box=((-0.1,) * 3, (0.1,) * 3), dt=t_c / 1000, gravity=(0, 0, 0), damping=damping)
    sim.add_particles(BALL, mat, [[-1.0000001e-3, 0, 0], [1.0000001e-3, 0, 0]],
                      velocities=[[speed / 2, 0, 0], [-speed / 2, 0, 0]])  # fmt: skip
    sim.run(int(1.5 * 1000))
    v = sim.state()["velocities"]
    return (v[1, 0] - v[0, 0]) / speed


def main():
    requested = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    speeds = (0.01, 0.1, 1.0, 10.0)
    print("| requested | " + " | ".join(f"{v:g} m/s" for v in speeds) + " | LIGGGHTS damping, 1 m/s |")
    print("| --- |" + " --- |" * (len(speeds) + 1))
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for k, speed in enumerate(speeds):
        got = [achieved(e, speed, "calibrated") for e in requested]
        ax.plot(requested, got, "o", ms=9 - 2 * k, label=f"calibrated, {speed:g} m/s")
        if k == 0:
            table = [[g] for g in got]
        else:
            for row, g in zip(table, got, strict=True):
                row.append(g)
    lig = [achieved(e, 1.0, "liggghts") for e in requested]
    ax.plot(requested, lig, "x", color="k", label="LIGGGHTS formula, 1 m/s")
    for e, row, g in zip(requested, table, lig, strict=True):
        print(f"| {e:g} | " + " | ".join(f"{x:.4f}" for x in row) + f" | {g:.4f} |")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set_xlabel("requested restitution")
    ax.set_ylabel("achieved restitution")
    ax.set_title("Hertz, no tension: requested vs achieved")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "restitution.png"
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
