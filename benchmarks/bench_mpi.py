"""Strong scaling of the bed benchmark with MPI processes: µs per particle-step on 1 and
P processes (one Numba thread each), and the communication volume per step.

    python benchmarks/bench_mpi.py --settled bed_sphere.npz [--tile 3] [--procs 1 2] [--repeat 2]

times ``tile x tile`` copies of the settled 32 x 32 x 10 sphere bed (N = 92 160 for
tile 3; ``sqdem bench bed --tile``) in one process and under ``mpiexec -n P``, each
configuration ``--repeat`` times alternately (the machine is shared: alternating keeps
drift out of the ratio), plus one process with P threads for comparison. Writes
benchmarks/mpi_SHAPE.json with every run's report (the MPI ones include the processor
grid, particles and ghosts per rank and the bytes sent per step per rank by kind).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
CLI = "import sys; from sqdem.cli import main; sys.exit(main())"


def _mpiexec() -> str:
    here = pathlib.Path(sys.executable).parent / "mpiexec"
    return str(here) if here.exists() else "mpiexec"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", default="sphere")
    parser.add_argument("--settled", required=True, help="checkpoint of the settled bed (written on the first run)")
    parser.add_argument("--tile", type=int, default=3)
    parser.add_argument("--procs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    bench = [sys.executable, "-c", CLI, "bench", "bed", "--shape", args.shape, "--tile", str(args.tile),
             "--steps", str(args.steps), "--warmup", "100", "--json", "--no-second-process", "--settled",
             args.settled]  # fmt: skip
    configs = [(p, 1) for p in args.procs] + [(1, p) for p in args.procs if p > 1]
    runs = []
    for k in range(args.repeat):
        for procs, threads in configs:
            env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
            cmd = ([_mpiexec(), "-n", str(procs)] if procs > 1 else []) + bench + ["--threads", str(threads)]
            out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True).stdout
            rep = json.loads(out.strip().splitlines()[-1])
            rep.update(processes=procs, threads=threads, repeat=k)
            runs.append(rep)
            sent = rep.get("bytes_sent_per_step_per_rank", {})
            print(f"{procs} process(es) x {threads} thread(s): {rep['us_per_particle_step']:.3f} us per particle-step"
                  f" (N = {rep['n_particles']}){'; bytes per step per rank ' + str(sent) if sent else ''}",
                  flush=True)  # fmt: skip
    out = ROOT / "benchmarks" / f"mpi_{args.shape}.json"
    out.write_text(json.dumps(runs, indent=1))
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
