"""MPI spatial domain decomposition through mpi4py (first part of the MPI issue).

The box is cut into a grid of ``px x py x pz`` subdomains, one per rank
(:func:`processor_grid` picks the grid of least subdomain surface, which is what the
ghost traffic scales with). Each rank owns the particles whose centres lie in its
subdomain. :class:`MPIComm` has the interface of ``comm.SerialComm`` and the same swap
structure (DESIGN.md §4: serial runs are the one-rank case of the same decomposition):

* ``borders``: axis by axis (x, then y including the x ghosts, then z, so edge and
  corner ghosts are ghosts of ghosts, as in LAMMPS' ``Comm::borders``), the rows within
  the cut-off of the lower face go to the lower neighbour and those within the cut-off
  of the upper face to the upper one, as border packs; a pack that crosses a periodic
  boundary carries the shift +-L of its positions;
* ``forward``: every step, the note's 7 doubles per ghost (x + shift, q) or 13 with
  velocities (x + shift, q, v, omega) along the same swaps;
* ``reverse``: the 6 doubles of ghost forces and torques back along the swaps in the
  opposite order, added into their sources;
* ``exchange``: at re-neighbouring, particles that left the subdomain move to the
  neighbour along each axis in turn, with every field (the exchange pack).

A neighbour that is the rank itself (one subdomain along a periodic axis) is served by
a local copy, exactly as in ``SerialComm``. The cut-off must not exceed a subdomain's
length (ghosts come from the nearest neighbours only). Not yet here: the Simulation's use
of it (per-rank insertion, contact-history migration, collective state and output); see
docs/algorithms.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def processor_grid(lengths, nprocs: int) -> tuple[int, int, int]:
    """The grid (px, py, pz), px py pz = nprocs, whose subdomains have the least surface
    area (Lx/px Ly/py + Ly/py Lz/pz + Lx/px Lz/pz), which the ghost traffic scales with;
    ties go to more cuts along x, then along y."""
    if int(nprocs) != nprocs or nprocs < 1:
        raise ValueError(f"nprocs = {nprocs!r} must be an integer >= 1")
    nprocs = int(nprocs)
    lx, ly, lz = (float(v) for v in lengths)
    if not min(lx, ly, lz) > 0.0:
        raise ValueError(f"box lengths = {tuple(lengths)!r} must all be > 0")
    best, best_key = None, None
    for px in range(1, nprocs + 1):
        if nprocs % px:
            continue
        for py in range(1, nprocs // px + 1):
            if (nprocs // px) % py:
                continue
            pz = nprocs // (px * py)
            area = lx / px * ly / py + ly / py * lz / pz + lx / px * lz / pz
            key = (round(area / (lx * ly + ly * lz + lx * lz), 12), -px, -py)  # ties: cut x first, then y
            if best_key is None or key < best_key:
                best, best_key = (px, py, pz), key
    return best


class Decomposition:
    """The subdomain of ``rank`` in a ``grid`` over the box [lo, hi) (m). Ranks are
    numbered with z fastest: rank = (ix py + iy) pz + iz."""

    def __init__(self, lo, hi, periodic, grid, rank: int) -> None:
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.periodic = tuple(bool(p) for p in periodic)
        self.grid = tuple(int(g) for g in grid)
        if len(self.grid) != 3 or min(self.grid) < 1:
            raise ValueError(f"grid = {grid!r} must be three integers >= 1")
        self.rank = int(rank)
        self.coords = np.array(np.unravel_index(self.rank, self.grid))
        self.length = self.hi - self.lo
        edges = [self.lo[d] + self.length[d] * np.arange(self.grid[d] + 1) / self.grid[d] for d in range(3)]
        edges = [np.concatenate([e[:-1], [self.hi[d]]]) for d, e in enumerate(edges)]  # exact outer faces
        self.edges = edges
        self.sub_lo = np.array([edges[d][self.coords[d]] for d in range(3)])
        self.sub_hi = np.array([edges[d][self.coords[d] + 1] for d in range(3)])

    def neighbor(self, axis: int, direction: int) -> tuple[int, float]:
        """(rank, shift (m)) of the neighbour below (direction -1) or above (+1) along
        ``axis``: -1 where a non-periodic box face is; the shift is what positions sent
        there must add (+-L across a periodic boundary, else 0)."""
        c = self.coords.copy()
        c[axis] += direction
        shift = 0.0
        if c[axis] < 0 or c[axis] >= self.grid[axis]:
            if not self.periodic[axis]:
                return -1, 0.0
            shift = self.length[axis] if c[axis] < 0 else -self.length[axis]
            c[axis] %= self.grid[axis]
        return int(np.ravel_multi_index(tuple(c), self.grid)), shift

    def owner(self, x: np.ndarray) -> np.ndarray:
        """Rank owning each position (n, 3) m (positions inside the box)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        idx = [np.clip(np.searchsorted(self.edges[d], x[:, d], side="right") - 1, 0, self.grid[d] - 1)
               for d in range(3)]  # fmt: skip
        return np.ravel_multi_index(tuple(idx), self.grid).astype(np.int64)


@dataclass
class _Swap:
    rows: np.ndarray  # rows sent (locals or earlier ghosts)
    shift: np.ndarray  # (3,) m, added to the positions sent
    to_rank: int  # where they went (-1: a local copy)
    from_rank: int  # where this swap's ghosts came from (-1: a local copy)
    first: int  # first ghost row filled
    count: int  # ghosts received


class MPIComm:
    """Ghost communication between the subdomains of ``decomposition`` over the
    communicator ``comm`` (mpi4py); borders/forward/reverse as comm.SerialComm (its
    snapshot/restore are not here yet), plus exchange. ``bytes_sent`` counts the payload
    of the border, forward, reverse and exchange messages (tests read it)."""

    def __init__(self, decomposition: Decomposition, comm) -> None:
        self.dec = decomposition
        self.comm = comm
        self.swaps: list[_Swap] = []
        self.with_velocity = True  # contact damping needs ghost velocities
        self.bytes_sent = {"border": 0, "forward": 0, "reverse": 0, "exchange": 0}

    def _sendrecv(self, buf: np.ndarray, to_rank: int, from_rank: int, width: int, kind: str) -> np.ndarray:
        """Send ``buf`` (k, width) doubles to ``to_rank`` and receive one from
        ``from_rank``; a rank of -1 means no message that way."""
        from mpi4py import MPI

        count = np.array([len(buf) if to_rank >= 0 else 0], dtype=np.int64)
        incoming = np.zeros(1, dtype=np.int64)
        self.comm.Sendrecv(count, dest=to_rank if to_rank >= 0 else MPI.PROC_NULL, recvbuf=incoming,
                           source=from_rank if from_rank >= 0 else MPI.PROC_NULL)  # fmt: skip
        recv = np.empty((int(incoming[0]) if from_rank >= 0 else 0, width))
        send = np.ascontiguousarray(buf, dtype=np.float64) if to_rank >= 0 else np.empty((0, width))
        self.comm.Sendrecv(send, dest=to_rank if to_rank >= 0 else MPI.PROC_NULL, recvbuf=recv,
                           source=from_rank if from_rank >= 0 else MPI.PROC_NULL)  # fmt: skip
        self.bytes_sent[kind] += send.nbytes
        return recv

    def borders(self, store, cutoff: float) -> None:
        """Rebuild all ghosts: the rows within ``cutoff`` (m) of each subdomain face go to
        the neighbour across it (see the module docstring)."""
        store.clear_ghosts()
        self.swaps = []
        dec = self.dec
        for axis in range(3):
            # the same value on every rank (edges differ by ulps), so all ranks agree to raise
            sub_len = dec.length[axis] / dec.grid[axis]
            if cutoff > sub_len * (1.0 + 1e-12) and (dec.grid[axis] > 1 or dec.periodic[axis]):
                raise ValueError(f"subdomain length along {'xyz'[axis]} = {sub_len:g} m is shorter than the ghost "
                                 f"cut-off {cutoff:g} m: use fewer processes along {'xyz'[axis]}")  # fmt: skip
            # rows selected before this axis's messages arrive (ghosts of earlier axes included)
            x = store.array("x", ghosts=True)[:, axis].copy()
            for direction in (-1, 1):
                to_rank, shift_value = dec.neighbor(axis, direction)
                from_rank, _ = dec.neighbor(axis, -direction)
                if direction < 0:
                    rows = np.flatnonzero(x < dec.sub_lo[axis] + cutoff)
                else:
                    rows = np.flatnonzero(x >= dec.sub_hi[axis] - cutoff)
                shift = np.zeros(3)
                shift[axis] = shift_value
                if to_rank == dec.rank and from_rank == dec.rank:  # one subdomain along a periodic axis
                    to_rank = from_rank = -2
                if to_rank == -2:
                    buf = store.pack_border(rows, shift) if len(rows) else np.empty((0, 0))
                else:
                    width = store.pack_border(np.empty(0, dtype=np.int64)).shape[1]
                    send_rows = rows if to_rank >= 0 else np.empty(0, dtype=np.int64)
                    buf = self._sendrecv(store.pack_border(send_rows, shift), to_rank, from_rank, width, "border")
                    rows = send_rows
                first = store.n_total
                if len(buf):
                    store.unpack_border(buf)
                self.swaps.append(_Swap(rows, shift, to_rank, from_rank, first, len(buf)))

    def forward(self, store) -> None:
        """Refresh ghosts: 7 doubles per ghost (x + shift, q), 13 with velocities."""
        width = 13 if self.with_velocity else 7
        for sw in self.swaps:
            buf = store.pack_forward(sw.rows, sw.shift, with_velocity=self.with_velocity)
            if sw.to_rank != -2:
                buf = self._sendrecv(buf, sw.to_rank, sw.from_rank, width, "forward")
            if len(buf):
                store.unpack_forward(sw.first, buf)

    def reverse(self, store) -> None:
        """Add ghost forces and torques (6 doubles each) into their sources, then zero them."""
        f, torque = store.full("f"), store.full("torque")
        for sw in reversed(self.swaps):
            ghost_rows = np.arange(sw.first, sw.first + sw.count)
            buf = store.pack_reverse(ghost_rows)
            if sw.to_rank != -2:  # back to where the ghosts came from; ours come back from where we sent
                buf = self._sendrecv(buf, sw.from_rank, sw.to_rank, 6, "reverse")
            if len(buf):
                store.unpack_reverse(sw.rows, buf)
            f[ghost_rows] = 0.0
            torque[ghost_rows] = 0.0

    def exchange(self, store) -> np.ndarray:
        """Migrate the local particles outside this subdomain to their neighbours, axis by
        axis; returns the ids that left. Call it before the positions are wrapped into
        the box: a particle that crosses a periodic face to another rank gets its +-L
        there (along an axis with one subdomain the domain's wrap does it, as serially).
        Particles must have moved less than one subdomain since the last exchange."""
        store.clear_ghosts()
        self.swaps = []  # rows are renumbered below: the old swaps no longer apply
        dec = self.dec
        left = []
        for axis in range(3):
            if dec.grid[axis] == 1:
                continue
            x = store.array("x")[:, axis]
            layout = store._layout(tuple(store._schema))
            width = sum(comp for _, _, comp in layout)
            x_column = next(col for name, col, _ in layout if name == "x")
            outgoing = []
            for direction in (-1, 1):
                rows = np.flatnonzero(x < dec.sub_lo[axis]) if direction < 0 else np.flatnonzero(x >= dec.sub_hi[axis])
                to_rank, shift = dec.neighbor(axis, direction)
                if to_rank < 0:
                    rows = np.empty(0, dtype=np.int64)  # beyond a wall face: the domain removes them
                outgoing.append((rows, to_rank, shift))
            packs = []
            for rows, _to_rank, shift in outgoing:
                buf = store.pack_exchange(rows)
                if len(rows):
                    buf[:, x_column + axis] += shift
                packs.append(buf)
            gone = np.concatenate([o[0] for o in outgoing])
            left.append(store.array("id")[gone].copy())
            store.remove(gone)
            for (_, to_rank, _), buf, direction in zip(outgoing, packs, (-1, 1), strict=True):
                from_rank, _ = dec.neighbor(axis, -direction)
                recv = self._sendrecv(buf, to_rank, from_rank, width, "exchange")
                if len(recv):
                    store.unpack_exchange(recv)
        return np.concatenate(left) if left else np.empty(0, dtype=np.int64)
