"""Quaternions and rotation matrices."""

import math

import numpy as np
import pytest
from numba import njit

import sqdem
from sqdem import rotation as rot

from .reference import quat_to_matrix_via_products


def test_rotation_matrix_orthonormal_det1(rng):
    q = rot.random_quaternions(1000, rng)
    r = sqdem.rotation_matrix(q)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)


def test_rotation_matrix_agrees_with_quaternion_products(rng):
    for q in rot.random_quaternions(50, rng):
        np.testing.assert_allclose(sqdem.rotation_matrix(q), quat_to_matrix_via_products(q), atol=1e-14)


def test_product_composes_rotations(rng):
    p, q = rot.random_quaternions(2, rng)
    np.testing.assert_allclose(
        rot.rotation_matrix(rot.quat_multiply(p, q)), rot.rotation_matrix(p) @ rot.rotation_matrix(q), atol=1e-14
    )
    np.testing.assert_allclose(rot.quat_multiply(q, rot.quat_conjugate(q)), [1, 0, 0, 0], atol=1e-15)


def test_axis_angle_known_rotation():
    q = rot.axis_angle_to_quat([0, 0, 2.0], math.pi / 2)  # +90 degrees about z
    np.testing.assert_allclose(rot.body_to_world(q, [1.0, 0, 0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot.body_to_world(q, [1.0, 0, 0], x=[1, 2, 3]), [1, 3, 3], atol=1e-15)
    np.testing.assert_allclose(rot.world_to_body(q, [1, 3, 3], x=[1, 2, 3]), [1, 0, 0], atol=1e-15)
    with pytest.raises(ValueError, match="axis"):
        rot.axis_angle_to_quat([0, 0, 0], 1.0)


def test_normalize_and_validation():
    np.testing.assert_allclose(rot.quat_normalize([2.0, 0, 0, 0]), [1, 0, 0, 0])
    with pytest.raises(ValueError, match="zero"):
        rot.quat_normalize([0.0, 0, 0, 0])
    with pytest.raises(ValueError, match="4 entries"):
        rot.rotation_matrix([1.0, 0, 0])


def test_random_quaternions_uniform(rng):
    # Haar measure: the rotated z axis is uniform on the sphere (mean 0, <z_k^2> = 1/3),
    # and the rotation angle has density (1 - cos t)/pi, mean pi/2 + 2/pi
    q = rot.random_quaternions(200_000, rng)
    z = rot.body_to_world(q, np.array([0, 0, 1.0]))
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=0.01)
    np.testing.assert_allclose((z**2).mean(axis=0), 1 / 3, atol=0.005)
    angle = 2 * np.arccos(np.clip(q[:, 0], -1, 1))
    assert angle.mean() == pytest.approx(math.pi / 2 + 2 / math.pi, abs=0.01)
    np.testing.assert_array_equal(rot.random_quaternions(5, 7), rot.random_quaternions(5, 7))


@njit
def _jit_user(q, v):
    a = rot.rotate_scalar(q[0], q[1], q[2], q[3], v[0], v[1], v[2])
    b = rot.rotate_inverse_scalar(q[0], q[1], q[2], q[3], a[0], a[1], a[2])
    p = rot.quat_multiply_scalar(q[0], q[1], q[2], q[3], q[0], -q[1], -q[2], -q[3])
    return a, b, p


def test_numba_scalar_versions(rng):
    q = rot.random_quaternions(1, rng)[0]
    v = rng.standard_normal(3)
    a, b, p = _jit_user(q, v)
    np.testing.assert_allclose(a, rot.rotation_matrix(q) @ v, atol=1e-14)
    np.testing.assert_allclose(b, v, atol=1e-14)
    np.testing.assert_allclose(p, [1, 0, 0, 0], atol=1e-15)
