"""Walls: rigid plane walls, infinite or bounded, moving at constant velocity.

A plane wall is a point p (m, at t = 0), a unit normal n pointing into the particles'
side, a material and a velocity u (m/s): at time t it is the plane through p + u t. A
particle touches it where its support point in -n lies behind the plane (sqdem.contact.
detect.plane_contact); the overlap is that depth. A *bounded* wall acts only where the
contact point lies inside an axis-aligned world box (m, at t = 0, moving with the wall),
for example the four pieces of a floor around a hopper's outlet. Its rim is not a contact
of its own: a particle whose contact point passes the bound stops feeling the wall (use a
triangle mesh, where the rim is made of edges, when that matters).

Contact state (tangential spring, held radius) is carried from step to step by the key
(particle id, wall index).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contact import models
from .contact.detect import detect_planes
from .contact.history import match_keys

__all__ = ["PlaneWall", "WallSet"]

_NO_WALL_CONTACTS: dict[str, np.ndarray] = {
    "ids": np.empty(0, dtype=np.int64), "rows": np.empty(0, dtype=np.int64), "walls": np.empty(0, dtype=np.int64),
    "overlap": np.empty(0), "normal": np.empty((0, 3)), "point": np.empty((0, 3)), "force": np.empty(0),
}  # fmt: skip


def _vector(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"wall {name} = {np.asarray(value).tolist()!r} must be a finite 3-vector")
    return arr


@dataclass(frozen=True)
class PlaneWall:
    """A plane wall; see the module docstring. ``bounds`` = (lo, hi) world box (m) at
    t = 0, or None for an infinite plane."""

    point: np.ndarray
    normal: np.ndarray
    material: int
    velocity: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def make(cls, point, normal, material: int, velocity=(0.0, 0.0, 0.0), bounds=None) -> PlaneWall:
        """Validated wall: finite 3-vectors, a non-zero normal (normalised), bounds a pair
        of 3-vectors with lo <= hi (an axis may be unbounded: -inf/inf)."""
        p, n, u = _vector("point", point), _vector("normal", normal), _vector("velocity", velocity)
        if not np.linalg.norm(n) > 0.0:
            raise ValueError("wall normal = [0.0, 0.0, 0.0] must be non-zero")
        box = None
        if bounds is not None:
            try:
                lo, hi = (np.asarray(b, dtype=float) for b in bounds)
            except (TypeError, ValueError):
                raise ValueError(f"wall bounds = {bounds!r} must be ((x0, y0, z0), (x1, y1, z1))") from None
            if lo.shape != (3,) or hi.shape != (3,) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
                raise ValueError(f"wall bounds = {bounds!r} must be ((x0, y0, z0), (x1, y1, z1)) with x0 <= x1, ...")
            box = (lo, hi)
        return cls(p, n / np.linalg.norm(n), int(material), u, box)


class WallSet:
    """The plane walls of a simulation and their contacts' state between steps."""

    def __init__(self) -> None:
        self.walls: list[PlaneWall] = []
        self._keys = np.empty(0, dtype=np.int64)  # (particle id << 32) | wall, of last step's contacts
        self._state = np.empty((0, 4))  # per contact: tangential spring (m), held radius (m)
        self.contacts: dict[str, np.ndarray] = _NO_WALL_CONTACTS
        # detection output, reused from step to step: particle rows, walls, records
        self._buffers = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 7)))

    def __len__(self) -> int:
        return len(self.walls)

    def add(self, wall: PlaneWall) -> int:
        self.walls.append(wall)
        return len(self.walls) - 1

    def apply(self, store, time: float, common: tuple, law: tuple, spring_dt: float, step: int) -> tuple[int, int]:
        """Detect the wall contacts of the local particles at ``time`` (s) and add their
        forces and torques to the store. ``common`` and ``law`` are the per-particle arrays
        and the contact law's tables of models.apply_wall_forces; ``step`` staggers the radius
        checks (models._radius_due). Returns (contacts,
        held radii refreshed)."""
        n, m = store.n_local, len(self.walls)
        planes = np.array([np.concatenate([w.point + w.velocity * time, w.normal]) for w in self.walls])
        velocity = np.array([w.velocity for w in self.walls])
        wall_material = np.array([w.material for w in self.walls], dtype=np.int32)
        rows = (store.full("x"), store.full("q"), store.full("semi_axes"), store.full("blockiness"))
        count = detect_planes(n, *rows, planes, *self._buffers)
        if count > len(self._buffers[0]):  # more contacts than ever: grow the buffers, detect again
            m_new = int(1.25 * count) + 64
            self._buffers = (np.empty(m_new, dtype=np.int64), np.empty(m_new, dtype=np.int64), np.empty((m_new, 7)))
            detect_planes(n, *rows, planes, *self._buffers)
        particle, wall, record = (b[:count].copy() for b in self._buffers)
        bounded = [w for w, wl in enumerate(self.walls) if wl.bounds is not None]
        if bounded and len(particle):
            lo = np.full((m, 3), -np.inf)
            hi = np.full((m, 3), np.inf)
            for w in bounded:
                shift = self.walls[w].velocity * time
                lo[w], hi[w] = self.walls[w].bounds[0] + shift, self.walls[w].bounds[1] + shift
            point = record[:, 4:7]
            inside = np.all((point >= lo[wall]) & (point <= hi[wall]), axis=1)
            particle, wall, record = particle[inside], wall[inside], record[inside]
        ids = store.array("id")[particle]
        keys = (ids.astype(np.int64) << 32) | wall
        if np.array_equal(keys, self._keys):  # the same contacts as last step (a resting bed): no matching
            state = self._state
        else:
            state = np.zeros((len(particle), 4))
            hit, src = match_keys(self._keys, keys)
            state[hit] = self._state[src]
        force = np.empty(len(particle))
        overlap, normal, point = record[:, 0], record[:, 1:4], record[:, 4:7]
        refreshes = models.apply_wall_forces(
            particle, wall, overlap, normal, point, *common, velocity, wall_material, *law, state, spring_dt, step,
            keys,
            store.full("f"), store.full("torque"), force,
        )  # fmt: skip
        self._keys, self._state = keys, state
        self.contacts = {"ids": ids, "rows": particle, "walls": wall, "overlap": overlap, "normal": normal,
                         "point": point, "force": force}  # fmt: skip
        return len(particle), refreshes

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys, state rows) of last step's contacts, for migration with their particles."""
        return self._keys, self._state

    def set_table(self, keys: np.ndarray, rows: np.ndarray) -> None:
        self._keys, self._state = keys.astype(np.int64), np.ascontiguousarray(rows).reshape(-1, 4)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The per-contact state carried between steps (for checkpoints)."""
        return {"keys": self._keys.copy(), "state": self._state.copy()}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self._keys, self._state = snap["keys"].astype(np.int64), snap["state"].copy()
