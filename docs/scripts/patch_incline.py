"""docs/img/patch_incline.png: an e = 8 cube (a = 5 mm, E = 10 MPa, restitution 0.3,
mu = 0.5) set face-down on a 21.8 deg incline, its |omega|(t) with the point and the patch
contact models (docs/validation.md, "Flat faces: the patch model").

    python docs/scripts/patch_incline.py [--duration 0.5]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sqdem  # noqa: E402


def run(model: str, degrees: float, duration: float, dt: float = 5e-6, samples: int = 400):
    theta, g, a = math.radians(degrees), 9.81, 5e-3
    material = sqdem.Material(2500.0, 1e7, 0.3, 0.3, 0.5)
    cube = sqdem.Superquadric((a, a, a), (8.0, 8.0))
    sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=dt, gravity=(g * math.sin(theta), 0, -g * math.cos(theta)),
                           contact_model=model)  # fmt: skip
    sim.add_particles(cube, material, [[0, 0, a - 1e-6]])
    sim.add_wall([0, 0, 0], [0, 0, 1], material)
    every = max(1, int(round(duration / dt / samples)))
    rows = []
    for _ in range(samples):
        sim.run(every)
        st = sim.state()
        rows.append((sim.time, np.linalg.norm(st["angular_velocities"][0]), st["positions"][0, 0]))
    return np.array(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.5)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "img" / "patch_incline.png"))
    args = parser.parse_args()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for model, style in (("point", "C3-"), ("patch", "C0-")):
        rows = run(model, 21.8, args.duration)
        ax.semilogy(rows[:, 0], np.maximum(rows[:, 1], 1e-16), style, lw=1, label=f"{model} model")
        late = rows[rows[:, 0] > 0.8 * args.duration]
        print(f"{model}: max |omega| over the last 20%: {late[:, 1].max():.3e} rad/s; x drift there "
              f"{late[-1, 2] - late[0, 2]:.3e} m")  # fmt: skip
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|omega| (rad/s)")
    ax.set_title("e = 8 cube face-down on a 21.8 deg incline (mu = 0.5)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
