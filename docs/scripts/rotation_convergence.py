"""Error versus time step of the rotation integrators on the torque-free flip about the
intermediate axis (Dzhanibekov), against a tightly solved Euler-equation reference, and
energy drift over 1e5 steps. Writes docs/img/rotation_convergence.png and prints the
tables for docs/validation.md.

    python docs/scripts/rotation_convergence.py
"""

import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import sqdem  # noqa: E402
from sqdem.rotation import axis_angle_to_quat, rotation_matrix  # noqa: E402
from tests.reference import free_rigid_body_reference, rotation_angle_between  # noqa: E402

SHAPE = sqdem.Superquadric((0.03, 0.02, 0.01), (4.0, 3.0))
MAT = sqdem.Material(1000.0, 1e7, 0.3, 0.5, 0.5)
Q0 = axis_angle_to_quat([1.0, 2.0, 3.0], 0.7)
WB0 = np.array([0.01, 2.0, 0.01])
T_END = 20.0
SCHEMES = ("no_squish", "richardson", "seed")
DTS = (4e-3, 2e-3, 1e-3, 5e-4)


def simulation(scheme, dt, wb0=WB0):
    sim = sqdem.Simulation(box=((-1,) * 3, (1,) * 3), dt=dt, gravity=(0, 0, 0), rotation_integrator=scheme)
    sim.add_particles(SHAPE, MAT, [[0, 0, 0]], orientations=[Q0], angular_velocities=[rotation_matrix(Q0) @ wb0])
    return sim


def flip_error(scheme, dt, q_ref):
    sim = simulation(scheme, dt)
    err = 0.0
    for k in range(1, len(q_ref)):
        sim.run(round(1.0 / dt))
        err = max(err, rotation_angle_between(sim.state()["orientations"], q_ref[k : k + 1])[0])
    return err


def main():
    times = np.arange(0.0, T_END + 0.5)
    q_ref, _ = free_rigid_body_reference(SHAPE.inertia(MAT.density), Q0, WB0, times)
    errors = {s: [flip_error(s, dt, q_ref) for dt in DTS] for s in SCHEMES}
    print("| scheme | " + " | ".join(f"dt = {dt:g} s" for dt in DTS) + " | order |")
    print("| --- |" + " --- |" * (len(DTS) + 1))
    for s in SCHEMES:
        e = np.array(errors[s])
        order = np.polyfit(np.log(DTS), np.log(e), 1)[0]
        print(f"| {s} | " + " | ".join(f"{x:.2e}" for x in e) + f" | {order:.2f} |")

    print("\nenergy drift, 1e5 steps, dt = 1e-3 s, omega_b0 = (0.3, 2, 0.5) rad/s; cost per step")
    print("| scheme | max abs(E/E0 - 1) | µs per step (1 particle, whole step) |")
    print("| --- | --- | --- |")
    drift = {}
    for s in SCHEMES:
        sim = simulation(s, 1e-3, np.array([0.3, 2.0, 0.5]))
        e0 = sim.kinetic_energy()[1]
        series = []
        t0 = time.perf_counter()
        for _ in range(100):
            sim.run(1000)
            series.append(sim.kinetic_energy()[1] / e0 - 1)
        cost = (time.perf_counter() - t0) / 1e5 * 1e6
        drift[s] = np.array(series)
        print(f"| {s} | {np.abs(series).max():.2e} | {cost:.1f} |")

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for s, marker in zip(SCHEMES, "osd", strict=True):
        ax1.loglog(DTS, errors[s], marker + "-", label=s)
    ref = np.array(DTS)
    ax1.loglog(ref, errors["no_squish"][0] * (ref / ref[0]) ** 2, "k:", label="slope 2")
    ax1.set_xlabel("time step (s)")
    ax1.set_ylabel("max orientation error over 20 s (rad)")
    ax1.set_title("Torque-free flip about the intermediate axis")
    ax1.legend()
    ax1.grid(True, which="both", alpha=0.3)
    t = np.arange(1, 101)
    for s in SCHEMES:
        ax2.semilogy(t, np.abs(drift[s]) + 1e-18, label=s)
    ax2.set_xlabel("time (s) — 1000 steps per point, dt = 1e-3 s")
    ax2.set_ylabel("|E/E0 - 1|")
    ax2.set_title("Rotational energy error, 1e5 steps")
    ax2.legend()
    ax2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    out = ROOT / "docs" / "img" / "rotation_convergence.png"
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
