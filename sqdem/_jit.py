"""Numba helpers: one kernel source, a serial and a threaded compiled variant.

Threads pay from a few hundred rows (a parallel launch costs 1-2 µs, measured),
so each per-particle kernel is compiled twice from the same Python source and the
variant is picked by the particle count. ``prange`` is a plain ``range`` in the serial
variant.
"""

from __future__ import annotations

import types

from numba import njit

#: Below this many rows a kernel runs single-threaded.
PARALLEL_THRESHOLD = 256


class Kernel:
    """A per-row kernel with serial and parallel variants; call ``k(n, *args)``."""

    def __init__(self, func) -> None:
        self.serial = njit(cache=True, error_model="numpy")(func)
        # a distinct function object (and qualname) so the two variants get separate
        # on-disk cache entries
        twin = types.FunctionType(
            func.__code__, func.__globals__, func.__name__ + "_parallel", func.__defaults__, func.__closure__
        )
        twin.__qualname__ = func.__qualname__ + "_parallel"
        self.parallel = njit(cache=True, error_model="numpy", parallel=True)(twin)
        self.__doc__ = func.__doc__
        self.__name__ = func.__name__

    def __call__(self, n: int, *args):
        return (self.parallel if n >= PARALLEL_THRESHOLD else self.serial)(*args)


def kernel(func) -> Kernel:
    """Decorator: see :class:`Kernel`."""
    return Kernel(func)
