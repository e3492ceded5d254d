"""Snapshots of a simulation: everything needed to continue a run bit-identically, as
named arrays (no Python objects), and the restore from one (io.checkpoint writes and reads
them as files). The I/O side of the core: it reads the simulation's parts, the core knows
nothing of it."""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np

from ..materials import MaterialTable
from ..neighbor import NeighborList
from ..particles import ParticleStore
from ..shape import Superquadric
from ..simulation import EVENT_STATS, STAT_NAMES
from ..walls import WallSet

log = logging.getLogger("sqdem")


def snapshot(sim) -> dict[str, np.ndarray]:
    """Everything needed to continue this run bit-identically, as named arrays (no
    Python objects): particles and ghosts, ghost swaps, pair list, pair and wall
    contact state, shapes, materials, walls, pair overrides, counters and statistics.

    Under MPI (collective) each rank's snapshot holds its own particles and their contact
    state, without ghosts, swaps or pair list (a restore, on any number of processes,
    re-neighbours first: it continues to round-off, not bit for bit), and the global
    counters and statistics (io.checkpoint writes one part file per rank)."""
    out: dict[str, np.ndarray] = {}

    def put(prefix: str, arrays: dict[str, np.ndarray]) -> None:
        out.update({f"{prefix}.{k}": v for k, v in arrays.items()})

    parallel = sim.comm.parallel
    store = sim.store.snapshot(ghosts=not parallel)
    history, walls = sim.history.snapshot(), sim.walls.snapshot()
    stats = np.array(list(sim.global_stats().values()), dtype=np.int64)  # (one process: sim.stats)
    put("store", store)
    put("comm", sim.comm.snapshot())
    put("history", history)
    put("walls", walls)
    if sim.neighbor is not None and not parallel:
        put("neighbor", sim.neighbor.snapshot())
    out["sim.shapes"] = np.array([[*sh.semi_axes, *sh.blockiness] for sh in sim.shapes]).reshape(-1, 5)
    out["sim.materials"] = sim.material_table.rows()
    out["sim.walls"] = sim.walls.definitions()
    out.update({f"sim.{k}": v for k, v in sim.walls.geometry().items()})
    out["sim.overrides"] = np.array(sim.material_table.overrides_json())
    out["sim.counters"] = np.array([sim.step, sim.lost_particles, int(sim._forces_current and not parallel),
                                    int(sim._ready and not parallel)], dtype=np.int64)  # fmt: skip
    out["sim.time"] = np.array([sim.time, sim._skin_from_particles or 0.0])
    out["sim.stats"] = stats
    out["sim.lost_ids"] = np.array(sim.lost_ids, dtype=np.int64)
    out["sim.pours"] = np.array([[job.pour.inserted, job.last_step] for job in sim.pours],
                                dtype=np.int64).reshape(-1, 2)  # fmt: skip
    return out

#: what a snapshot holds: arrays under these prefixes (each part restores its own), these
#: ``sim.`` arrays, and an MPI checkpoint's decomposition; anything else is refused
_PARTS = ("store.", "walls.", "comm.", "history.", "neighbor.", "sim.mesh")
_SIM_ARRAYS = ("sim.shapes", "sim.materials", "sim.overrides", "sim.walls", "sim.counters", "sim.time", "sim.stats",
               "sim.lost_ids", "sim.pours")  # fmt: skip
_DECOMPOSITION = ("parts", "grid", "edges")


def restore(sim, snap: Mapping[str, np.ndarray], share: bool = False) -> None:
    """Continue ``sim`` from a :func:`snapshot` taken of a simulation with the same config. The
    shapes, materials, walls and pair overrides are taken from the snapshot. Under MPI
    each rank keeps the particles it owns (``share``: the snapshot holds this rank's
    share already, see checkpoint.restore) and re-neighbours before the first step.
    Arrays a snapshot cannot hold are refused, named."""
    unknown = sorted(k for k in snap if not (k.startswith(_PARTS) or k in _SIM_ARRAYS or k in _DECOMPOSITION))
    if unknown:
        raise ValueError(f"the checkpoint holds arrays this sqdem does not know: {unknown[:5]}")

    if sim.comm.parallel and not share:  # this rank's share: its locals (no ghosts) and their contacts
        n_local, _, next_id = (int(v) for v in snap["store.counts"])
        locals_ = {k: v[:n_local] if k.startswith("store.field.") else v for k, v in snap.items()}
        owned = owned_part(sim, locals_)
        snap = {**snap, **owned, "store.counts": np.array([len(owned["store.field.id"]), 0, next_id])}

    def get(prefix: str) -> dict[str, np.ndarray]:
        n = len(prefix) + 1
        return {k[n:]: v for k, v in snap.items() if k.startswith(prefix + ".")}

    sim.shapes = [Superquadric(tuple(r[:3]), tuple(r[3:])) for r in snap["sim.shapes"]]
    sim.material_table = MaterialTable.from_rows(snap["sim.materials"], str(snap["sim.overrides"]))
    sim.walls = WallSet.from_definitions(snap["sim.walls"], {k[4:]: v for k, v in snap.items()
                                                               if k.startswith("sim.mesh")})  # fmt: skip
    sim.walls.restore(get("walls"))
    sim.store = ParticleStore()
    sim.store.restore(get("store"))
    sim.comm.restore(get("comm"))
    sim.history.restore(get("history"))
    nb = {} if sim.comm.parallel else get("neighbor")  # (MPI: re-neighbour before the first step)
    sim.neighbor = NeighborList.from_snapshot(nb, sim.store.n_total) if nb else None
    step, lost, forces_current, ready = (int(v) for v in snap["sim.counters"])
    if sim.comm.parallel:
        forces_current, ready = 0, 0
    sim.step, sim.lost_particles = step, lost
    sim._forces_current, sim._ready = bool(forces_current), bool(ready)
    sim.time = float(snap["sim.time"][0])
    sim._skin_from_particles = float(snap["sim.time"][1]) or None
    saved = [int(v) for v in snap["sim.stats"]]  # checkpoints of older versions hold fewer (a prefix)
    if len(saved) > len(STAT_NAMES):
        raise ValueError(f"the checkpoint holds {len(saved)} statistics; this version knows {len(STAT_NAMES)}")
    sim.stats = {k: (saved[i] if i < len(saved) else 0) for i, k in enumerate(STAT_NAMES)}
    if sim.comm.rank > 0:  # the checkpoint's counts are global: rank 0 carries them
        sim.stats = {k: (v if k in EVENT_STATS else 0) for k, v in sim.stats.items()}
    sim.lost_ids = [int(i) for i in snap["sim.lost_ids"]]
    pours = snap["sim.pours"]
    if len(pours) and not sim.pours:
        log.info("the checkpoint's %d pour(s) are not continued: pours are defined by the case", len(pours))
        pours = pours[:0]
    if len(pours) != len(sim.pours):
        raise ValueError(f"the checkpoint has {len(pours)} pour(s); this simulation has {len(sim.pours)}")
    for job, (inserted, last_step) in zip(sim.pours, pours, strict=True):
        job.pour.inserted, job.last_step = int(inserted), int(last_step)
    sim._update_volume_radii()
    sim.pipeline.forget()


def owned_part(sim, part: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The rows of a checkpoint part (io.checkpoint) that ``sim``'s rank owns: its particles
    (by position) and the pair and wall contact rows they own (by the key's lower id)."""
    mine = sim.comm.owns(sim.domain.wrapped(part["store.field.x"]))
    ids = part["store.field.id"][mine]
    out = {k: v[mine] for k, v in part.items() if k.startswith("store.field.")}
    for prefix in ("history.", "walls."):
        keep = np.isin(part[prefix + "keys"] >> 32, ids)
        out.update({k: v[keep] for k, v in part.items() if k.startswith(prefix)})
    return out
