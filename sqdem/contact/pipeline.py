"""The contact work of one step: detection over the pair list (warm starts, statistics),
then the pair and wall forces of the contact law, added to the particle store.

It owns what lives from step to step: the pair history (warm starts and the law's
per-contact state, sqdem.contact.history), this step's contacts, and the pair loop's
buffers (reused, so a step allocates no per-pair arrays)."""

from __future__ import annotations

import logging

import numpy as np

from .history import PairHistory
from .loops import Bodies, PairContacts, StepContext, gather_forces, pair_forces
from .pairloop import COUNT_NAMES, DETECT_CHUNKS, N_COUNTS, compact_contacts, detect_pairs

log = logging.getLogger("sqdem")

#: the keys of ``ContactPipeline.contacts`` (this step's touching pairs)
CONTACT_FIELDS = ("pairs", "rows_i", "rows_j", "ids_i", "ids_j", "overlap", "normal", "point", "force")


def no_contacts() -> dict[str, np.ndarray]:
    """The contacts of a step without any: every key, empty."""
    vectors, floats = ("normal", "point"), ("overlap", "normal", "point", "force")
    return {name: np.empty((0, 3) if name in vectors else 0, dtype=float if name in floats else np.int64)
            for name in CONTACT_FIELDS}  # fmt: skip


#: the pair loop's buffers grow to this factor of the pairs listed (plus BUFFER_SLACK rows)
#: when too small: a growing pair list is not reallocated every step
BUFFER_GROWTH = 1.25
BUFFER_SLACK = 64


class ContactPipeline:
    """Detection and contact forces of one step (see the module docstring)."""

    def __init__(self) -> None:
        self.history = PairHistory.for_pairs()
        #: this step's touching pairs (CONTACT_FIELDS): pair indices, rows, ids, overlap (m),
        #: normal (i -> j), point (m), normal force (N)
        self.contacts: dict[str, np.ndarray] = no_contacts()
        # per listed pair: the pair loop's results (overlap, normal, point), then the force and
        # the two torques (gathered per particle), and whether the pair touches
        self._buffers: tuple[np.ndarray, np.ndarray] = (np.empty((0, 9)), np.empty(0, dtype=np.bool_))

    def detect(self, store, neighbor, step: int, stats: dict[str, int]) -> None:
        """Mid and narrow phase over the pair list; adds to ``stats``; keeps the warm starts."""
        n_pairs = len(neighbor.pairs_i)
        if n_pairs == 0:
            self.contacts = no_contacts()
            return
        if len(self._buffers[0]) < n_pairs:  # reused from step to step (no page faults)
            m = int(BUFFER_GROWTH * n_pairs) + BUFFER_SLACK
            self._buffers = (np.empty((m, 9)), np.empty(m, dtype=np.bool_))
        out, touching = (b[:n_pairs] for b in self._buffers)
        counts = np.empty((DETECT_CHUNKS, N_COUNTS), dtype=np.int64)
        no_per_pair = np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int8)  # statistics come in counts
        s, h = store, self.history
        detect_pairs(
            n_pairs, neighbor.pairs_i, neighbor.pairs_j, s.full("x"), s.full("q"), s.full("semi_axes"),
            s.full("blockiness"), s.full("bounding_radius"), h.data, h.valid, out, touching, *no_per_pair, counts,
            step, h.keys,
        )  # fmt: skip
        counted = dict(zip(COUNT_NAMES, (int(v) for v in counts.sum(axis=0)), strict=True))
        for name, value in counted.items():
            stats[name] += value
        unconverged, fallbacks = counted["unconverged"], counted["fallbacks"]
        stats["pairs_listed"] += n_pairs
        stats["narrow_phase_calls"] += n_pairs - counted["rejected_bounding_sphere"] - counted["rejected_obb"]
        if unconverged:
            log.warning("step %d: %d contact(s) did not converge even in the fallback search", step, unconverged)
        if fallbacks:
            log.info("step %d: %d contact(s) needed the fallback search (%d so far)", step, fallbacks,
                     stats["fallbacks"])  # fmt: skip
        k, rows_i, rows_j, ids_i, ids_j, hit = compact_contacts(touching, neighbor.pairs_i, neighbor.pairs_j,
                                                               s.array("id", ghosts=True), out)  # fmt: skip
        self.contacts = {"pairs": k, "rows_i": rows_i, "rows_j": rows_j, "ids_i": ids_i, "ids_j": ids_j,
                         "overlap": hit[:, 0], "normal": hit[:, 1:4], "point": hit[:, 4:7],
                         "force": np.zeros(len(k))}  # fmt: skip

    def forces(self, store, neighbor, walls, law, table, r_volume: np.ndarray, radius_mode: int, spring_dt: float,
               step: int, time: float, reach: float, stats: dict[str, int]) -> None:  # fmt: skip
        """Forces and torques of this step's pair and wall contacts by ``law`` (its material
        ``table``), added to the store's f and torque; ``spring_dt`` (s) stretches the
        springs (0: the forces of the current state); ``reach`` (m) bins the meshes."""
        s, c = store, self.contacts
        if not len(c["overlap"]) and not walls:
            return
        bodies = Bodies(s.full("x"), s.full("v"), s.full("omega"), s.full("q"), s.full("semi_axes"),
                        s.full("blockiness"), s.full("mass"), r_volume, s.full("material"))  # fmt: skip
        if len(c["overlap"]):
            m = len(c["overlap"])
            force, refreshed = c["force"], np.empty(m, dtype=np.int8)
            contacts = PairContacts(c["rows_i"], c["rows_j"], c["pairs"], c["overlap"], c["normal"], c["point"])
            ctx = StepContext(spring_dt, step, self.history.keys, radius_mode)
            # race-free in parallel: per-pair results, then gathered per particle in pair order
            # (a one-pass serial loop measured slower under Numba than this two-pass one)
            buf, touching = self._buffers
            pair_forces(law)(m, contacts, bodies, table, ctx, self.history.data[:, PairHistory.STATE:], buf, force,
                             refreshed)  # fmt: skip
            gather_forces(s.n_total, s.n_total, neighbor.offsets, neighbor.entries, touching, buf, s.full("f"),
                          s.full("torque"))  # fmt: skip
            stats["radius_refreshes"] += int(np.count_nonzero(refreshed))
        if walls:
            contacts, refreshes = walls.apply(s, time, bodies, law, table, spring_dt, step, radius_mode, reach)
            stats["wall_contacts"] += contacts
            stats["radius_refreshes"] += refreshes
