"""Body forces and user force hooks (contact forces live in sqdem/contact/)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import prange

from ._jit import kernel


@kernel
def _zero_and_add_gravity(n, f, torque, mass, gx, gy, gz):
    """f = m g, torque = 0 for rows [0, n) (start of each force evaluation)."""
    for i in prange(n):
        f[i, 0] = mass[i] * gx
        f[i, 1] = mass[i] * gy
        f[i, 2] = mass[i] * gz
        torque[i, 0] = 0.0
        torque[i, 1] = 0.0
        torque[i, 2] = 0.0


def reset_with_gravity(store, gravity: np.ndarray) -> None:
    """Start a force evaluation: locals get f = m g (N), torque 0; ghosts get zeros."""
    n = store.n_total
    f, torque = store.full("f"), store.full("torque")
    _zero_and_add_gravity(n, store.n_local, f, torque, store.full("mass"), *gravity)
    f[store.n_local : n] = 0.0
    torque[store.n_local : n] = 0.0


#: A user force hook: ``hook(time, ids, positions, velocities, orientations, omega)``
#: returning a force array (n, 3) in N, or a pair (force, torque) with torque in N m (world).
ForceHook = Callable[..., "np.ndarray | tuple[np.ndarray, np.ndarray]"]


class ExternalForce:
    """Calls a vectorised user hook once per step and adds its result to the locals."""

    def __init__(self, hook: ForceHook) -> None:
        if not callable(hook):
            raise ValueError(f"force hook = {hook!r} must be callable")
        self.hook = hook

    def apply(self, store, time: float) -> None:
        n = store.n_local
        result = self.hook(time, store.array("id"), store.array("x"), store.array("v"), store.array("q"),
                           store.array("omega"))  # fmt: skip
        force, torque = result if isinstance(result, tuple) else (result, None)
        for name, value in (("force", force), ("torque", torque)):
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape not in ((n, 3), (3,)):
                raise ValueError(f"force hook returned {name} of shape {arr.shape}; expected ({n}, 3) or (3,)")
            store.array("f" if name == "force" else "torque")[...] += arr
