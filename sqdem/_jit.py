"""Numba helpers: one kernel source, a serial and a threaded compiled variant; and
specialised copies of a kernel source with other jitted functions bound into it.

Threads pay from a few hundred rows (a parallel launch costs 1-2 µs, measured),
so each per-particle kernel is compiled twice from the same Python source and the
variant is picked by the particle count. ``prange`` is a plain ``range`` in the serial
variant.

A kernel generic over a jitted function (a contact law) is specialised by copying its
source function with that function bound as a global under a distinct qualified name:
Numba compiles the call inline and caches each copy on disk under its own name (passing
the function as an argument, or closing over it, was measured to recompile at every
start: dispatcher types do not key Numba's cache).
"""

from __future__ import annotations

import types

from numba import njit

#: Below this many rows a kernel runs single-threaded.
PARALLEL_THRESHOLD = 256


def _copy(func, tag: str, **bound):
    """A copy of ``func`` named ``<name>_<tag>``; with ``bound``, its globals are a copy of
    func's (taken now: make specialised copies once the module is loaded) updated with them,
    else func's own (later definitions in the module stay visible)."""
    namespace = func.__globals__
    if bound:
        namespace = dict(namespace)
        namespace.update(bound)
    twin = types.FunctionType(func.__code__, namespace, f"{func.__name__}_{tag}", func.__defaults__,
                              func.__closure__)  # fmt: skip
    twin.__qualname__ = f"{func.__qualname__}_{tag}"
    twin.__doc__ = func.__doc__
    return twin


def specialise(func, tag: str, inline: str = "never", **bound):
    """``func`` compiled with the jitted functions ``bound`` (name=function) in place of the
    globals of those names; ``tag`` names the copy (one on-disk cache entry per tag)."""
    return njit(cache=True, error_model="numpy", inline=inline)(_copy(func, tag, **bound))


class Kernel:
    """A per-row kernel with serial and parallel variants; call ``k(n, *args)``. With
    ``tag`` and ``bound`` it is a specialised copy (see specialise)."""

    def __init__(self, func, tag: str = "", **bound) -> None:
        source = _copy(func, tag, **bound) if tag else func
        self.serial = njit(cache=True, error_model="numpy")(source)
        # a distinct function object (and qualname) so the two variants get separate
        # on-disk cache entries
        twin = _copy(source, "parallel")
        self.parallel = njit(cache=True, error_model="numpy", parallel=True)(twin)
        self.__doc__ = func.__doc__
        self.__name__ = func.__name__

    def __call__(self, n: int, *args):
        return (self.parallel if n >= PARALLEL_THRESHOLD else self.serial)(*args)


def kernel(func) -> Kernel:
    """Decorator: see :class:`Kernel`."""
    return Kernel(func)
