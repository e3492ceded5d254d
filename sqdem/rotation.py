"""Quaternion algebra and rotations (seed eqs. 2-4, 13-14).

Convention (DESIGN.md §3): unit quaternions q = (q0, q1, q2, q3), scalar first, rotating
body-frame vectors to the world frame: r = x + R(q) r_b (eq. 4). R(q) is eq. 3.

Two flavours of every operation:

* NumPy versions, vectorised over a leading axis: ``quat_multiply(p, q)`` takes (..., 4).
* Numba scalar versions (``*_scalar``), callable from jitted kernels; they take and
  return plain floats/tuples so that kernels keep everything in registers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "axis_angle_to_quat",
    "body_to_world",
    "quat_conjugate",
    "quat_multiply",
    "quat_normalize",
    "random_quaternions",
    "rotation_matrix",
    "turned",
    "world_to_body",
    "quat_multiply_scalar",
    "rotate_scalar",
    "rotate_inverse_scalar",
]


def _as_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion array has shape {q.shape}; the last axis must have 4 entries (q0, q1, q2, q3)")
    return q


def quat_multiply(p, q) -> np.ndarray:
    """Hamilton product p ⊗ q for (..., 4) arrays (scalar first)."""
    p, q = _as_quat(p), _as_quat(q)
    p0, p1, p2, p3 = np.moveaxis(p, -1, 0)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
            p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
            p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
            p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
        ],
        axis=-1,
    )


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (q0, -q1, -q2, -q3); the inverse of a unit quaternion."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q) -> np.ndarray:
    """q / |q| (eq. 14). Raises ValueError for a zero or non-finite quaternion."""
    q = _as_quat(q)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm == 0.0):
        raise ValueError("quaternion with zero or non-finite norm cannot be normalised")
    return q / norm


def rotation_matrix(q) -> np.ndarray:
    """R(q) of eq. 3, (..., 3, 3), for unit quaternions (..., 4); body -> world."""
    q = _as_quat(q)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    r[..., 0, 1] = 2.0 * (q1 * q2 - q0 * q3)
    r[..., 0, 2] = 2.0 * (q1 * q3 + q0 * q2)
    r[..., 1, 0] = 2.0 * (q1 * q2 + q0 * q3)
    r[..., 1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    r[..., 1, 2] = 2.0 * (q2 * q3 - q0 * q1)
    r[..., 2, 0] = 2.0 * (q1 * q3 - q0 * q2)
    r[..., 2, 1] = 2.0 * (q2 * q3 + q0 * q1)
    r[..., 2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    return r


def body_to_world(q, r_body, x=None) -> np.ndarray:
    """World vectors R(q) r_b, or world points x + R(q) r_b (eq. 4) when x is given."""
    r = np.einsum("...ij,...j->...i", rotation_matrix(q), np.asarray(r_body, dtype=float))
    return r if x is None else r + np.asarray(x, dtype=float)


def world_to_body(q, r_world, x=None) -> np.ndarray:
    """Body vectors R(q)^T r, or body coordinates R(q)^T (r - x) of world points."""
    r = np.asarray(r_world, dtype=float)
    if x is not None:
        r = r - np.asarray(x, dtype=float)
    return np.einsum("...ji,...j->...i", rotation_matrix(q), r)


def turned(angular_velocity, time: float) -> np.ndarray:
    """R(t) (3 x 3): the rotation by |w| t about a constant angular velocity w (rad/s),
    time t (s) (Rodrigues' formula); the identity for w = 0."""
    w = np.asarray(angular_velocity, dtype=float)
    speed = float(np.linalg.norm(w))
    if speed == 0.0:
        return np.eye(3)
    k = w / speed
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    angle = speed * time
    return np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * cross @ cross


def axis_angle_to_quat(axis, angle) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle`` (rad) about ``axis`` (need not be unit)."""
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(norm == 0.0) or not np.all(np.isfinite(norm)):
        raise ValueError(f"axis = {axis!r} must be a finite, non-zero vector")
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis / norm], axis=-1)


def random_quaternions(n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """n orientations uniform on SO(3) (Haar measure): normalised 4D Gaussians, with
    q0 >= 0 (q and -q are the same rotation)."""
    rng = np.random.default_rng(rng)
    q = rng.standard_normal((int(n), 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return q


# --- Numba scalar versions --------------------------------------------------------------
@njit(cache=True, error_model="numpy", inline="always")
def quat_multiply_scalar(p0, p1, p2, p3, q0, q1, q2, q3):
    """Hamilton product p ⊗ q of two quaternions given component-wise."""
    return (
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    )


@njit(cache=True, error_model="numpy", inline="always")
def rotate_scalar(q0, q1, q2, q3, vx, vy, vz):
    """R(q) v: body -> world, for a unit quaternion."""
    return (
        (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * vx + 2.0 * (q1 * q2 - q0 * q3) * vy + 2.0 * (q1 * q3 + q0 * q2) * vz,
        2.0 * (q1 * q2 + q0 * q3) * vx + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * vy + 2.0 * (q2 * q3 - q0 * q1) * vz,
        2.0 * (q1 * q3 - q0 * q2) * vx + 2.0 * (q2 * q3 + q0 * q1) * vy + (1.0 - 2.0 * (q1 * q1 + q2 * q2)) * vz,
    )


@njit(cache=True, error_model="numpy", inline="always")
def rotate_inverse_scalar(q0, q1, q2, q3, vx, vy, vz):
    """R(q)^T v: world -> body, for a unit quaternion."""
    return rotate_scalar(q0, -q1, -q2, -q3, vx, vy, vz)
