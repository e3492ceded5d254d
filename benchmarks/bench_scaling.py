"""Scaling of the bed benchmark with N: µs per particle-step and bytes per particle.

    python benchmarks/bench_scaling.py --shape sphere --sides 32 100 316 --settle 3000 --steps 500

runs ``sqdem bench bed`` (one fresh process per size, so each has its own peak RSS) and
writes benchmarks/scaling_SHAPE.json and docs/img/scaling_SHAPE.png. The beds are not
settled for 12 000 steps at 10^5 and 10^6 particles (hours here); every size gets the same
shorter settling so that the sizes compare like with like.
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
    parser.add_argument("--sides", type=int, nargs="+", default=[32, 100, 316])
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--settle", type=int, default=3000)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    rows = []
    for side in args.sides:
        cmd = [sys.executable, "-c", CLI, "bench", "bed", "--shape", args.shape, "--side", str(side), "--layers",
               str(args.layers), "--settle", str(args.settle), "--steps", str(args.steps), "--warmup", "50",
               "--threads", str(args.threads), "--json", "--no-second-process"]  # fmt: skip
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
              title=f"bed, {args.shape}, {args.threads} thread(s)")  # fmt: skip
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
