"""docs/img/shape_scan.png and its table: frictionless spheroids (semi-axes a, a, alpha a,
volume-equivalent radius 1 mm) of aspect ratio alpha from 0.5 to 2.5, from random
placements at a solid fraction of 0.2 (0.1 for alpha = 2 and 2.5) in a periodic box,
against alpha: the jamming solid fraction phi_J and the jammed contact number Z_c
(rattlers, fewer than 4 contacts, excluded), with the jamming literature's values beside
(docs/validation.md, "Packings and jamming").

The protocol is sqdem.prepare.jamming_point's, as for the spheres of tests/test_prepare.py:
grown at 20 /s with the velocities damped (x 0.8 every 20 steps) past jamming (a relaxed
p / E* > 1e-3), then shrunk and relaxed to force balance at four lower pressures down to
p / E* ~ 2.6e-5; phi_J and Z_c are the intercepts of (phi, p^(2/3)) and (Z, sqrt(phi -
phi_J)). Delta t is 10% of the Rayleigh time of the short semi-axis. Each aspect takes
9-19 minutes on one core beside another run (100 particles, ~1e6 steps), the spheres 3.

    python docs/scripts/shape_scan.py run [--aspects 0.5 1.5 ...] [--particles 100] >> results.jsonl
    python docs/scripts/shape_scan.py plot results.jsonl      # the table and docs/img/shape_scan.png

(docs/scripts/shape_scan_results.jsonl: the run of 2026-12-24/25 plotted in docs/img/shape_scan.png.)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sqdem  # noqa: E402
from sqdem import insert  # noqa: E402
from sqdem.materials import rayleigh_time  # noqa: E402
from sqdem.prepare import jamming_point  # noqa: E402

ASPECTS = (0.5, 0.67, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 2.5)
MATERIAL = sqdem.Material(1000.0, 1e7, 0.3, 0.2, 0.0)
#: the random placement's solid fraction (0.1 from alpha = 2, whose random insertion stops short of 0.2)
START_SOLID_FRACTION = 0.2
#: Donev et al., Science 303, 990 (2004), Fig. 2 (spheroids, read from the figure): the
#: jammed solid fraction rises with a cusp from the spheres' 0.64 to about 0.71 near alpha
#: = 1.5 and its inverse, then falls; Z rises from 6 to near (below) the isostatic 10
LITERATURE = {"phi_max": 0.71, "alpha_max": (1 / 1.5, 1.5), "z_isostatic": 10.0}


def jam(alpha: float, n: int, seed: int) -> dict:
    a = 1e-3 / alpha ** (1.0 / 3.0)  # a^2 (alpha a) = (1 mm)^3
    shape = sqdem.Superquadric((a, a, alpha * a))
    start_phi = START_SOLID_FRACTION if alpha < 2.0 else 0.1  # (random insertion of 100 rods stops short of 0.2)
    side = (n * shape.volume / start_phi) ** (1.0 / 3.0)
    # dt: 10% of the Rayleigh time of the smallest semi-axis (the health checks stop a run at 27%)
    dt = 0.1 * rayleigh_time(min(shape.semi_axes), MATERIAL.density, MATERIAL.youngs_modulus, MATERIAL.poisson_ratio)
    sim = sqdem.Simulation(box=((0, 0, 0), (side,) * 3), periodic=(True, True, True), dt=dt, gravity=(0, 0, 0))
    placed = insert.pack(insert.Box((0, 0, 0), (side,) * 3), [shape], n, np.random.default_rng(seed))
    sim.add_particles(shape, MATERIAL, placed.positions, placed.orientations)
    start = time.perf_counter()
    found = jamming_point(sim, keep=0.8)
    return {"alpha": alpha, "particles": n, "start_solid_fraction": start_phi,
            "solid_fraction": found["solid_fraction"], "error": found["error"],
            "z": found["coordination"], "states": found["states"], "steps": found["steps"],
            "seconds": time.perf_counter() - start}  # fmt: skip

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="jam each aspect; one JSON line per aspect on stdout")
    run.add_argument("--aspects", type=float, nargs="+", default=list(ASPECTS))
    run.add_argument("--particles", type=int, default=100)
    run.add_argument("--seed", type=int, default=1)
    plot = sub.add_parser("plot", help="the table and the figure of run's JSON lines")
    plot.add_argument("results", nargs="+")
    plot.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "img" / "shape_scan.png"))
    args = parser.parse_args()
    if args.command == "run":
        for alpha in args.aspects:
            print(json.dumps(jam(alpha, args.particles, args.seed)), flush=True)
        return
    rows = sorted((json.loads(line) for path in args.results for line in Path(path).read_text().splitlines()
                   if line.strip()), key=lambda r: r["alpha"])  # fmt: skip
    print("| alpha | phi_J | its error | Z_c (rattlers excluded) | lowest state (phi, p / E*, Z) | steps | time (s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        phi, p, z = min(r["states"], key=lambda st: st[1])
        print(f"| {r['alpha']:g} | {r['solid_fraction']:.4f} | {r['error']:.1e} | {r['z']:.2f} | "
              f"({phi:.4f}, {p:.1e}, {z:.2f}) | {r['steps']} | {r['seconds']:.0f} |")  # fmt: skip
    best = max(rows, key=lambda r: r["solid_fraction"])
    print(f"maximum: phi_J = {best['solid_fraction']:.4f} at alpha = {best['alpha']:g}")
    alpha = np.array([r["alpha"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    ax1.semilogx(alpha, [r["solid_fraction"] for r in rows], "C0o-", label=f"sqdem, {rows[0]['particles']} spheroids")
    ax1.axhline(0.64, color="0.6", ls=":", lw=1, label="spheres' random close packing, 0.64")
    for a in LITERATURE["alpha_max"]:
        ax1.plot(a, LITERATURE["phi_max"], "kx", label="Donev et al. 2004: maximum (about)" if a < 1 else None)
    ax1.set_xlabel("aspect ratio alpha (c / a)")
    ax1.set_ylabel("jamming solid fraction phi_J")
    ax1.set_ylim(0.59, 0.72)  # (room for the legend under the curve)
    ax1.legend(fontsize=7, loc="lower left")
    ax2.semilogx(alpha, [r["z"] for r in rows], "C1o-", label="sqdem")
    ax2.axhline(6, color="0.6", ls=":", lw=1, label="isostatic: spheres 6")
    ax2.axhline(LITERATURE["z_isostatic"], color="0.3", ls="--", lw=1, label="spheroids 10")
    ax2.set_xlabel("aspect ratio alpha (c / a)")
    ax2.set_ylabel("Z_c (rattlers excluded)")
    ax2.legend(fontsize=7, loc="lower left")
    ticks = sorted({0.5, 0.67, 1.0, 1.5, 2.5} | {float(a) for a in alpha[[0, -1]]})
    for ax in (ax1, ax2):
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{a:g}" for a in ticks])
        ax.minorticks_off()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
