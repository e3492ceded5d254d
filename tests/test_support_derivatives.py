"""Finite-difference checks of the support function's derivatives, which the contact
solver's Newton iteration depends on: the support point must be the gradient of the
support value h(n), and the Hessian the Jacobian of the support point.

h is taken from the independent closed form in tests/reference.py (DESIGN.md §6), not
from sqdem; the Hessian is checked against central differences of sqdem's support point,
itself checked here against the closed form's gradient. Both are done in R^3 (h is
1-homogeneous: sqdem's support point is defined for any non-zero n, and the Hessian is
its full 3x3 Jacobian, singular along n), at unit directions whose components are not
small (|n_k| >= MIN_COMPONENT): at |n_k| -> 0 a blocky shape's h has a kink-like
|n_k|^q behaviour, q = e/(e-1) < 2, whose second derivative diverges, where no finite
difference is meaningful and the solver uses a preconditioned Hessian instead.
"""

import numpy as np
import pytest

from sqdem.shape import support_hessian_scalar, support_point_scalar

from .reference import support_gradient, support_value

SHAPES = [
    ((1.3, 1.3, 1.3), (2.0, 2.0)),  # sphere
    ((1.0, 0.6, 1.7), (2.0, 2.0)),  # ellipsoid
    ((1.0, 1.0, 1.0), (4.0, 4.0)),  # superball e = 4
    ((1.2, 0.8, 0.5), (8.0, 8.0)),  # e = 8
    ((1.0, 2.0, 3.0), (3.0, 7.0)),  # e1 != e2
    ((0.7, 1.1, 0.9), (6.0, 3.0)),  # e1 != e2, the other way round
    ((1.0, 1.0, 1.0), (2.7, 2.7)),  # non-integer exponents (single-norm path)
    ((1.1, 0.9, 0.6), (5.3, 2.7)),  # non-integer, nested norms
    ((0.8, 1.0, 1.2), (2.7, 5.3)),
    ((2e-3, 1e-3, 1.5e-3), (5.3, 5.3)),  # millimetre scale (SI units in a simulation)
]
IDS = [f"{a}-{e}" for a, e in SHAPES]

#: directions are drawn with every |n_k| at least this (away from the near-kinks, see above)
MIN_COMPONENT = 0.15
#: FD step in n (|n| = 1). Central differences err by ~ STEP^2 |h'''| / 6 (truncation) plus
#: ~ eps |h| / STEP (round-off); with |n_k| >= 0.15 and e <= 8, |h'''| is at most a few tens
#: of the size, so 1e-5 balances the two near 1e-10 of the size (measured worst: 1.2e-10
#: for the gradient, 1.1e-9 of max|H| for the Hessian over these shapes and steps 1e-5
#: and 1e-6; at 1e-4 the truncation error grows as STEP^2 to 1.3e-8 and 1.2e-7).
STEP = 1e-5
#: |FD gradient - support point| / max semi-axis: ~80x the worst error measured
GRAD_TOL = 1e-8
#: |FD Jacobian - Hessian| / max|H|: ~100x the worst error measured; a wrong factor or term
#: in the Hessian (even one of 1e-6 relative) is far above it
HESS_TOL = 1e-7


def _directions(rng, k):
    out = []
    while len(out) < k:
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        if np.abs(n).min() >= MIN_COMPONENT:
            out.append(n)
    return np.array(out)


def _hessian_matrix(r):
    _, _, _, _, hxx, hyy, hzz, hxy, hxz, hyz = r
    return np.array([[hxx, hxy, hxz], [hxy, hyy, hyz], [hxz, hyz, hzz]])


def _point(n, axes, blk):
    return np.array(support_point_scalar(n[0], n[1], n[2], *axes, *blk)[:3])


@pytest.mark.parametrize(("axes", "blk"), SHAPES, ids=IDS)
def test_support_point_is_gradient_of_closed_form_h(axes, blk, rng):
    size = max(axes)
    steps = STEP * np.eye(3)
    for n in _directions(rng, 40):
        px, py, pz, h = support_point_scalar(n[0], n[1], n[2], *axes, *blk)
        assert h == pytest.approx(support_value(axes, blk, n[None])[0], rel=1e-13)
        grad = (support_value(axes, blk, n + steps) - support_value(axes, blk, n - steps)) / (2 * STEP)
        err = np.abs(grad - [px, py, pz]).max() / size
        assert err < GRAD_TOL, (n, grad, (px, py, pz), err)
        # support_hessian_scalar's value and gradient are the same function's
        r = support_hessian_scalar(n[0], n[1], n[2], *axes, *blk, False)
        np.testing.assert_allclose(r[:4], [h, px, py, pz], rtol=1e-12, atol=1e-14 * size)
        # not unit: h scales with |n| (1-homogeneous), the point does not (0-homogeneous)
        px2, py2, pz2, h2 = support_point_scalar(*(2.5 * n), *axes, *blk)
        assert h2 == pytest.approx(2.5 * h, rel=1e-13)
        np.testing.assert_allclose([px2, py2, pz2], [px, py, pz], rtol=1e-13, atol=1e-15 * size)


@pytest.mark.parametrize(("axes", "blk"), SHAPES, ids=IDS)
def test_hessian_is_jacobian_of_support_point(axes, blk, rng):
    for n in _directions(rng, 40):
        hess = _hessian_matrix(support_hessian_scalar(n[0], n[1], n[2], *axes, *blk, False))
        jac = np.empty((3, 3))
        for k in range(3):
            dn = np.zeros(3)
            dn[k] = STEP
            jac[:, k] = (_point(n + dn, axes, blk) - _point(n - dn, axes, blk)) / (2 * STEP)
        scale = np.abs(hess).max()
        err = np.abs(jac - hess).max() / scale
        assert err < HESS_TOL, (n, hess, jac, err)
        # independent of the FD: h is 1-homogeneous, so H n = 0 (Euler), and convex, so
        # H is positive semi-definite (its tangent eigenvalues are radii of curvature > 0)
        assert np.abs(hess @ n).max() < 1e-12 * scale
        eig = np.linalg.eigvalsh(hess)
        assert eig[0] > -1e-12 * scale and eig[1] > 0.0


def test_sphere_and_ellipsoid_hessian_closed_form(rng):
    """Limit cases written out: a sphere's support point is r n/|n| and its Hessian
    (r/|n|)(I - n n^T/|n|^2); an ellipsoid's h = |A n| with A = diag(a, b, c), its support
    point A^2 n / h and its Hessian (A^2 - p p^T)/h."""
    for n in rng.standard_normal((20, 3)):
        r = support_hessian_scalar(n[0], n[1], n[2], 0.7, 0.7, 0.7, 2.0, 2.0, False)
        u = n / np.linalg.norm(n)
        np.testing.assert_allclose(r[1:4], 0.7 * u, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(_hessian_matrix(r), 0.7 / np.linalg.norm(n) * (np.eye(3) - np.outer(u, u)),
                                   rtol=1e-12, atol=1e-14)  # fmt: skip
        a2 = np.array([1.0, 0.6, 1.7]) ** 2
        h = np.sqrt(a2 @ (n * n))
        p = a2 * n / h
        r = support_hessian_scalar(n[0], n[1], n[2], 1.0, 0.6, 1.7, 2.0, 2.0, False)
        assert r[0] == pytest.approx(h, rel=1e-14)
        np.testing.assert_allclose(r[1:4], p, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(_hessian_matrix(r), (np.diag(a2) - np.outer(p, p)) / h, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize(("axes", "blk"), SHAPES, ids=IDS)
def test_support_point_next_to_the_kinks(axes, blk, rng):
    """Where finite differences fail (a component of n of 1e-9 to 1e-3: next to a blocky
    face normal, where the contact point of a face contact lies), the support point against
    the closed form's gradient written out in tests/reference.py (itself checked against
    finite differences of h here first, away from the kinks)."""
    size = max(axes)
    steps = STEP * np.eye(3)
    for n in _directions(rng, 10):
        fd = (support_value(axes, blk, n + steps) - support_value(axes, blk, n - steps)) / (2 * STEP)
        assert np.abs(support_gradient(axes, blk, n)[0] - fd).max() < GRAD_TOL * size
    for n in rng.standard_normal((60, 3)):
        n[rng.integers(3)] = rng.choice([-1, 1]) * 10 ** rng.uniform(-9, -3)  # one small component
        n /= np.linalg.norm(n)
        point = support_point_scalar(n[0], n[1], n[2], *axes, *blk)[:3]
        np.testing.assert_allclose(point, support_gradient(axes, blk, n)[0], rtol=1e-12, atol=1e-14 * size)
