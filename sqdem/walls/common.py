"""What the wall kinds share: input validation."""

from __future__ import annotations

import numpy as np


def vector3(owner: str, name: str, value) -> np.ndarray:
    """``value`` as a finite 3-vector, else a ValueError naming ``owner`` (wall, cylinder, mesh) and ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner} {name} = {np.asarray(value).tolist()!r} must be a finite 3-vector")
    return arr
