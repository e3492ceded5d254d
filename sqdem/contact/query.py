"""One-off contact queries for users and tests: the contact of two superquadrics, or of a
superquadric and a plane (the step loop calls the kernels directly)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..rotation import quat_normalize
from ..shape import Superquadric
from ..walls.plane import plane_contact
from .narrow import TOUCHING, WARM_NONE, WARM_NORMAL, superquadric_pair

__all__ = ["Contact", "detect_contact", "detect_wall_contact"]


@dataclass(frozen=True)
class Contact:
    """A contact between body i and body j (or a wall).

    overlap : penetration depth, m, > 0 (the smallest separating translation)
    normal : unit vector from i towards j (world)
    point : contact point, m (midway between the two deepest points)
    point_i, point_j : the deepest point of i inside j and of j inside i, m
    iterations : Newton iterations used; fallback : whether the fallback search ran
    """

    overlap: float
    normal: np.ndarray
    point: np.ndarray
    point_i: np.ndarray
    point_j: np.ndarray
    iterations: int = 0
    fallback: bool = False

    def swapped(self) -> Contact:
        return Contact(self.overlap, -self.normal, self.point, self.point_j, self.point_i, self.iterations,
                       self.fallback)  # fmt: skip


def _shape_row(shape: Superquadric) -> np.ndarray:
    if not isinstance(shape, Superquadric):
        raise ValueError(f"shape = {shape!r} must be a sqdem.Superquadric")
    return np.array([*shape.semi_axes, *shape.blockiness])


def _vec(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r} must be a finite {n}-vector")
    return arr


def detect_contact(shape_i: Superquadric, x_i, q_i, shape_j: Superquadric, x_j, q_j,
                   warm_normal=None) -> Contact | None:  # fmt: skip
    """Contact between two superquadrics: None when apart, else a :class:`Contact`.

    x (m) centres, q unit quaternions (scalar first, body -> world). Swapping i and j
    gives the same overlap and the opposite normal (the pair is solved in a canonical
    order). ``warm_normal`` (i -> j) optionally seeds the iteration.
    """
    si, sj = _shape_row(shape_i), _shape_row(shape_j)
    xi, xj = _vec("x_i", x_i, 3), _vec("x_j", x_j, 3)
    qi, qj = quat_normalize(_vec("q_i", q_i, 4)), quat_normalize(_vec("q_j", q_j, 4))
    flip = tuple(np.concatenate([xi, qi, si])) > tuple(np.concatenate([xj, qj, sj]))
    if flip:
        si, sj, xi, xj, qi, qj = sj, si, xj, xi, qj, qi
    warm = np.zeros(3) if warm_normal is None else _vec("warm_normal", warm_normal, 3) * (-1.0 if flip else 1.0)
    out = np.empty(13)
    ri, rj = (shape_j, shape_i) if flip else (shape_i, shape_j)
    status, iters, fallback, *_ = superquadric_pair(
        xi, qi, si, ri.bounding_radius, xj, qj, sj, rj.bounding_radius, warm,
        WARM_NORMAL if warm_normal is not None else WARM_NONE,
        np.empty((15, 4)), out,
    )  # fmt: skip
    if status != TOUCHING:
        return None
    c = Contact(float(out[0]), out[1:4].copy(), out[4:7].copy(), out[7:10].copy(), out[10:13].copy(), int(iters),
                bool(fallback))  # fmt: skip
    return c.swapped() if flip else c


def detect_wall_contact(shape: Superquadric, x, q, wall_point, wall_normal) -> Contact | None:
    """Contact of a superquadric with the plane through ``wall_point`` (m) whose unit
    ``wall_normal`` points into the particles' side. normal = -wall_normal (particle ->
    wall); point_i is the particle's deepest point, point_j its projection on the plane."""
    s = _shape_row(shape)
    n = _vec("wall_normal", wall_normal, 3)
    norm = np.linalg.norm(n)
    if norm == 0.0:
        raise ValueError("wall_normal must be non-zero")
    n = n / norm
    p = _vec("wall_point", wall_point, 3)
    out = np.empty(13)
    if plane_contact(_vec("x", x, 3), quat_normalize(_vec("q", q, 4)), s, p[0], p[1], p[2], n[0], n[1], n[2],
                     out) != TOUCHING:  # fmt: skip
        return None
    return Contact(float(out[0]), out[1:4].copy(), out[4:7].copy(), out[7:10].copy(), out[10:13].copy())
