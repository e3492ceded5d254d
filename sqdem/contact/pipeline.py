"""The contact work of one step: detection over the pair list (warm starts, statistics),
then the pair and wall forces of the contact law, added to the particle store.

It owns what lives from step to step: the pair history (warm starts and the law's
per-contact state, sqdem.contact.history) and the contact table (this step's contacts,
one slot per contact, sqdem.contact.slots; reused, so a step allocates no per-pair or
per-contact arrays)."""

from __future__ import annotations

import logging
from collections import namedtuple

import numpy as np

from .history import PairHistory
from .loops import (
    REPORT_MODEL_SWITCHED,
    REPORT_RADIUS_REFRESHED,
    Bodies,
    PairContacts,
    StepContext,
    gather_forces,
    pair_forces,
    sphere_pairs,
)
from .narrow import WARM_SEPARATING
from .pairloop import BUDGET, COUNT_NAMES, N_COUNTS, detect
from .slots import (
    DETECT_CHUNKS,
    LOAD_FORCE,
    RECORD_FORCE,
    RECORD_NORMAL,
    RECORD_OVERLAP,
    RECORD_POINT,
    ContactSlots,
    deepest_slot,
)

log = logging.getLogger("sqdem")

#: the keys of ``ContactPipeline.contacts`` (this step's touching pairs)
CONTACT_FIELDS = ("pairs", "rows_i", "rows_j", "ids_i", "ids_j", "overlap", "normal", "point", "force",
                  "force_vector")


def no_contacts() -> dict[str, np.ndarray]:
    """The contacts of a step without any: every key, empty."""
    vectors, floats = ("normal", "point", "force_vector"), ("overlap", "normal", "point", "force", "force_vector")
    return {name: np.empty((0, 3) if name in vectors else 0, dtype=float if name in floats else np.int64)
            for name in CONTACT_FIELDS}  # fmt: skip


#: what the one-pass sphere loop needs of the contact law (see ContactPipeline.detect): the
#: law and its material table, the volume-equivalent radii (m), the radius mode, the
#: springs' time step (s)
SphereForces = namedtuple("SphereForces", ["law", "table", "r_volume", "radius_mode", "spring_dt"])


def _bodies(s, r_volume) -> Bodies:
    return Bodies(s.full("x"), s.full("v"), s.full("omega"), s.full("q"), s.full("semi_axes"), s.full("blockiness"),
                  s.full("mass"), r_volume, s.full("material"), s.full("inertia"), s.full("id"))  # fmt: skip


class ContactPipeline:
    """Detection and contact forces of one step (see the module docstring)."""

    #: pairs proved apart by their motion since they were found apart skip the narrow phase
    #: (pairloop's motion bound); False evaluates them (for comparisons: the results are
    #: bit-identical either way)
    motion_bound = True

    def __init__(self) -> None:
        self.history = PairHistory.for_pairs()
        self.slots = ContactSlots()
        self._pair_forces_done = False  # this step's pair forces came with the detection (spheres)
        # the pair list and row ids the contact table refers to (kept from the detection)
        self._pairs = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))

    @property
    def contacts(self) -> dict[str, np.ndarray]:
        """This step's touching pairs (CONTACT_FIELDS, copies, in pair order): pair indices,
        rows, ids, overlap (m), normal (i -> j), point (m), normal force (N), the whole
        contact force on j (N: normal and tangential)."""
        m = self.slots.m
        if m == 0:
            return no_contacts()
        pairs_i, pairs_j, ids = self._pairs
        k = self.slots.pair[:m].astype(np.int64)
        rows_i, rows_j = pairs_i[k].astype(np.int64), pairs_j[k].astype(np.int64)
        rec = self.slots.records[:m]
        normal, point = rec[:, RECORD_NORMAL : RECORD_NORMAL + 3], rec[:, RECORD_POINT : RECORD_POINT + 3]
        return {"pairs": k, "rows_i": rows_i, "rows_j": rows_j, "ids_i": ids[rows_i], "ids_j": ids[rows_j],
                "overlap": rec[:, RECORD_OVERLAP].copy(), "normal": normal.copy(), "point": point.copy(),
                "force": rec[:, RECORD_FORCE].copy(),
                "force_vector": self.slots.loads[:m, LOAD_FORCE : LOAD_FORCE + 3].copy()}  # fmt: skip

    def deepest(self, semi_axes: np.ndarray) -> tuple[float, int, int]:
        """This step's deepest pair contact: (its overlap over the smaller of the two
        particles' smallest semi-axes, row i, row j), or (0, -1, -1) without contacts
        (semi_axes: the rows', ghosts included, m)."""
        pairs_i, pairs_j, _ = self._pairs
        if self.slots.m == 0:
            return 0.0, -1, -1
        ratio, k = deepest_slot(self.slots.m, self.slots.records, self.slots.pair, pairs_i, pairs_j, semi_axes)
        if k < 0:
            return 0.0, -1, -1
        p = int(self.slots.pair[k])
        return ratio, int(pairs_i[p]), int(pairs_j[p])

    def max_overlap(self) -> float:
        """This step's largest pair overlap (m; 0 without contacts)."""
        m = self.slots.m
        return float(self.slots.records[:m, RECORD_OVERLAP].max()) if m else 0.0

    def elastic_bound(self) -> float:
        """Sum over this step's pair contacts of |normal force| x overlap (J; an upper bound of
        their elastic energy: Hertz's is 2/5 of it, Hooke's 1/2)."""
        rec = self.slots.records[: self.slots.m]
        return float(np.abs(rec[:, RECORD_FORCE]) @ rec[:, RECORD_OVERLAP])

    def forget(self) -> None:
        """No contacts until the next detection (the particles' rows changed)."""
        self.slots.forget()

    def forget_separations(self) -> None:
        """Drop every pair's certificate of being apart (the motion bound's budget; the
        separating direction stays, as a warm start): the bodies or the box changed in a way
        the particles' travel does not count (Simulation.scale_particles, scale_box), so
        each pair is evaluated afresh at the next detection."""
        h = self.history
        h.data[h.valid == WARM_SEPARATING, BUDGET] = 0.0

    def nbytes(self) -> int:
        """Bytes held per pair and per contact: the history and the contact table."""
        h = self.history
        return h.keys.nbytes + h.data.nbytes + h.valid.nbytes + h.sign.nbytes + self.slots.nbytes()

    def detect(self, store, neighbor, step: int, stats: dict[str, int], spheres=None) -> None:
        """Mid and narrow phase over the pair list; adds to ``stats``; keeps the warm starts.
        With ``spheres`` (a SphereForces: every particle is a sphere), the pair forces are
        computed in the same pass (loops.sphere_pairs), and forces() adds the gather and
        the walls only."""
        s, h = store, self.history
        self._pairs = (neighbor.pairs_i, neighbor.pairs_j, s.array("id", ghosts=True))
        self._pair_forces_done = spheres is not None
        n_pairs = len(neighbor.pairs_i)
        if n_pairs == 0:
            self.slots.start(0)
            return
        if spheres is None:
            counts = detect(neighbor.pairs_i, neighbor.pairs_j, s.full("x"), s.full("q"), s.full("semi_axes"),
                            s.full("blockiness"), s.full("bounding_radius"), self._travel(s), h.data, h.valid,
                            self.slots, step, h.keys)  # fmt: skip
        else:
            counts = self._spheres(store, neighbor, spheres, step, stats)
        counted = dict(zip(COUNT_NAMES, (int(v) for v in counts), strict=True))
        for name, value in counted.items():
            stats[name] += value
        unconverged, fallbacks = counted["unconverged"], counted["fallbacks"]
        stats["pairs_listed"] += n_pairs
        stats["narrow_phase_calls"] += (n_pairs - counted["rejected_bounding_sphere"] - counted["rejected_obb"]
                                        - counted["bounded_apart"])  # fmt: skip
        if unconverged:
            log.warning("step %d: %d contact(s) did not converge even in the fallback search", step, unconverged)
        if fallbacks:
            log.info("step %d: %d contact(s) needed the fallback search (%d so far)", step, fallbacks,
                     stats["fallbacks"])  # fmt: skip

    def _travel(self, store) -> np.ndarray:
        """The particles' travel (m), or infinite ones where the motion bound is off (no
        sum of them is then below a budget, and every budget held is infinite)."""
        if self.motion_bound:
            return store.full("travel")
        return np.full(len(store.full("travel")), np.inf)

    def _spheres(self, store, neighbor, spheres, step: int, stats: dict[str, int]) -> np.ndarray:
        """The one-pass sphere loop into the contact table (slots.fill_by, as pairloop.detect);
        returns the statistics (N_COUNTS,)."""
        s, h, slots = store, self.history, self.slots
        n = len(neighbor.pairs_i)
        bodies = _bodies(s, spheres.r_volume)
        ctx = StepContext(spheres.spring_dt, step, h.keys, spheres.radius_mode)
        counts = np.zeros((DETECT_CHUNKS, N_COUNTS), dtype=np.int64)
        refreshes = np.zeros(DETECT_CHUNKS, dtype=np.int64)
        loop, state = sphere_pairs(spheres.law), h.data[:, PairHistory.STATE :]
        slots.fill_by(
            n,
            lambda table: loop(
                n,
                neighbor.pairs_i,
                neighbor.pairs_j,
                bodies,
                spheres.table,
                ctx,
                state,
                h.valid,
                counts,
                refreshes,
                *table.arrays(),
                table.loads,
            ),
        )
        stats["radius_refreshes"] += int(refreshes.sum())
        return counts.sum(axis=0)

    def forces(self, store, neighbor, walls, law, table, r_volume: np.ndarray, radius_mode: int, spring_dt: float,
               step: int, time: float, reach: float, stats: dict[str, int]) -> None:  # fmt: skip
        """Forces and torques of this step's pair and wall contacts by ``law`` (its material
        ``table``), added to the store's f and torque; ``spring_dt`` (s) stretches the
        springs (0: the forces of the current state); ``reach`` (m) bins the meshes."""
        s, slots = store, self.slots
        m = slots.m
        if not m and not walls:
            return
        bodies = _bodies(s, r_volume)
        if m and not self._pair_forces_done:
            refreshed = np.empty(m, dtype=np.int8)
            contacts = PairContacts(neighbor.pairs_i, neighbor.pairs_j, slots.pair[:m])
            ctx = StepContext(spring_dt, step, self.history.keys, radius_mode)
            # race-free in parallel: per-contact loads, then gathered per particle in pair order
            # (a one-pass serial loop measured slower under Numba than this two-pass one)
            pair_forces(law)(m, contacts, slots.records[:m], slots.loads[:m], bodies, table, ctx,
                             self.history.data[:, PairHistory.STATE:], refreshed)  # fmt: skip
            stats["radius_refreshes"] += int(np.count_nonzero(refreshed & REPORT_RADIUS_REFRESHED))
            stats["model_switches"] += int(np.count_nonzero(refreshed & REPORT_MODEL_SWITCHED))
        if m:
            gather_forces(s.n_total, s.n_total, neighbor.offsets, neighbor.entries, slots.slot_of, slots.records,
                          slots.loads, s.full("x"), s.full("f"), s.full("torque"))  # fmt: skip
        if walls:
            contacts, refreshes, switches = walls.apply(s, time, bodies, law, table, spring_dt, step, radius_mode,
                                                        reach)  # fmt: skip
            stats["wall_contacts"] += contacts
            stats["radius_refreshes"] += refreshes
            stats["model_switches"] += switches
