"""Simulation box: bounds, periodic images (x -> x + δr), particles that leave the box."""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._jit import kernel


@kernel
def _wrap_and_flag(n, x, lo, length, periodic, outside):
    """Wrap periodic coordinates into [lo, lo + L); flag rows outside on open axes.
    Returns the number of flagged rows."""
    count = 0
    for i in prange(n):
        out = False
        for d in range(3):
            if periodic[d]:
                s = (x[i, d] - lo[d]) / length[d]
                if s < 0.0 or s >= 1.0:
                    x[i, d] -= math.floor(s) * length[d]
                    # round-off at the faces: x + L can round up to hi, x - L below lo
                    if x[i, d] >= lo[d] + length[d] or x[i, d] < lo[d]:
                        x[i, d] = lo[d]
            elif x[i, d] < lo[d] or x[i, d] > lo[d] + length[d]:
                out = True
        outside[i] = out
        if out:
            count += 1
    return count


def wrap_periodic(values: np.ndarray, lo: float, length: float) -> np.ndarray:
    """Coordinates (m) wrapped into [lo, lo + length): the arithmetic of the domain's wrap
    (Domain.enforce), bit for bit, so that an MPI migrant crossing a periodic face gets
    what the serial wrap would give it."""
    out = values - np.floor((values - lo) / length) * length
    return np.where((out >= lo + length) | (out < lo), lo, out)


class Domain:
    """Axis-aligned box [lo, hi] (m) with per-axis periodicity."""

    def __init__(self, lo, hi, periodic=(False, False, False)) -> None:
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"box = ({lo.tolist()}, {hi.tolist()}) must be two finite 3-vectors (m)")
        if np.any(hi <= lo):
            axis = "xyz"[int(np.argmax(hi <= lo))]
            raise ValueError(f"box = ({lo.tolist()}, {hi.tolist()}): upper bound must exceed lower bound along {axis}")
        per = tuple(bool(p) for p in periodic)
        if len(per) != 3:
            raise ValueError(f"periodic = {periodic!r} must have 3 entries (x, y, z)")
        self.lo, self.hi = lo, hi
        self.length = hi - lo
        self.periodic = np.array(per)

    def minimum_image(self, dx: np.ndarray) -> np.ndarray:
        """Apply the minimum-image convention to displacement vectors (..., 3), m."""
        dx = np.array(dx, dtype=float)
        for d in range(3):
            if self.periodic[d]:
                dx[..., d] -= self.length[d] * np.round(dx[..., d] / self.length[d])
        return dx

    def wrapped(self, x: np.ndarray) -> np.ndarray:
        """A copy of positions (n, 3) m with the periodic coordinates wrapped into the box
        (the same arithmetic as :meth:`enforce`)."""
        x = np.array(x, dtype=float, order="C").reshape(-1, 3)
        _wrap_and_flag(len(x), len(x), x, self.lo, self.length, self.periodic, np.empty(len(x), dtype=np.bool_))
        return x

    def enforce(self, store) -> np.ndarray:
        """Wrap periodic coordinates of local particles into the box; return the local
        indices of particles outside it along a non-periodic axis."""
        n = store.n_local
        outside = np.empty(n, dtype=np.bool_)
        count = _wrap_and_flag(n, n, store.full("x"), self.lo, self.length, self.periodic, outside)
        return np.flatnonzero(outside) if count else np.empty(0, dtype=np.int64)
