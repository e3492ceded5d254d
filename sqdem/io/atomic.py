"""Atomic file writes: write beside the target, then rename over it.

A rename within one file system is atomic on POSIX, so a reader (or a run resumed after a
crash) sees either the old file or the new one, never a torn one. ``durable=True`` also
flushes the data and the rename to disk (checkpoints); a crash mid-write leaves only the
temporary file, which its owner ignores.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_file"]


@contextmanager
def atomic_path(path: str | os.PathLike, tmp: str | os.PathLike | None = None,
                durable: bool = False) -> Iterator[Path]:  # fmt: skip
    """Yield a temporary path (default ``path + ".tmp"``) to write; when the block ends
    normally it replaces ``path``, when it raises the temporary file is removed."""
    path = Path(path)
    tmp = Path(tmp) if tmp is not None else path.with_name(path.name + ".tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    if durable:
        try:  # make the rename itself durable
            fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError:  # pragma: no cover - file systems without directory fsync
            pass


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb", durable: bool = False):
    """Open a temporary file for writing in ``mode``; see :func:`atomic_path`."""
    with atomic_path(path, durable=durable) as tmp, open(tmp, mode) as fh:
        yield fh
