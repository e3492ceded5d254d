"""The "bed" benchmark of the performance issue, runnable by any DEM code.

Material E = 5e6 Pa, nu = 0.3, restitution 0.5, friction 0.5, density 2500 kg/m^3; Hertz
with tangential history on particles and walls; gravity 9.81 m/s^2 along -z; dt = 1e-5 s;
neighbour skin 0.3 mm. An open-top box of plane walls: floor z = 0 and side walls at
x, y = +-hw. Particles start on a simple-cubic lattice (spacing 2.7 mm, 3.1 mm for e = 8),
side x side x layers sites, random orientations, random velocities |vx|, |vy| <= 0.1 m/s,
vz in [-0.2, 0] m/s; settle (12 000 steps) to a dense static bed; then time 2000 steps
after 100 warm-up steps and report microseconds per particle-step.

Two flowing benchmarks beside it (docs/performance.md): ``fill`` (LIGGGHTS-PFM's
fill_cylinder tutorial: 747 aligned rounded cubes poured into a cylinder, the whole run
timed) and ``drum`` (a horizontal drum turning at Froude number 0.1, timed in steady
rotation). Every benchmark takes ``--shape`` = sphere | e2 | e4 | e8 | ellipsoid | E1,E2.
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
#: the bed's lattice spacing (m) for shapes whose bounding radius is at most LATTICE_SMALL_REACH (m), else the wider
LATTICE_SPACING, LATTICE_SPACING_WIDE, LATTICE_SMALL_REACH = 2.7e-3, 3.1e-3, 1.4e-3


def parse_shape(name: str, size: float = 1e-3) -> Superquadric:
    """A benchmark shape by name: one of SHAPES (semi-axes scaled to ``size`` (m) from their
    1 mm), or "E1,E2": a rounded body of semi-axes ``size`` and blockiness (E1, E2)."""
    if name in SHAPES:
        base = SHAPES[name]
        return Superquadric(tuple(a * size / 1e-3 for a in base.semi_axes), base.blockiness)
    parts = str(name).split(",")
    try:
        e1, e2 = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"shape = {name!r} is out of range: it must be one of {sorted(SHAPES)} or 'E1,E2' with "
                         "two numbers >= 2 (the blockiness)") from None  # fmt: skip
    return Superquadric((size, size, size), (e1, e2))  # (checks the range of e1, e2)


def lattice_spacing(shape: str) -> float:
    """The bed's (and the drum's) lattice spacing (m) for a 1 mm benchmark shape."""
    return LATTICE_SPACING if parse_shape(shape).bounding_radius <= LATTICE_SMALL_REACH else LATTICE_SPACING_WIDE


def half_width(shape: str, side: int) -> float:
    """Side-wall half-width (m): half the lattice plus 0.5 mm (the issue's 0.0437 m for
    side 32, 0.0194 m for 14, 0.0222 m for 14 at e = 8)."""
    return 0.5 * side * lattice_spacing(shape) + 5e-4


def build_bed(shape: str = "e4", side: int = 32, layers: int = 10, seed: int = 1) -> Simulation:
    """The bed benchmark's simulation, not yet settled."""
    body = parse_shape(shape)
    if side < 1 or layers < 1:
        raise ValueError(f"side = {side}, layers = {layers}: both must be >= 1")
    spacing = lattice_spacing(shape)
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
    sim.add_particles(body, MATERIAL, positions, random_quaternions(n, rng), velocities)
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
    big.add_particles(parse_shape(shape), MATERIAL, (st.positions[None] + shift[:, None]).reshape(-1, 3),
                      np.tile(st.orientations, (len(shift), 1)), np.tile(st.velocities, (len(shift), 1)),
                      np.tile(st.angular_velocities, (len(shift), 1)))  # fmt: skip
    assert big.n_particles == n * copies * copies
    return big


def memory_bytes(sim: Simulation) -> int:
    """Bytes held in the simulation's per-particle, per-pair and per-contact arrays: the
    store at its capacity, the neighbour list (pairs, incidence, build positions), the pair
    history, the contact table (records, loads: the scratch the force loop reuses), and
    the wall contacts, their history and buffers."""
    total = sum(sim.store.full(name).nbytes for name in sim.store.field_names)
    nb = sim.neighbor
    if nb is not None:
        total += sum(a.nbytes for a in (nb.pairs_i, nb.pairs_j, nb._x_build, nb.offsets, nb.entries))
    total += sim.pipeline.nbytes() + sum(v.nbytes for v in sim.wall_contacts.values())
    total += sum(b.nbytes for b in sim.walls._buffers) + sim.walls._keys.nbytes + sim.walls._state.nbytes
    return int(total)


def _second_process_start(shape: str) -> float:
    """Seconds from a fresh interpreter's start to the end of its first step (Numba's
    on-disk cache warm), on a tiny bed of the same shape."""
    code = ("import time; t0 = time.perf_counter(); from sqdem.bench import build_bed; "
            f"sim = build_bed({shape!r}, 3, 2); sim.run(1); print(time.perf_counter() - t0)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _measure(sim: Simulation, steps: int, case: str, shape: str, extra: dict) -> dict:
    """Run ``steps`` steps of ``sim`` with the clock on; the report every benchmark gives."""
    import numba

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
        "case": case,
        "shape": shape,
        "n_particles": n,
        "steps": steps,
        "threads": int(numba.get_num_threads()),
        "us_per_particle_step": wall / (steps * n) * 1e6,
        "particle_steps_per_s": steps * n / wall,
        "wall_s": wall,
        "contacts_per_particle": stats["contacts"] / steps / n,
        "wall_contacts_per_particle": stats["wall_contacts"] / steps / n,
        "pairs_listed_per_particle": stats["pairs_listed"] / steps / n,
        "contacts_made_per_step": stats["contacts_made"] / steps,
        "contacts_broken_per_step": stats["contacts_broken"] / steps,
        "narrow_phase_calls_per_step": calls / steps,
        "narrow_phase_calls_per_particle": calls / steps / n,
        "mean_narrow_phase_iterations": stats["newton_iterations"] / calls if calls else 0.0,
        # the narrow-phase paths (contact.narrow.PATH_*), per step: followed from last step's
        # normal, proved apart by last step's separating direction, proved apart by the motion
        # since (nothing evaluated), solved in full
        "narrow_phase_paths_per_step": {"followed": stats["followed"] / steps,
                                        "kept_apart": stats["kept_apart"] / steps,
                                        "bounded_apart": stats["bounded_apart"] / steps,
                                        "full_solves": stats["full_solves"] / steps,
                                        "rejected_obb": stats["rejected_obb"] / steps},  # fmt: skip
        "fallbacks": stats["fallbacks"],
        "unconverged": stats["unconverged"],
        "neighbor_builds": stats["neighbor_builds"],
        "phase_share": share,
        "memory_bytes_per_particle": comm.sum(memory_bytes(sim)) / n,
        "peak_rss_bytes": comm.sum(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024),
        "processes": comm.size,
        **extra,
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
    return report


def _prepared(build, tag: str, steps: int, settled: str | None, progress) -> tuple[Simulation, float]:
    """``build()`` run for ``steps`` steps (settling, filling), or the checkpoint ``settled``
    of that same preparation (``tag``) when it exists; written there after preparing.
    Returns the simulation and the seconds to the end of its first step."""
    from .io.checkpoint import load_simulation, read_checkpoint, write_checkpoint

    t_start = time.perf_counter()
    sim = build()
    sim.run(1)
    first_step = time.perf_counter() - t_start
    if settled is not None and os.path.exists(settled) and str(read_checkpoint(settled)[2].get("bench")) == tag:
        return load_simulation(settled), first_step
    done = 1
    while done < steps:
        k = min(1000, steps - done)
        sim.run(k)
        done += k
        if progress is not None:
            progress(done, steps, sim)
    if settled is not None:
        write_checkpoint(settled, sim, extra={"bench": np.array(tag)})
    return sim, first_step


def _set_threads(threads: int | None) -> None:
    import numba

    if threads is not None:
        numba.set_num_threads(int(threads))


def run_bed(shape: str = "e4", side: int = 32, layers: int = 10, threads: int | None = None, settle: int = 12_000,
            warmup: int = 100, steps: int = 2000, second_process: bool = True, progress=None,
            settled: str | None = None, tile: int = 1, contact_model: str = "point") -> dict:  # fmt: skip
    """Build, settle and time the bed; returns the report (see ``sqdem bench bed``).

    ``settled``: a checkpoint file of the settled bed, loaded when it exists and holds this
    bed (shape, size, settling steps), else written after settling (settling the e = 4 bed
    of 10240 particles takes many minutes; the timed steps are the same either way).
    ``tile`` > 1 times tile x tile copies of the settled bed side by side (tile_bed).
    ``contact_model`` is the one timed (the bed is settled with the point model, so both
    models are timed on the same bed)."""
    _set_threads(threads)
    parse_shape(shape)  # (a bad name fails before any work)
    sim, first_step = _prepared(lambda: build_bed(shape, side, layers), f"bed {shape} {side} {layers} {settle}",
                                settle, settled, progress)  # fmt: skip
    if tile > 1:
        sim = tile_bed(sim, shape, side, tile)
    sim.contact_model = contact_model
    sim.run(warmup)
    report = _measure(sim, steps, "bed", shape, {"first_step_s": first_step, "settle_steps": settle, "tile": tile,
                                                 "contact_model": contact_model})  # fmt: skip
    if second_process and not sim.comm.parallel:
        report["second_process_first_step_s"] = _second_process_start(shape)
    return report


# --- the drum -------------------------------------------------------------------------------
#: drum radius (m, 20 particle sizes of the 1 mm benchmark shapes), length between the end
#: plates (m, 10 sizes), Froude number omega^2 R / g, particles
DRUM_RADIUS, DRUM_LENGTH, DRUM_FROUDE, DRUM_PARTICLES = 0.040, 0.020, 0.1, 2000
#: the drum's lattice sites keep this clearance (m) from the walls beyond the bounding radius
DRUM_CLEARANCE = 5e-4


def drum_speed() -> float:
    """The drum's angular velocity (rad/s) for DRUM_FROUDE: sqrt(Fr g / R)."""
    return float(np.sqrt(DRUM_FROUDE * 9.81 / DRUM_RADIUS))


def drum_initial(shape: str = "e4", n: int = DRUM_PARTICLES, seed: int = 1):
    """The drum's initial particles: the ``n`` lowest sites of a simple-cubic lattice (the
    bed's spacing) inside the drum, random orientations, at rest. Returns positions (n, 3)
    m, orientations (n, 4) (scalar first, body -> world) and velocities (n, 3) m/s (the
    LIGGGHTS deck in benchmarks/liggghts/ reads the same)."""
    body = parse_shape(shape)
    spacing = lattice_spacing(shape)
    reach = body.bounding_radius + DRUM_CLEARANCE
    k = int(DRUM_RADIUS / spacing) + 1
    g = np.arange(-k, k + 1) * spacing
    x, y, z = (a.ravel() for a in np.meshgrid(g, g, g, indexing="ij"))
    inside = (x * x + z * z < (DRUM_RADIUS - reach) ** 2) & (np.abs(y) < 0.5 * DRUM_LENGTH - reach)
    sites = np.column_stack([x[inside], y[inside], z[inside]])
    if len(sites) < n:
        raise ValueError(f"n = {n} is out of range: the drum's lattice (spacing {spacing} m) has {len(sites)} sites")
    order = np.lexsort((sites[:, 1], sites[:, 0], sites[:, 2]))  # lowest first (z, then x, y)
    positions = sites[order[:n]]
    rng = np.random.default_rng(seed)
    return positions, random_quaternions(n, rng), np.zeros((n, 3))


def build_drum(shape: str = "e4", n: int = DRUM_PARTICLES, seed: int = 1) -> Simulation:
    """The drum benchmark: a horizontal cylinder of radius DRUM_RADIUS about the y axis,
    end plates at y = +-DRUM_LENGTH / 2, all turning at drum_speed() about +y from t = 0;
    the bed's material, time step, gravity and skin; particles from drum_initial."""
    positions, orientations, velocities = drum_initial(shape, n, seed)
    r, half = DRUM_RADIUS, 0.5 * DRUM_LENGTH
    omega = drum_speed()
    sim = Simulation(box=((-r - 0.005, -half - 0.005, -r - 0.005), (r + 0.005, half + 0.005, r + 0.005)), dt=1e-5,
                     gravity=(0.0, 0.0, -9.81), neighbor_skin=3e-4)  # fmt: skip
    sim.add_cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), r, MATERIAL, inside=True, angular_velocity=omega)
    for y, normal in ((-half, (0.0, 1.0, 0.0)), (half, (0.0, -1.0, 0.0))):
        sim.add_wall((0.0, y, 0.0), normal, MATERIAL, angular_velocity=(0.0, omega, 0.0), origin=(0.0, 0.0, 0.0))
    sim.add_particles(parse_shape(shape), MATERIAL, positions, orientations, velocities)
    return sim


def run_drum(shape: str = "e4", threads: int | None = None, fill: int = 20_000, warmup: int = 100, steps: int = 2000,
             progress=None, settled: str | None = None, n: int = DRUM_PARTICLES) -> dict:  # fmt: skip
    """Fill and spin up the drum (``fill`` steps: the particles fall from the lattice while
    the drum turns), then time ``steps`` steps of steady rotation after ``warmup``.
    ``settled`` as in run_bed (the filled, turning drum)."""
    _set_threads(threads)
    parse_shape(shape)
    sim, first_step = _prepared(lambda: build_drum(shape, n), f"drum {shape} {n} {fill}", fill, settled, progress)
    sim.run(warmup)
    omega = drum_speed()
    extra = {"first_step_s": first_step, "fill_steps": fill, "drum_radius_m": DRUM_RADIUS,
             "drum_length_m": DRUM_LENGTH, "omega_rad_s": omega, "froude": omega**2 * DRUM_RADIUS / 9.81}  # fmt: skip
    return _measure(sim, steps, "drum", shape, extra)


# --- the cylinder fill ----------------------------------------------------------------------
#: LIGGGHTS-PFM's fill_cylinder tutorial: material, particle size (m), count, cylinder radius
#: (m), insertion region (radius, height, m), inlet velocity (m/s), time step (s), steps
FILL_MATERIAL = Material(density=2500.0, youngs_modulus=5e6, poisson_ratio=0.45, restitution=0.95, friction=0.05)
FILL_SIZE, FILL_PARTICLES, FILL_RADIUS = 2.5e-3, 747, 0.030
FILL_REGION_RADIUS, FILL_REGION_HEIGHT, FILL_VELOCITY = 0.025, 0.15, 0.5
FILL_DT, FILL_STEPS = 5e-6, 110_000


def build_fill(shape: str = "e4", seed: int = 1) -> Simulation:
    """The fill benchmark, not yet run: FILL_PARTICLES particles (``shape`` at FILL_SIZE),
    all with the identity orientation, packed without overlap in the region r <
    FILL_REGION_RADIUS, 0 < z < FILL_REGION_HEIGHT (their bounding spheres inside it),
    falling at FILL_VELOCITY into a cylinder of radius FILL_RADIUS about z with a floor at
    z = 0; gravity; FILL_DT; the volume-equivalent contact radius."""
    from .insert import Cylinder, insertion_rng, pack

    body = parse_shape(shape, FILL_SIZE)
    r = FILL_RADIUS
    sim = Simulation(box=((-r - 0.005, -r - 0.005, -0.005), (r + 0.005, r + 0.005, FILL_REGION_HEIGHT + 0.01)),
                     dt=FILL_DT, gravity=(0.0, 0.0, -9.81), neighbor_skin=0.1 * FILL_SIZE,
                     contact_radius="volume_equivalent")  # fmt: skip
    sim.add_wall((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), FILL_MATERIAL)
    sim.add_cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), r, FILL_MATERIAL, inside=True)
    region = Cylinder(center=(0.0, 0.0, 0.5 * FILL_REGION_HEIGHT), axis=(0.0, 0.0, 1.0), radius=FILL_REGION_RADIUS,
                      length=FILL_REGION_HEIGHT)  # fmt: skip
    placed = pack(region, [body], FILL_PARTICLES, insertion_rng(seed), orientation="identity")
    velocities = np.tile([0.0, 0.0, -FILL_VELOCITY], (len(placed), 1))
    sim.add_particles(body, FILL_MATERIAL, placed.positions, placed.orientations, velocities)
    return sim


def run_fill(shape: str = "e4", threads: int | None = None, steps: int = FILL_STEPS) -> dict:
    """Build the fill (its insertion timed apart) and time the whole run of ``steps``
    steps, the first (compilation or cache loading) included in first_step_s only."""
    _set_threads(threads)
    t0 = time.perf_counter()
    sim = build_fill(shape)
    built = time.perf_counter() - t0
    sim.run(1)
    first_step = time.perf_counter() - t0 - built
    report = _measure(sim, steps - 1, "fill", shape, {"insertion_s": built, "first_step_s": first_step})
    st = sim.state()
    report["bed_height_m"] = float(np.max(st.positions[:, 2])) if len(st.positions) else 0.0
    return report


def print_report(rep: dict) -> None:
    paths = rep["narrow_phase_paths_per_step"]
    rows = [
        ("case", rep["case"]),
        ("shape", rep["shape"]),
        ("particles", rep["n_particles"]),
        ("processes x threads", f"{rep['processes']} x {rep['threads']}"),
        ("timed steps", rep["steps"]),
        ("us per particle-step", f"{rep['us_per_particle_step']:.4g}"),
        ("particle-steps per s", f"{rep['particle_steps_per_s']:.4g}"),
        ("contacts per particle", f"{rep['contacts_per_particle']:.3f} (+ {rep['wall_contacts_per_particle']:.3f} "
                                  "with walls)"),
        ("listed pairs per particle", f"{rep['pairs_listed_per_particle']:.3f}"),
        ("contacts made / broken per step", f"{rep['contacts_made_per_step']:.2f} / "
                                           f"{rep['contacts_broken_per_step']:.2f}"),
        ("narrow-phase calls per step", f"{rep['narrow_phase_calls_per_step']:.1f}"),
        ("narrow-phase paths per step", ", ".join(f"{k.replace('_', ' ')} {v:.1f}" for k, v in paths.items())),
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


def main_bench(args) -> int:
    """``sqdem bench bed | drum | fill``: run one and print its report (or JSON)."""

    def progress(done, total, sim):
        energy = sum(sim.kinetic_energy())  # (collective under MPI)
        if not args.json and not args.quiet and sim.comm.rank == 0:
            print(f"preparing: step {done} of {total}, kinetic energy {energy:.3g} J", file=sys.stderr)

    if args.bench == "bed":
        rep = run_bed(args.shape, args.side, args.layers, args.threads, settle=args.settle, steps=args.steps,
                      warmup=args.warmup, second_process=not args.no_second_process, progress=progress,
                      settled=args.settled, tile=args.tile, contact_model=args.contact_model)  # fmt: skip
    elif args.bench == "drum":
        rep = run_drum(args.shape, args.threads, fill=args.fill, warmup=args.warmup, steps=args.steps,
                       progress=progress, settled=args.settled)  # fmt: skip
    else:
        rep = run_fill(args.shape, args.threads, steps=args.steps)
    from .mpi import launched_rank

    if launched_rank() != 0:  # under mpiexec: rank 0 reports
        return 0
    if args.json:
        print(json.dumps(rep))
    else:
        print_report(rep)
    return 0
