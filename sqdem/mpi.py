"""MPI runs through mpi4py: the processor grid, the MPI transport, and what makes an
error on one rank stop them all.

The box is cut into a grid of ``px x py x pz`` subdomains, one per rank
(:func:`processor_grid` picks the grid of least subdomain surface, which is what the
ghost traffic scales with); each rank owns the particles whose centres lie in its
subdomain. Ghosts and migration are sqdem.comm's, the same code as in one process
(DESIGN.md §4): :func:`make_comm` gives a ``comm.GhostComm`` over the rank's
``comm.Decomposition`` with an :class:`MPITransport`, which carries the packs of the swaps
whose partner is another rank (a rank that is its own neighbour, one subdomain along a
periodic axis, copies locally, as one process does) and does the collectives.
``Simulation`` drives it (per-rank insertion, migration of contact histories,
rebalancing, output per rank): see docs/algorithms.md.
"""

from __future__ import annotations

import logging
import os
import sys
import time

import numpy as np

from .comm import MESSAGE_KINDS, NO_RANK, Decomposition, GhostComm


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
    """The communication layer of a simulation over ``domain``, a comm.GhostComm: in one
    process (or over a communicator of one) the 1 x 1 x 1 decomposition with the local
    transport, else the rank's subdomain of ``grid`` (px, py, pz) (default
    :func:`processor_grid`) with an :class:`MPITransport` over ``comm`` (an mpi4py
    communicator; default MPI.COMM_WORLD when the script runs under ``mpiexec -n P``, P > 1)."""
    if comm is None:
        if launched_processes() <= 1:
            if grid is not None and tuple(int(g) for g in grid) != (1, 1, 1):
                raise ValueError(f"processor_grid = {tuple(grid)!r} needs {int(np.prod(grid))} MPI processes; this "
                                 "is one process (run it under mpiexec -n P)")  # fmt: skip
            return GhostComm.local(domain)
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
        return GhostComm.local(domain)
    if not getattr(sys.excepthook, "sqdem", False):  # an exception on one rank must not hang the others
        sys.excepthook = _abort_on_uncaught(sys.excepthook)
    if comm.Get_rank() > 0:
        log = logging.getLogger("sqdem")
        if not any(isinstance(f, _RankZeroOnly) for f in log.filters):
            log.addFilter(_RankZeroOnly())
    return GhostComm(Decomposition(domain.lo, domain.hi, domain.periodic, grid, comm.Get_rank()), MPITransport(comm))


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


class MPITransport:
    """The messages of the swaps whose partner is another rank, and the collectives, over
    the mpi4py communicator ``comm``. ``bytes_sent`` counts the payload of the border,
    forward, reverse and exchange messages (tests and the benchmark read it)."""

    def __init__(self, comm) -> None:
        self.comm = comm
        self.rank, self.size = int(comm.Get_rank()), int(comm.Get_size())
        self.bytes_sent = dict.fromkeys(MESSAGE_KINDS, 0)

    def sendrecv(self, buf: np.ndarray, to_rank: int, from_rank: int, width: int, kind: str,
                 recv_rows: int | None = None) -> np.ndarray:  # fmt: skip
        """Send ``buf`` (k, width) doubles to ``to_rank`` and receive one from
        ``from_rank``; NO_RANK means no message that way. The row count travels first
        unless the receiver knows it (``recv_rows``: forward and reverse, fixed by the swaps)."""
        from mpi4py import MPI

        dest = to_rank if to_rank != NO_RANK else MPI.PROC_NULL
        source = from_rank if from_rank != NO_RANK else MPI.PROC_NULL
        if recv_rows is None:
            count = np.array([len(buf) if to_rank != NO_RANK else 0], dtype=np.int64)
            incoming = np.zeros(1, dtype=np.int64)
            self.comm.Sendrecv(count, dest=dest, recvbuf=incoming, source=source)
            recv_rows = int(incoming[0])
        if to_rank == NO_RANK and from_rank == NO_RANK:
            return np.empty((0, width))  # a wall face on both sides: nothing to do
        recv = np.empty((recv_rows if from_rank != NO_RANK else 0, width))
        send = np.ascontiguousarray(buf, dtype=np.float64) if to_rank != NO_RANK else np.empty((0, width))
        self.comm.Sendrecv(send, dest=dest, recvbuf=recv, source=source)
        self.bytes_sent[kind] += send.nbytes
        return recv

    def _allreduce(self, value, op):
        if isinstance(value, np.ndarray):  # element-wise, through the buffer interface
            out = np.empty_like(value)
            self.comm.Allreduce(np.ascontiguousarray(value), out, op=op)
            return out
        return self.comm.allreduce(value, op=op)

    def sum(self, value):
        from mpi4py import MPI

        return self._allreduce(value, MPI.SUM)

    def max(self, value):
        from mpi4py import MPI

        return self._allreduce(value, MPI.MAX)

    def any(self, flag) -> bool:
        from mpi4py import MPI

        return bool(self.comm.allreduce(bool(flag), op=MPI.LOR))

    def allgather(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {name: self._allgatherv(a) for name, a in arrays.items()}

    def _allgatherv(self, a: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(a)
        row = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        counts = np.array(self.comm.allgather(a.shape[0] * row), dtype=np.int64)
        out = np.empty((int(counts.sum()) // max(row, 1), *a.shape[1:]), dtype=a.dtype)
        self.comm.Allgatherv(a, (out, counts))
        return out

    def counts(self, n_local: int) -> np.ndarray:
        return np.array(self.comm.allgather(int(n_local)), dtype=np.int64)

    def gather_by_id(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        rows = self.allgather(rows)
        order = np.argsort(rows["ids"], kind="stable")
        return {k: v[order] for k, v in rows.items()}

    def gather_ids(self, ids: np.ndarray) -> np.ndarray:
        if not self.sum(len(ids)):  # nobody has any: no gather
            return ids
        return np.sort(self.allgather({"ids": ids})["ids"])
