"""Demo: the tennis-racket (Dzhanibekov) flip of a rounded-box superquadric.

A 60 x 40 x 20 mm superquadric (e1 = 4, e2 = 3) spins at 2 rad/s about its
intermediate axis with a tiny perturbation; torque-free, it flips over periodically.
Prints the body-frame spin component and the conserved quantities, and, with
matplotlib installed, writes tumbling.png.

    python examples/tumbling.py [--steps N] [--out DIR]
"""

import argparse
import pathlib

import numpy as np

import sqdem
from sqdem.rotation import axis_angle_to_quat, rotation_matrix


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="time steps of 1 ms (default 20000 = 20 s)")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("."), help="folder for tumbling.png")
    args = parser.parse_args()

    shape = sqdem.Superquadric(semi_axes=(0.03, 0.02, 0.01), blockiness=(4.0, 3.0))
    plastic = sqdem.Material(density=1200.0, youngs_modulus=2e9, poisson_ratio=0.35, restitution=0.6, friction=0.3)
    sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=1e-3, gravity=(0, 0, 0))
    q0 = axis_angle_to_quat([1.0, 2.0, 3.0], 0.7)
    spin_body = np.array([0.05, 2.0, 0.05])  # rad/s, mostly about the intermediate (y) axis
    sim.add_particles(
        shape, plastic, [[0, 0, 0]], orientations=[q0], angular_velocities=[rotation_matrix(q0) @ spin_body]
    )

    print(f"shape: {shape}, inertia {shape.inertia(plastic.density)} kg m^2")
    e0 = sum(sim.kinetic_energy())
    l0 = sim.state()["angular_momenta"][0].copy()
    chunk = max(1, args.steps // 40)
    times, spin_y = [0.0], [spin_body[1]]
    print(f"{'t (s)':>7} {'omega_y body (rad/s)':>21}")
    while sim.step < args.steps:
        sim.run(min(chunk, args.steps - sim.step))
        st = sim.state()
        w_body = rotation_matrix(st["orientations"][0]).T @ st["angular_velocities"][0]
        times.append(sim.time)
        spin_y.append(w_body[1])
        print(f"{sim.time:7.2f} {w_body[1]:+21.4f}  {'#' * int(10 * (w_body[1] + 2.0))}")
    flips = int(np.sum(np.diff(np.sign(spin_y)) != 0))
    e1 = sum(sim.kinetic_energy())
    dl = np.linalg.norm(sim.state()["angular_momenta"][0] - l0) / np.linalg.norm(l0)
    print(f"{flips} flips in {sim.time:.1f} s; energy error {e1 / e0 - 1:+.2e}; angular momentum error {dl:.1e}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(times, spin_y)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("body spin about y (rad/s)")
    ax.set_title("Dzhanibekov flip of a superquadric (sqdem)")
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "tumbling.png", dpi=100)
    print(f"wrote {args.out / 'tumbling.png'}")


if __name__ == "__main__":
    main()
