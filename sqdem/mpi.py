"""MPI spatial domain decomposition through mpi4py.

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
length (ghosts come from the nearest neighbours only). ``Simulation`` drives it
(per-rank insertion, migration of contact histories, collectives, rebalancing, output
per rank): see docs/algorithms.md.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from .comm import SerialComm
from .domain import wrap_periodic


def _launched(what: str, default: int) -> int:
    """``what`` ("RANK" or "SIZE") as mpiexec (MPICH / Hydra, Open MPI, PMIx) put it in the
    environment, read without importing mpi4py (which would initialise MPI)."""
    for prefix in ("PMI_", "OMPI_COMM_WORLD_", "PMIX_"):
        value = os.environ.get(prefix + what, "")
        if value.isdigit():
            return int(value)
    return default


def launched_rank() -> int:
    """This process's rank as mpiexec gave it (0 outside mpiexec)."""
    return _launched("RANK", 0)


def launched_processes() -> int:
    """The number of processes mpiexec started (1 outside mpiexec)."""
    return _launched("SIZE", 1)


class _RankZeroOnly(logging.Filter):
    """On ranks other than 0, pass errors only (every rank runs the same script: their
    warnings and progress would repeat rank 0's; the thermo sums every rank's counts)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def fail_everywhere(message: str, status: int) -> None:
    """Under MPI, once the processes communicate, an error on some ranks would leave the
    others waiting forever in their next collective: abort them all (MPI_Abort with
    ``status``; a rank other than 0 first says what it met, after a moment, in case rank
    0, which has printed it already, was meeting it too). Before any communication (input
    errors, which every rank meets alike) and outside MPI: nothing."""
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is None or not mpi.Is_initialized() or mpi.Is_finalized() or mpi.COMM_WORLD.Get_size() == 1:
        return
    if mpi.COMM_WORLD.Get_rank() > 0:
        time.sleep(2.0)
        print(f"{message} (rank {mpi.COMM_WORLD.Get_rank()})", file=sys.stderr, flush=True)
    mpi.COMM_WORLD.Abort(status)


def _abort_on_uncaught(hook):
    """sys.excepthook for MPI runs: the traceback, then every rank stops (see fail_everywhere)."""

    def excepthook(kind, value, traceback):
        hook(kind, value, traceback)
        sys.stderr.flush()
        fail_everywhere(f"sqdem: {kind.__name__} on this rank", 1)

    excepthook.sqdem = True
    return excepthook


def make_comm(domain, comm=None, grid=None):
    """The communication layer of a simulation over ``domain``: comm.SerialComm in one
    process, else an :class:`MPIComm` over ``comm`` (an mpi4py communicator; default
    MPI.COMM_WORLD when the script runs under ``mpiexec -n P`` with P > 1) on ``grid``
    (px, py, pz) subdomains (default :func:`processor_grid`)."""
    if comm is None:
        if launched_processes() <= 1:
            if grid is not None and tuple(int(g) for g in grid) != (1, 1, 1):
                raise ValueError(f"processor_grid = {tuple(grid)!r} needs {int(np.prod(grid))} MPI processes; this "
                                 "is one process (run it under mpiexec -n P)")  # fmt: skip
            return SerialComm(domain)
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    size = comm.Get_size()
    if grid is None:
        grid = processor_grid(domain.length, size)
    grid = tuple(int(g) for g in grid)
    if len(grid) != 3 or min(grid) < 1 or int(np.prod(grid)) != size:
        raise ValueError(f"processor_grid = {grid!r} must be three integers >= 1 whose product is the number of MPI "
                         f"processes, {size}")  # fmt: skip
    if size == 1:
        return SerialComm(domain)
    if not getattr(sys.excepthook, "sqdem", False):  # an exception on one rank must not hang the others
        sys.excepthook = _abort_on_uncaught(sys.excepthook)
    if comm.Get_rank() > 0:
        log = logging.getLogger("sqdem")
        if not any(isinstance(f, _RankZeroOnly) for f in log.filters):
            log.addFilter(_RankZeroOnly())
    return MPIComm(Decomposition(domain.lo, domain.hi, domain.periodic, grid, comm.Get_rank()), comm)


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

    def __init__(self, lo, hi, periodic, grid, rank: int, edges=None) -> None:
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.periodic = tuple(bool(p) for p in periodic)
        self.grid = tuple(int(g) for g in grid)
        if len(self.grid) != 3 or min(self.grid) < 1:
            raise ValueError(f"grid = {grid!r} must be three integers >= 1")
        self.rank = int(rank)
        self.coords = np.array(np.unravel_index(self.rank, self.grid))
        self.length = self.hi - self.lo
        if edges is None:  # equal slabs
            edges = [self.lo[d] + self.length[d] * np.arange(self.grid[d] + 1) / self.grid[d] for d in range(3)]
        self.set_edges(edges)

    def set_edges(self, edges) -> None:
        """Slab boundaries (m) along each axis: ``grid[d] + 1`` increasing values from lo to
        hi (the outer two are set to the box's faces exactly)."""
        edges = [np.asarray(e, dtype=float).copy() for e in edges]
        for d, e in enumerate(edges):
            if e.shape != (self.grid[d] + 1,):
                raise ValueError(f"edges along {'xyz'[d]} must have {self.grid[d] + 1} values; got {e.shape}")
            e[0], e[-1] = self.lo[d], self.hi[d]
            if np.any(np.diff(e) <= 0.0):
                raise ValueError(f"edges along {'xyz'[d]} = {e.tolist()} must increase")
        self.edges = edges
        self.sub_lo = np.array([edges[d][self.coords[d]] for d in range(3)])
        self.sub_hi = np.array([edges[d][self.coords[d] + 1] for d in range(3)])

    def too_thin(self, cutoff: float) -> bool:
        """Whether a slab along a cut axis is thinner than ``cutoff`` (m) while equal slabs
        would not be (a rebalancing can then restore the single-hop ghost exchange)."""
        return any(self.grid[d] > 1 and self.min_slab(d) < cutoff <= self.length[d] / self.grid[d] for d in range(3))

    def min_slab(self, axis: int) -> float:
        """The thinnest slab along ``axis`` (m); the same on every rank."""
        return float(np.min(np.diff(self.edges[axis])))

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
    to_rank: int  # where they went (-1: a wall face, nothing sent; -2: a local copy)
    from_rank: int  # where this swap's ghosts came from (as to_rank)
    first: int  # first ghost row filled
    count: int  # ghosts received


class MPIComm:
    """Ghost communication between the subdomains of ``decomposition`` over the
    communicator ``comm`` (mpi4py); borders/forward/reverse as comm.SerialComm, plus
    exchange, rebalance and the collectives. ``bytes_sent`` counts the payload
    of the border, forward, reverse and exchange messages (tests read it)."""

    def __init__(self, decomposition: Decomposition, comm) -> None:
        self.dec = decomposition
        self.comm = comm
        self.swaps: list[_Swap] = []
        self.with_velocity = True  # contact damping needs ghost velocities
        self.bytes_sent = {"border": 0, "forward": 0, "reverse": 0, "exchange": 0}

    def _sendrecv(self, buf: np.ndarray, to_rank: int, from_rank: int, width: int, kind: str,
                  recv_rows: int | None = None) -> np.ndarray:  # fmt: skip
        """Send ``buf`` (k, width) doubles to ``to_rank`` and receive one from
        ``from_rank``; a rank of -1 means no message that way. The row count travels first
        unless the receiver knows it (``recv_rows``: forward and reverse, fixed by the swaps)."""
        from mpi4py import MPI

        if recv_rows is None:
            count = np.array([len(buf) if to_rank >= 0 else 0], dtype=np.int64)
            incoming = np.zeros(1, dtype=np.int64)
            self.comm.Sendrecv(count, dest=to_rank if to_rank >= 0 else MPI.PROC_NULL, recvbuf=incoming,
                               source=from_rank if from_rank >= 0 else MPI.PROC_NULL)  # fmt: skip
            recv_rows = int(incoming[0])
        if to_rank < 0 and from_rank < 0:
            return np.empty((0, width))  # a wall face on both sides: nothing to do
        recv = np.empty((recv_rows if from_rank >= 0 else 0, width))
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
            sub_len = dec.min_slab(axis)
            if dec.grid[axis] == 1 and dec.periodic[axis] and 2.0 * cutoff > sub_len * (1.0 + 1e-12):
                raise ValueError(
                    f"box length along {'xyz'[axis]} = {sub_len:g} m is too short for a periodic axis: it must be at "
                    f"least twice the neighbour cut-off (largest bounding diameter + skin = {cutoff:g} m)"
                )
            if cutoff > sub_len * (1.0 + 1e-12) and dec.grid[axis] > 1:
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
                buf = self._sendrecv(buf, sw.to_rank, sw.from_rank, width, "forward", recv_rows=sw.count)
            if len(buf):
                store.unpack_forward(sw.first, buf)

    def reverse(self, store) -> None:
        """Add ghost forces and torques (6 doubles each) into their sources, then zero them."""
        f, torque = store.full("f"), store.full("torque")
        for sw in reversed(self.swaps):
            ghost_rows = np.arange(sw.first, sw.first + sw.count)
            buf = store.pack_reverse(ghost_rows)
            if sw.to_rank != -2:  # back to where the ghosts came from; ours come back from where we sent
                buf = self._sendrecv(buf, sw.from_rank, sw.to_rank, 6, "reverse", recv_rows=len(sw.rows))
            if len(buf):
                store.unpack_reverse(sw.rows, buf)
            f[ghost_rows] = 0.0
            torque[ghost_rows] = 0.0

    def exchange(self, store, tables=()) -> list[tuple[np.ndarray, np.ndarray]]:
        """Migrate the local particles outside this subdomain to the ranks that own them,
        with every field, hop by hop along x, then y, then z (repeated while any particle
        is still more than one subdomain away, as after a rebalancing).

        ``tables`` are per-particle rows that travel with their particle: pairs of (keys
        int64 (k,), rows float64 (k, w)); a row goes with the particle whose id is
        ``key >> 32`` (contact histories keyed by ``(lower id << 32) | other``). Returns the
        tables after migration (rows kept, then rows received).

        Call it before the positions are wrapped into the box: a particle that crosses a
        periodic face to another rank gets its +-L there (along an axis with one subdomain
        the domain's wrap does it, as serially)."""
        store.clear_ghosts()
        self.swaps = []  # rows are renumbered below: the old swaps no longer apply
        dec = self.dec
        tables = [(np.asarray(k, dtype=np.int64), np.asarray(r, dtype=np.float64)) for k, r in tables]
        layout = store._layout(tuple(store._schema))
        width = sum(comp for _, _, comp in layout)
        x_column = next(col for name, col, _ in layout if name == "x")
        for axis in range(3):
            if dec.grid[axis] == 1:
                continue
            while True:
                x = store.array("x")[:, axis]
                moving = []
                for rows, direction in ((np.flatnonzero(x < dec.sub_lo[axis]), -1),
                                        (np.flatnonzero(x >= dec.sub_hi[axis]), 1)):  # fmt: skip
                    to_rank, shift = dec.neighbor(axis, direction)
                    # beyond a wall face nothing is sent: the domain removes them as lost
                    moving.append((rows if to_rank >= 0 else rows[:0], to_rank, shift, direction))
                if not self.any(len(moving[0][0]) + len(moving[1][0])):
                    break
                ids = store.array("id")
                outgoing = []
                for rows, to_rank, shift, direction in moving:
                    buf = store.pack_exchange(rows)
                    if shift:  # across a periodic face: +-L, as the serial wrap does it (never onto a face)
                        col = x_column + axis
                        buf[:, col] = wrap_periodic(buf[:, col], dec.lo[axis], dec.length[axis])
                    attached = []
                    for keys, data in tables:
                        go = np.isin(keys >> 32, ids[rows])
                        attached.append(np.column_stack([keys[go].view(np.float64), data[go]]))
                    outgoing.append((rows, to_rank, direction, buf, attached))
                gone = np.concatenate([o[0] for o in outgoing])
                if len(gone):
                    for t, (keys, data) in enumerate(tables):
                        stay = ~np.isin(keys >> 32, ids[gone])
                        tables[t] = (keys[stay], data[stay])
                    store.remove(gone)
                for _, to_rank, direction, buf, attached in outgoing:
                    from_rank, _ = dec.neighbor(axis, -direction)
                    recv = self._sendrecv(buf, to_rank, from_rank, width, "exchange")
                    if len(recv):
                        store.unpack_exchange(recv)
                    for t, rows in enumerate(attached):
                        got = self._sendrecv(rows, to_rank, from_rank, rows.shape[1], "exchange")
                        if len(got):
                            keys, data = tables[t]
                            tables[t] = (np.concatenate([keys, np.ascontiguousarray(got[:, 0]).view(np.int64)]),
                                         np.concatenate([data, got[:, 1:]]))  # fmt: skip
        return tables

    def rebalance(self, store, min_width: float, bins: int = 4096) -> bool:
        """Move the slab boundaries along each cut axis to the quantiles of the particles'
        coordinates (so that every slab holds an equal share; a 3-d grid of independently
        balanced slabs), keeping every slab at least ``min_width`` (m) wide (the ghost
        cut-off). Collective; the particles then migrate at the next :meth:`exchange`.
        Returns whether any boundary moved."""
        from mpi4py import MPI

        dec = self.dec
        x = store.array("x")
        edges = [e.copy() for e in dec.edges]
        for d in range(3):
            p = dec.grid[d]
            if p == 1:
                continue
            lo, hi = dec.lo[d], dec.hi[d]
            counts = np.histogram(np.clip(x[:, d], lo, hi), bins=bins, range=(lo, hi))[0].astype(np.int64)
            self.comm.Allreduce(MPI.IN_PLACE, counts, op=MPI.SUM)
            if hi - lo < p * min_width or counts.sum() == 0:
                continue  # no room to move them: keep the slabs
            cumulative = np.concatenate([[0], np.cumsum(counts)]).astype(float)
            grid_x = np.linspace(lo, hi, bins + 1)
            keep = np.concatenate([[True], np.diff(cumulative) > 0])  # np.interp wants increasing abscissae
            e = np.interp(cumulative[-1] * np.arange(p + 1) / p, cumulative[keep], grid_x[keep])
            e[0], e[-1] = lo, hi
            for k in range(1, p):  # at least min_width apart: push up, then pull down from the top
                e[k] = max(e[k], e[k - 1] + min_width)
            for k in range(p - 1, 0, -1):
                e[k] = min(e[k], e[k + 1] - min_width)
            edges[d] = e
        moved = any(not np.array_equal(a, b) for a, b in zip(edges, dec.edges, strict=True))
        dec.set_edges(edges)
        return moved

    def snapshot(self) -> dict[str, np.ndarray]:
        """No swaps: an MPI checkpoint holds no ghosts (Simulation.snapshot)."""
        return {"sizes": np.empty(0, dtype=np.int64), "first": np.empty(0, dtype=np.int64),
                "rows": np.empty(0, dtype=np.int64), "shift": np.empty((0, 3))}  # fmt: skip

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self.swaps = []  # rebuilt by the first re-neighbouring

    def too_thin(self, cutoff: float) -> bool:
        return self.dec.too_thin(cutoff)

    # -- collectives (SerialComm has the one-rank versions) ------------------------------------
    @property
    def rank(self) -> int:
        return self.dec.rank

    @property
    def size(self) -> int:
        return int(np.prod(self.dec.grid))

    def owns(self, x: np.ndarray) -> np.ndarray:
        """Whether this rank owns each position (n, 3) m (wrapped into periodic boxes)."""
        return self.dec.owner(x) == self.dec.rank

    def _allreduce(self, value, op):
        if isinstance(value, np.ndarray):  # element-wise, through the buffer interface
            out = np.empty_like(value)
            self.comm.Allreduce(np.ascontiguousarray(value), out, op=op)
            return out
        return self.comm.allreduce(value, op=op)

    def sum(self, value):
        """The sum over ranks of a number or (element-wise) an array."""
        from mpi4py import MPI

        return self._allreduce(value, MPI.SUM)

    def max(self, value):
        """The maximum over ranks of a number or (element-wise) an array."""
        from mpi4py import MPI

        return self._allreduce(value, MPI.MAX)

    def any(self, flag) -> bool:
        from mpi4py import MPI

        return bool(self.comm.allreduce(bool(flag), op=MPI.LOR))

    def allgather(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every rank's rows of each array, concatenated in rank order, on every rank."""
        return {name: self._allgatherv(a) for name, a in arrays.items()}

    def _allgatherv(self, a: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(a)
        row = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        counts = np.array(self.comm.allgather(a.shape[0] * row), dtype=np.int64)
        out = np.empty((int(counts.sum()) // max(row, 1), *a.shape[1:]), dtype=a.dtype)
        self.comm.Allgatherv(a, (out, counts))
        return out

    def counts(self, n_local: int) -> np.ndarray:
        """Every rank's local particle count."""
        return np.array(self.comm.allgather(int(n_local)), dtype=np.int64)
