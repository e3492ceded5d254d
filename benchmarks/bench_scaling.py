"""Scaling of the bed benchmark with N: µs per particle-step and bytes per particle.

    python benchmarks/bench_scaling.py --shape sphere --tiles 1 3 10 --settled bed_sphere.npz

settles the 32 x 32 x 10 bed once (or loads it from --settled), then times 1 x 1, 3 x 3
and 10 x 10 copies of it side by side (N = 10240, 92160, 1024000; ``sqdem bench bed
--tile``), one fresh process per size so that each has its own peak RSS, and writes
benchmarks/scaling_SHAPE.json and docs/img/scaling_SHAPE.png. Tiling the settled bed
gives dense static beds of 10^5 and 10^6 particles without settling each for hours.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
CLI = "import sys; from sqdem.cli import main; sys.exit(main())"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="sphere")
    parser.add_argument("--tiles", type=int, nargs="+", default=[1, 3, 10])
    parser.add_argument("--side", type=int, default=32)
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--settled", help="checkpoint of the settled bed (written on the first run)")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    rows = []
    for tile in args.tiles:
        cmd = [sys.executable, "-c", CLI, "bench", "bed", "--shape", args.shape, "--side", str(args.side), "--layers",
               str(args.layers), "--tile", str(tile), "--steps", str(args.steps), "--warmup", "100",
               "--threads", str(args.threads), "--json", "--no-second-process"]  # fmt: skip
        if args.settled:
            cmd += ["--settled", args.settled]
        rep = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
        rows.append(rep)
        rss = rep["peak_rss_bytes"] / 2**20
        print(f"N = {rep['n_particles']}: {rep['us_per_particle_step']:.3f} us per particle-step, "
              f"{rep['memory_bytes_per_particle']:.0f} B per particle, peak RSS {rss:.0f} MiB", flush=True)  # fmt: skip
    out = ROOT / "benchmarks" / f"scaling_{args.shape}.json"
    out.write_text(json.dumps(rows, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["n_particles"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    ax[0].plot(n, [r["us_per_particle_step"] for r in rows], "o-")
    ax[0].set(xscale="log", xlabel="particles", ylabel="µs per particle-step", ylim=(0, None),
              title=f"settled bed, {args.shape}, {args.threads} thread(s)")  # fmt: skip
    ax[1].plot(n, [r["memory_bytes_per_particle"] for r in rows], "o-", label="arrays")
    ax[1].plot(n, [r["peak_rss_bytes"] / r["n_particles"] for r in rows], "s--", label="peak RSS / N")
    ax[1].axhline(1024, color="gray", lw=0.8, ls=":", label="1 KiB")
    ax[1].set(xscale="log", yscale="log", xlabel="particles", ylabel="bytes per particle")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "img" / f"scaling_{args.shape}.png", dpi=120)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
