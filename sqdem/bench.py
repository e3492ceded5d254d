"""The "bed" benchmark of the performance issue, runnable by any DEM code.

Material E = 5e6 Pa, nu = 0.3, restitution 0.5, friction 0.5, density 2500 kg/m^3; Hertz
with tangential history on particles and walls; gravity 9.81 m/s^2 along -z; dt = 1e-5 s;
neighbour skin 0.3 mm. An open-top box of plane walls: floor z = 0 and side walls at
x, y = +-hw. Particles start on a simple-cubic lattice (spacing 2.7 mm, 3.1 mm for e = 8),
side x side x layers sites, random orientations, random velocities |vx|, |vy| <= 0.1 m/s,
vz in [-0.2, 0] m/s; settle (12 000 steps) to a dense static bed; then time 2000 steps
after 100 warm-up steps and report microseconds per particle-step.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

from .materials import Material
from .rotation import random_quaternions
from .shape import Superquadric
from .simulation import TIMING_PHASES, Simulation

SHAPES = {
    "sphere": Superquadric.sphere(1e-3),  # e = 2 through the same code; the sphere path is taken for both
    "e2": Superquadric((1e-3, 1e-3, 1e-3), (2.0, 2.0)),
    "e4": Superquadric((1e-3, 1e-3, 1e-3), (4.0, 4.0)),
    "e8": Superquadric((1e-3, 1e-3, 1e-3), (8.0, 8.0)),
    "ellipsoid": Superquadric((1.2e-3, 1e-3, 0.8e-3)),
}
MATERIAL = Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.3, restitution=0.5, friction=0.5)


def half_width(shape: str, side: int) -> float:
    """Side-wall half-width (m): half the lattice plus 0.5 mm (the issue's 0.0437 m for
    side 32, 0.0194 m for 14, 0.0222 m for 14 at e = 8)."""
    return 0.5 * side * (3.1e-3 if shape == "e8" else 2.7e-3) + 5e-4


def build_bed(shape: str = "e4", side: int = 32, layers: int = 10, seed: int = 1) -> Simulation:
    """The bed benchmark's simulation, not yet settled."""
    if shape not in SHAPES:
        raise ValueError(f"shape = {shape!r} is not one of {sorted(SHAPES)}")
    if side < 1 or layers < 1:
        raise ValueError(f"side = {side}, layers = {layers}: both must be >= 1")
    spacing = 3.1e-3 if shape == "e8" else 2.7e-3
    hw = half_width(shape, side)
    height = layers * spacing + 0.01
    sim = Simulation(box=((-hw - 0.005, -hw - 0.005, -0.005), (hw + 0.005, hw + 0.005, height + 0.02)), dt=1e-5,
                     gravity=(0.0, 0.0, -9.81), neighbor_skin=3e-4)  # fmt: skip
    for point, normal in (((0, 0, 0), (0, 0, 1)), ((-hw, 0, 0), (1, 0, 0)), ((hw, 0, 0), (-1, 0, 0)),
                          ((0, -hw, 0), (0, 1, 0)), ((0, hw, 0), (0, -1, 0))):  # fmt: skip
        sim.add_wall(point, normal, MATERIAL)
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    positions = (g - [(side - 1) / 2, (side - 1) / 2, 0]) * spacing + [0, 0, spacing / 2 + 1e-4]
    rng = np.random.default_rng(seed)
    n = len(positions)
    velocities = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n), rng.uniform(-0.2, 0.0, n)])
    sim.add_particles(SHAPES[shape], MATERIAL, positions, random_quaternions(n, rng), velocities)
    return sim


def tile_bed(sim: Simulation, shape: str, side: int, copies: int) -> Simulation:
    """copies x copies side by side copies of a (settled) bed in one box, for the scaling
    runs (N = 10^5, 10^6 without settling them for hours). Each copy keeps its particles'
    positions, orientations and velocities; the copies stand 1 mm apart where their side
    walls were, and only the floor and the four outer side walls remain. Contact springs
    start afresh (the first steps after tiling are not timed)."""
    if copies < 1:
        raise ValueError(f"copies = {copies} must be >= 1")
    st = sim.state()
    hw = half_width(shape, side)
    pitch = 2.0 * hw + 1e-3
    centres = (np.arange(copies) - (copies - 1) / 2) * pitch
    outer = centres[-1] + hw
    lo, hi = sim.domain.lo, sim.domain.hi
    big = Simulation(box=((-outer - 0.005, -outer - 0.005, lo[2]), (outer + 0.005, outer + 0.005, hi[2])), dt=sim.dt,
                     gravity=tuple(sim.gravity), neighbor_skin=sim.config()["neighbor_skin"])  # fmt: skip
    for point, normal in (((0, 0, 0), (0, 0, 1)), ((-outer, 0, 0), (1, 0, 0)), ((outer, 0, 0), (-1, 0, 0)),
                          ((0, -outer, 0), (0, 1, 0)), ((0, outer, 0), (0, -1, 0))):  # fmt: skip
        big.add_wall(point, normal, MATERIAL)
    shift = np.array([(cx, cy, 0.0) for cx in centres for cy in centres])
    n = len(st.positions)
    big.add_particles(SHAPES[shape], MATERIAL, (st.positions[None] + shift[:, None]).reshape(-1, 3),
                      np.tile(st.orientations, (len(shift), 1)), np.tile(st.velocities, (len(shift), 1)),
                      np.tile(st.angular_velocities, (len(shift), 1)))  # fmt: skip
    assert big.n_particles == n * copies * copies
    return big


def memory_bytes(sim: Simulation) -> int:
    """Bytes held in the simulation's per-particle and per-pair arrays: the store at its
    capacity, the neighbour list (pairs, incidence, build positions), pair and wall
    histories, contact records, and the scratch buffers the step reuses (pair-loop
    results, per-pair forces, wall-contact buffers)."""
    total = sum(sim.store.full(name).nbytes for name in sim.store.field_names)
    nb = sim.neighbor
    if nb is not None:
        total += sum(a.nbytes for a in (nb.pairs_i, nb.pairs_j, nb._x_build, nb.offsets, nb.entries))
    h = sim.history
    total += h.keys.nbytes + h.data.nbytes + h.valid.nbytes + h.sign.nbytes
    total += sum(v.nbytes for v in sim.contacts.values()) + sum(v.nbytes for v in sim.wall_contacts.values())
    total += sum(b.nbytes for b in sim.pipeline._buffers)
    total += sum(b.nbytes for b in sim.walls._buffers) + sim.walls._keys.nbytes + sim.walls._state.nbytes
    return int(total)


def _second_process_start(shape: str) -> float:
    """Seconds from a fresh interpreter's start to the end of its first step (Numba's
    on-disk cache warm), on a tiny bed of the same shape."""
    code = ("import time; t0 = time.perf_counter(); from sqdem.bench import build_bed; "
            f"sim = build_bed({shape!r}, 3, 2); sim.run(1); print(time.perf_counter() - t0)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def run_bed(shape: str = "e4", side: int = 32, layers: int = 10, threads: int | None = None, settle: int = 12_000,
            warmup: int = 100, steps: int = 2000, second_process: bool = True, progress=None,
            settled: str | None = None, tile: int = 1) -> dict:  # fmt: skip
    """Build, settle and time the bed; returns the report (see ``sqdem bench bed``).

    ``settled``: a checkpoint file of the settled bed, loaded when it exists and holds this
    bed (shape, size, settling steps), else written after settling (settling the e = 4 bed
    of 10240 particles takes many minutes; the timed steps are the same either way).
    ``tile`` > 1 times tile x tile copies of the settled bed side by side (tile_bed)."""
    import numba

    from .io.checkpoint import load_simulation, read_checkpoint, write_checkpoint

    if threads is not None:
        numba.set_num_threads(int(threads))
    tag = f"bed {shape} {side} {layers} {settle}"
    t_start = time.perf_counter()
    sim = build_bed(shape, side, layers)
    sim.run(1)
    first_step = time.perf_counter() - t_start
    if settled is not None and os.path.exists(settled) and str(read_checkpoint(settled)[2].get("bench")) == tag:
        sim = load_simulation(settled)
    else:
        done = 1
        while done < settle:
            k = min(1000, settle - done)
            sim.run(k)
            done += k
            if progress is not None:
                progress(done, settle, sim)
        if settled is not None:
            write_checkpoint(settled, sim, extra={"bench": np.array(tag)})
    if tile > 1:
        sim = tile_bed(sim, shape, side, tile)
    sim.run(warmup)
    comm = sim.comm
    stats0, timing0 = sim.global_stats(), dict(sim.timing)
    bytes0 = dict(comm.bytes_sent)
    comm.any(False)  # (MPI: the ranks start the clock together)
    t0 = time.perf_counter()
    sim.run(steps)
    wall = comm.max(time.perf_counter() - t0)
    stats = {k: v - stats0[k] for k, v in sim.global_stats().items()}  # every rank's counts
    timing = {k: comm.max(sim.timing[k] - timing0[k]) for k in timing0}  # the slowest rank's
    n = sim.n_particles
    calls = stats["narrow_phase_calls"]
    accounted = sum(timing.values())
    share = {k: timing[k] / wall for k in TIMING_PHASES}
    share["output"] = 0.0
    share["other"] = max(0.0, 1.0 - accounted / wall)
    report = {
        "case": "bed",
        "shape": shape,
        "n_particles": n,
        "steps": steps,
        "threads": int(numba.get_num_threads()),
        "us_per_particle_step": wall / (steps * n) * 1e6,
        "particle_steps_per_s": steps * n / wall,
        "contacts_per_particle": stats["contacts"] / steps / n,
        "wall_contacts_per_particle": stats["wall_contacts"] / steps / n,
        "pairs_listed_per_particle": stats["pairs_listed"] / steps / n,
        "narrow_phase_calls_per_step": calls / steps,
        "narrow_phase_calls_per_particle": calls / steps / n,
        "mean_narrow_phase_iterations": stats["newton_iterations"] / calls if calls else 0.0,
        "fallbacks": stats["fallbacks"],
        "unconverged": stats["unconverged"],
        "neighbor_builds": stats["neighbor_builds"],
        "phase_share": share,
        "memory_bytes_per_particle": comm.sum(memory_bytes(sim)) / n,
        "peak_rss_bytes": comm.sum(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024),
        "processes": comm.size,
        "first_step_s": first_step,
        "settle_steps": settle,
        "tile": tile,
        "kinetic_energy_J": sum(sim.kinetic_energy()),
        "lost_particles": sim.lost_particles,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
                   f"{platform.python_version()}, NumPy {np.__version__}, Numba {numba.__version__}",
    }  # fmt: skip
    if comm.parallel:  # communication volume per step, for the scaling estimate
        counts = comm.counts(sim.store.n_local)
        report["grid"] = list(comm.dec.grid)
        report["particles_per_rank"] = counts.tolist()
        report["ghosts_per_rank"] = comm.counts(sim.store.n_ghost).tolist()
        report["bytes_sent_per_step_per_rank"] = {k: comm.sum(v - bytes0.get(k, 0)) / steps / comm.size
                                                  for k, v in comm.bytes_sent.items()}  # fmt: skip
        # the ghost traffic alone (no contact work between, so no waiting for a slower rank)
        repeats = 200
        comm.any(False)
        t0 = time.perf_counter()
        for _ in range(repeats):
            comm.forward(sim.store)
            comm.reverse(sim.store)
        report["forward_reverse_s_per_step"] = comm.max(time.perf_counter() - t0) / repeats
        report["messages_sent_per_step_per_rank"] = sum(sw.sends + sw.receives for sw in comm.swaps)
        second_process = False
    if second_process:
        report["second_process_first_step_s"] = _second_process_start(shape)
    return report


def print_report(rep: dict) -> None:
    rows = [
        ("shape", rep["shape"]),
        ("particles", rep["n_particles"]),
        ("processes x threads", f"{rep['processes']} x {rep['threads']}"),
        ("timed steps", rep["steps"]),
        ("us per particle-step", f"{rep['us_per_particle_step']:.4g}"),
        ("particle-steps per s", f"{rep['particle_steps_per_s']:.4g}"),
        ("contacts per particle", f"{rep['contacts_per_particle']:.3f} (+ {rep['wall_contacts_per_particle']:.3f} "
                                  "with walls)"),
        ("listed pairs per particle", f"{rep['pairs_listed_per_particle']:.3f}"),
        ("narrow-phase calls per step", f"{rep['narrow_phase_calls_per_step']:.1f}"),
        ("mean narrow-phase iterations", f"{rep['mean_narrow_phase_iterations']:.3f}"),
        ("fallbacks / unconverged", f"{rep['fallbacks']} / {rep['unconverged']}"),
        ("phase share", ", ".join(f"{k} {100 * v:.1f}%" for k, v in rep["phase_share"].items())),
        ("memory per particle", f"{rep['memory_bytes_per_particle']:.0f} B"),
        ("peak RSS", f"{rep['peak_rss_bytes'] / 2**20:.0f} MiB"),
        ("first step (JIT or cache)", f"{rep['first_step_s']:.2f} s"),
    ]  # fmt: skip
    if "second_process_first_step_s" in rep:
        rows.append(("second process to first step", f"{rep['second_process_first_step_s']:.2f} s"))
    rows.append(("machine", rep["machine"]))
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


def main_bed(args) -> int:
    def progress(done, total, sim):
        energy = sum(sim.kinetic_energy())  # (collective under MPI)
        if not args.json and not args.quiet and sim.comm.rank == 0:
            print(f"settling: step {done} of {total}, kinetic energy {energy:.3g} J", file=sys.stderr)

    rep = run_bed(args.shape, args.side, args.layers, args.threads, settle=args.settle, steps=args.steps,
                  warmup=args.warmup, second_process=not args.no_second_process, progress=progress,
                  settled=args.settled, tile=args.tile)  # fmt: skip
    from .mpi import launched_rank

    if launched_rank() != 0:  # under mpiexec: rank 0 reports
        return 0
    if args.json:
        print(json.dumps(rep))
    else:
        print_report(rep)
    return 0
