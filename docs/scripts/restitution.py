"""Requested versus achieved restitution (sphere pairs; Hertz and Hooke; calibrated and
LIGGGHTS damping) for impact speeds 0.01-10 m/s; writes docs/img/restitution.png and prints
the table.

    python docs/scripts/restitution.py
"""

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sqdem  # noqa: E402
from sqdem.contact.laws import hertz  # noqa: E402
from sqdem.materials import effective_modulus  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BALL = sqdem.Superquadric.sphere(1e-3)
SPEEDS = (0.01, 0.1, 1.0, 10.0)


def achieved(e, speed, damping, normal_model):
    mat = sqdem.Material(2500.0, 5e6, 0.3, e, 0.0)
    m = BALL.mass(mat.density)
    # a Hooke contact lasts as long at any speed as Hertz's at the characteristic 1 m/s
    _, t_c = hertz.reference(0.5e-3, effective_modulus(5e6, 0.3, 5e6, 0.3), m / 2,
                                    speed if normal_model == "hertz" else 1.0)  # fmt: skip
    sim = sqdem.Simulation(box=((-0.1,) * 3, (0.1,) * 3), dt=t_c / 1000, gravity=(0, 0, 0), damping=damping,
                           normal_model=normal_model)  # fmt: skip
    sim.add_particles(BALL, mat, [[-1.0000001e-3, 0, 0], [1.0000001e-3, 0, 0]],
                      velocities=[[speed / 2, 0, 0], [-speed / 2, 0, 0]])  # fmt: skip
    sim.run(int(1.5 * 1000))
    v = sim.state()["velocities"]
    return (v[1, 0] - v[0, 0]) / speed


def main():
    requested = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5), sharey=True)
    header = ["requested"]
    columns = []
    for ax, model in zip(axes, ("hertz", "hooke"), strict=True):
        for k, speed in enumerate(SPEEDS):
            got = [achieved(e, speed, "calibrated", model) for e in requested]
            ax.plot(requested, got, "o", ms=9 - 2 * k, label=f"calibrated, {speed:g} m/s")
            header.append(f"{model} {speed:g} m/s")
            columns.append(got)
        lig = [achieved(e, 1.0, "liggghts", model) for e in requested]
        ax.plot(requested, lig, "x", color="k", label="LIGGGHTS formula, 1 m/s")
        header.append(f"{model}, LIGGGHTS damping, 1 m/s")
        columns.append(lig)
        ax.plot([0, 1], [0, 1], "k:", lw=0.8)
        ax.set_xlabel("requested restitution")
        ax.set_title(f"{model.capitalize()}, no tension")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("achieved restitution")
    print("| " + " | ".join(header) + " |")
    print("| --- |" + " --- |" * len(columns))
    for i, e in enumerate(requested):
        print(f"| {e:g} | " + " | ".join(f"{col[i]:.4f}" for col in columns) + " |")
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "restitution.png"
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
