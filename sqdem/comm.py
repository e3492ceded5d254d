"""Ghost communication: borders, forward and reverse, through the particle store's packs.

Serial runs use the same path as subdomains of an MPI run (DESIGN.md §4): periodic
images are ghosts made by ``pack_border``/``unpack_border`` with a shift δr of ± the box
length, then refreshed every step with the note's 7-double forward pack (x + δr, q) or
13 doubles with velocities, and their forces and torques are added back into their
sources with the 6-double reverse pack.

Borders are built axis by axis (x, then y including the x images, then z), so edge and
corner images arise from images of images, as in LAMMPS' ``Comm::borders``. Forward
communication replays the swaps in the same order, reverse communication in the
opposite order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class _Swap:
    rows: np.ndarray  # source rows (locals or earlier ghosts)
    shift: np.ndarray  # (len(rows), 3) m
    first: int  # first ghost row filled by this swap
    ghost_rows: np.ndarray  # first, first + 1, ...


class SerialComm:
    """Periodic images within one process."""

    def __init__(self, domain) -> None:
        self.domain = domain
        self.swaps: list[_Swap] = []
        self.with_velocity = True  # contact damping needs ghost velocities

    def borders(self, store, cutoff: float) -> None:
        """Rebuild all ghosts: every particle within ``cutoff`` (m) of a periodic face gets
        an image beyond the opposite face."""
        store.clear_ghosts()
        self.swaps = []
        dom = self.domain
        for axis in range(3):
            if not dom.periodic[axis]:
                continue
            length = dom.length[axis]
            if length < 2.0 * cutoff:
                raise ValueError(
                    f"box length along {'xyz'[axis]} = {float(length):g} m is too short for a periodic axis: it must be"
                    f" at least twice the neighbour cut-off (largest bounding diameter + skin = {float(cutoff):g} m)"
                )
            x = store.array("x", ghosts=True)[:, axis]
            for rows, sign in ((np.flatnonzero(x < dom.lo[axis] + cutoff), 1.0),
                               (np.flatnonzero(x >= dom.hi[axis] - cutoff), -1.0)):  # fmt: skip
                if len(rows) == 0:
                    continue
                shift = np.zeros((len(rows), 3))
                shift[:, axis] = sign * length
                first = store.n_total
                store.unpack_border(store.pack_border(rows, shift))
                self.swaps.append(_Swap(rows, shift, first, np.arange(first, first + len(rows))))

    def forward(self, store) -> None:
        """Refresh ghost positions and orientations (and velocities) from their sources."""
        for sw in self.swaps:
            store.unpack_forward(sw.first, store.pack_forward(sw.rows, sw.shift, with_velocity=self.with_velocity))

    def reverse(self, store) -> None:
        """Add ghost forces and torques into their sources (then zero them)."""
        f, torque = store.full("f"), store.full("torque")
        for sw in reversed(self.swaps):
            store.unpack_reverse(sw.rows, store.pack_reverse(sw.ghost_rows))
            f[sw.ghost_rows] = 0.0
            torque[sw.ghost_rows] = 0.0

    # -- the one-rank collectives of an MPI run (sqdem.mpi.MPIComm) ------------------------------
    rank, size = 0, 1

    def exchange(self, store, tables=()) -> list[tuple[np.ndarray, np.ndarray]]:
        """Nothing migrates within one process (the domain wraps periodic positions)."""
        store.clear_ghosts()
        self.swaps = []
        return list(tables)

    def owns(self, x: np.ndarray) -> np.ndarray:
        return np.ones(len(x), dtype=np.bool_)

    def sum(self, value):
        return value

    def max(self, value):
        return value

    def any(self, flag) -> bool:
        return bool(flag)

    def allgather(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return dict(arrays)

    def counts(self, n_local: int) -> np.ndarray:
        return np.array([n_local], dtype=np.int64)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The ghost swaps (for checkpoints): their source rows, shifts and first rows."""
        sizes = np.array([len(sw.rows) for sw in self.swaps], dtype=np.int64)
        return {
            "sizes": sizes,
            "first": np.array([sw.first for sw in self.swaps], dtype=np.int64),
            "rows": np.concatenate([sw.rows for sw in self.swaps]) if self.swaps else np.empty(0, dtype=np.int64),
            "shift": np.concatenate([sw.shift for sw in self.swaps]) if self.swaps else np.empty((0, 3)),
        }

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        bounds = np.concatenate([[0], np.cumsum(snap["sizes"])]).astype(np.int64)
        self.swaps = []
        for k, first in enumerate(snap["first"]):
            a, b = bounds[k], bounds[k + 1]
            first = int(first)
            self.swaps.append(_Swap(snap["rows"][a:b].astype(np.int64), snap["shift"][a:b].copy(), first,
                                    np.arange(first, first + b - a)))  # fmt: skip
