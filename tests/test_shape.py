"""Superquadric geometry and mass properties against independent references."""

import math

import numpy as np
import pytest
from scipy import optimize

from sqdem import Superquadric
from sqdem.shape import support_point_scalar

from .reference import area_reference, moments_by_quadrature, parametric_point

SHAPES = [
    ((1.0, 1.0, 1.0), (2.0, 2.0)),  # sphere
    ((1.0, 2.0, 3.0), (2.0, 2.0)),  # ellipsoid
    ((1.0, 1.0, 1.0), (4.0, 4.0)),  # superball e = 4
    ((1.0, 2.0, 3.0), (3.0, 7.0)),  # mixed e1 != e2
    ((0.5, 1.0, 2.0), (20.0, 2.5)),
    ((1.0, 1.0, 1.0), (20.0, 20.0)),
    ((2e-3, 1e-3, 4e-3), (8.0, 12.0)),  # millimetre scale
]


# --- volume and inertia -----------------------------------------------------------------
@pytest.mark.parametrize("axes, blk", SHAPES)
def test_volume_and_inertia_against_quadrature(axes, blk):
    shape = Superquadric(axes, blk)
    V, sxx, syy, szz = moments_by_quadrature(*axes, *blk)
    assert shape.volume == pytest.approx(V, rel=1e-9)
    rho = 2500.0
    expected = rho * np.array([syy + szz, sxx + szz, sxx + syy])
    np.testing.assert_allclose(shape.inertia(rho), expected, rtol=1e-9)
    assert shape.mass(rho) == pytest.approx(rho * V, rel=1e-9)


def test_volume_monte_carlo(rng):
    # a second, cruder independent check: hit-or-miss in the bounding box
    shape = Superquadric((1.0, 1.5, 0.7), (5.0, 3.0))
    n = 400_000
    box = np.array(shape.semi_axes)
    p = (rng.random((n, 3)) * 2 - 1) * box
    inside = shape.inside_outside(p) <= 1.0
    frac = inside.mean()
    v_box = 8 * box.prod()
    sigma = v_box * math.sqrt(frac * (1 - frac) / n)
    assert abs(shape.volume - v_box * frac) < 4 * sigma
    # and the second moment about z, I_zz / rho = E[(x^2 + y^2) 1_inside] * V_box
    izz = v_box * np.mean((p[:, 0] ** 2 + p[:, 1] ** 2) * inside)
    assert shape.inertia(1.0)[2] == pytest.approx(izz, rel=0.01)


def test_errata_volume_superball():
    # DESIGN.md §2: 8 G(5/4)^3 / G(7/4) = 6.48199; the note's eq. 6 gives 7.314
    shape = Superquadric((1, 1, 1), (4, 4))
    assert shape.volume == pytest.approx(6.48199, abs=1e-5)
    g = math.gamma
    seed_eq6 = 8 * g(1 + 1 / 4) * g(1 + 1 / 4) ** 2 / (g(1 + 3 / 4) * g(1 + 2 / 4))
    assert seed_eq6 == pytest.approx(7.314, abs=1e-3)
    assert abs(shape.volume - seed_eq6) > 0.8


def test_ellipsoid_limits():
    a, b, c = 1.0, 2.0, 3.0
    ell = Superquadric((a, b, c))
    assert ell.volume == pytest.approx(4 / 3 * math.pi * a * b * c, rel=1e-14)
    m = ell.mass(1.0)
    np.testing.assert_allclose(
        ell.inertia(1.0), m / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]), rtol=1e-13
    )  # eq. 9
    sph = Superquadric.sphere(0.5)
    assert sph.is_sphere and sph.bounding_radius == 0.5
    assert sph.surface_area("exact") == pytest.approx(math.pi, rel=1e-13)


def test_blockier_has_larger_moments():
    # eq. 8/9 remark: at equal semi-axes, blockier shapes have larger moments (per mass too)
    vals = [Superquadric((1, 1, 1), (e, e)) for e in (2, 3, 4, 8, 20, 100)]
    per_mass = [s.inertia(1.0)[0] / s.mass(1.0) for s in vals]
    assert np.all(np.diff(per_mass) > 0)
    # e -> infinity: the cube, I/m = (b^2 + c^2)/3
    assert per_mass[-1] == pytest.approx(2 / 3, rel=0.02)


# --- bounding radius ------------------------------------------------------------------------
def test_bounding_radius_superballs():
    for e, expected in ((4, 3**0.25), (10, 3**0.4), (2, 1.0), (100, 3 ** (0.5 - 1 / 100))):
        assert Superquadric((1, 1, 1), (e, e)).bounding_radius == pytest.approx(expected, rel=1e-13)
    assert Superquadric((1, 1, 1), (10, 10)).bounding_radius == pytest.approx(1.552, abs=1e-3)


@pytest.mark.parametrize("axes, blk", SHAPES + [((1.0, 3.0, 0.5), (6.0, 2.0)), ((3.0, 1.0, 1.0), (2.0, 9.0))])
def test_bounding_radius_is_the_max_distance(axes, blk, rng):
    shape = Superquadric(axes, blk)

    scale = max(axes)  # optimise in units of the largest semi-axis (absolute tolerances)
    unit_axes = tuple(v / scale for v in axes)

    def neg_r2(t):
        return -np.sum(parametric_point(*unit_axes, *blk, t[0], t[1]) ** 2)

    best = 0.0
    for start in rng.uniform(0, math.pi / 2, size=(40, 2)):
        res = optimize.minimize(neg_r2, start, method="L-BFGS-B", bounds=[(0, math.pi / 2)] * 2)
        best = max(best, scale * math.sqrt(-res.fun))
    assert shape.bounding_radius == pytest.approx(best, rel=1e-7)
    verts, _ = shape.mesh(24)
    assert np.linalg.norm(verts, axis=1).max() <= shape.bounding_radius * (1 + 1e-12)


# --- surface area ---------------------------------------------------------------------------
@pytest.mark.parametrize("axes, blk, ref", area_reference())
def test_area_methods_against_independent_quadrature(axes, blk, ref):
    shape = Superquadric(axes, blk)
    assert shape.surface_area("exact") == pytest.approx(ref, rel=1e-6)
    assert shape.surface_area() == pytest.approx(ref, rel=3e-3)


def test_default_area_error_over_allowed_range():
    # the default against "exact" (itself checked above) on a grid that spans the range
    worst = 0.0
    for e1 in (2.0, 2.3, 3.7, 6.0, 13.0, 40.0, 100.0):
        for e2 in (2.0, 2.5, 5.0, 17.0, 100.0):
            for axes in ((1, 1, 1), (1, 1, 20), (20, 1, 1), (1, 0.05, 1), (1, 3, 0.2)):
                s = Superquadric(axes, (e1, e2))
                worst = max(worst, abs(s.surface_area() / s.surface_area("exact") - 1))
    assert worst < 3e-3


def test_area_box_limit_and_mesh_convergence():
    # e -> 100 tends to the box, 8 (ab + bc + ca); the mesh area converges from below
    a, b, c = 1.0, 2.0, 0.5
    s = Superquadric((a, b, c), (100, 100))
    box = 8 * (a * b + b * c + c * a)
    assert 0.98 * box < s.surface_area("exact") < box
    s4 = Superquadric((a, b, c), (4, 3))
    exact = s4.surface_area("exact")
    errs = []
    for res in (16, 32, 64):
        v, t = s4.mesh(res)
        tri = v[t]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        errs.append(exact - area)
    assert all(e > 0 for e in errs) and errs[2] < errs[1] < errs[0] and errs[2] / exact < 2e-3


def test_seed_area_is_eq17_as_written():
    s = Superquadric((1, 1, 1), (4, 4))
    assert s.surface_area("seed") == pytest.approx(4 * math.pi, rel=1e-14)  # blind to e
    assert s.surface_area("seed") / s.surface_area("exact") - 1 == pytest.approx(-0.286, abs=1e-3)
    s10 = Superquadric((1, 1, 1), (10, 10))
    assert s10.surface_area("seed") / s10.surface_area("exact") - 1 == pytest.approx(-0.41, abs=0.01)
    # for an ellipsoid eq. 17 is the Knud Thomsen approximation, good to ~1%
    ell = Superquadric((1, 2, 3))
    assert ell.surface_area("seed") == pytest.approx(ell.surface_area("exact"), rel=0.012)
    with pytest.raises(ValueError, match="method"):
        s.surface_area("fast")


def test_area_grows_with_blockiness():
    """Raising either exponent enlarges the body (p-norms decrease with p), and the area of
    a convex body grows with the body (Cauchy's formula): over e = 2..90 the exact area rises
    strictly from the ellipsoid's towards the box's 8 (ab + bc + ca), and the default follows
    it within its 0.3%. (Its speed is measured by benchmarks/bench_shape.py, not here.)"""
    shapes = [Superquadric((1, 2, 3), (e, e + 1)) for e in np.linspace(2, 90, 50)]
    exact = np.array([s.surface_area("exact") for s in shapes])
    default = np.array([s.surface_area() for s in shapes])
    np.testing.assert_allclose(default, exact, rtol=3e-3)
    assert np.all(np.diff(exact) > 0)
    assert Superquadric((1, 2, 3)).surface_area("exact") < exact[0] and exact[-1] < 8 * (2 + 6 + 3)


# --- inside-outside, support function, mesh ------------------------------------------------
def test_inside_outside_on_parametric_surface(rng):
    axes, blk = (1.0, 2.0, 0.5), (6.0, 3.0)
    s = Superquadric(axes, blk)
    eta = rng.uniform(-math.pi / 2, math.pi / 2, 500)
    om = rng.uniform(-math.pi, math.pi, 500)
    p = parametric_point(*axes, *blk, eta, om)
    np.testing.assert_allclose(s.inside_outside(p), 1.0, rtol=1e-12)
    assert np.all(s.inside_outside(0.99 * p) < 1) and np.all(s.inside_outside(1.01 * p) > 1)
    with pytest.raises(ValueError, match="shape"):
        s.inside_outside(np.zeros((4, 2)))


@pytest.mark.parametrize("axes, blk", SHAPES)
def test_support_function_by_duality(axes, blk, rng):
    """The support point lies on the surface, realises h(n) = n.p, and no surface
    point goes further along n (h is the max of n.r over the body)."""
    s = Superquadric(axes, blk)
    verts, _ = s.mesh(40)
    for n in rng.standard_normal((30, 3)):
        n /= np.linalg.norm(n)
        p, h = s.support(n)
        assert s.inside_outside(p[None])[0] == pytest.approx(1.0, rel=1e-10)
        assert h == pytest.approx(n @ p, rel=1e-12)
        assert (verts @ n).max() <= h * (1 + 1e-12)
        assert (verts @ n).max() >= h * (1 - 2e-2)
    # along an axis the support point is the pole
    p, h = s.support([0, 0, -1])
    np.testing.assert_allclose(p, [0, 0, -axes[2]], atol=1e-15)
    assert h == pytest.approx(axes[2])


def test_support_scalar_matches_and_scales():
    px, py, pz, h = support_point_scalar(2.0, -1.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
    s = Superquadric((1.0, 2.0, 3.0), (4.0, 5.0))
    p, h1 = s.support([2.0, -1.0, 0.5])
    np.testing.assert_allclose([px, py, pz], p, rtol=1e-13)
    assert h == pytest.approx(h1 * math.sqrt(5.25), rel=1e-13)


@pytest.mark.parametrize("res", [1, 3, 8])
def test_mesh_is_watertight_and_outward(res):
    s = Superquadric((1.0, 2.0, 0.5), (6.0, 3.0))
    v, t = s.mesh(res)
    assert v.shape == (6 * res * res + 2, 3) and t.shape == (12 * res * res, 3)
    # each undirected edge in exactly two triangles, once in each direction
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    directed = {tuple(e) for e in edges}
    assert len(directed) == len(edges)
    assert all((b, a) in directed for a, b in directed)
    assert len(v) - len(directed) // 2 + len(t) == 2  # Euler characteristic of a sphere
    np.testing.assert_allclose(s.inside_outside(v), 1.0, rtol=1e-12)
    tri = v[t]
    signed_volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert signed_volume > 0


def test_mesh_volume_converges():
    s = Superquadric((1.0, 1.0, 1.0), (4.0, 4.0))
    tri = s.mesh(64)
    v = tri[0][tri[1]]
    vol = np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
    assert vol == pytest.approx(s.volume, rel=2e-3) and vol < s.volume


# --- validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(semi_axes=(1, 1, 0), blockiness=(2, 2)), r"semi_axes\[2\] \(c\) = 0.0 .*> 0"),
        (dict(semi_axes=(1, -1, 1), blockiness=(2, 2)), r"semi_axes\[1\] \(b\) = -1.0"),
        (dict(semi_axes=(1, 1, math.inf), blockiness=(2, 2)), r"semi_axes\[2\] \(c\) = inf .*finite"),
        (dict(semi_axes=(1, 1, 1), blockiness=(1.5, 2)), r"blockiness\[0\] \(e1\) = 1.5 .*\[2, 100\]"),
        (dict(semi_axes=(1, 1, 1), blockiness=(2, 101)), r"blockiness\[1\] \(e2\) = 101.0 .*\[2, 100\]"),
        (dict(semi_axes=(1, 1, 1), blockiness=(2, math.nan)), r"blockiness\[1\] \(e2\) = nan"),
        (dict(semi_axes=(1, 1), blockiness=(2, 2)), r"semi_axes"),
        (dict(semi_axes=(1, 1, 1), blockiness=(2, 2, 2)), r"blockiness"),
    ],
)
def test_bad_input_names_parameter(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Superquadric(**kwargs)


def test_bad_density_and_immutability():
    s = Superquadric((1, 1, 1), (4, 4))
    with pytest.raises(ValueError, match=r"density = -1.0"):
        s.mass(-1.0)
    with pytest.raises(ValueError, match=r"density = nan"):
        s.inertia(math.nan)
    with pytest.raises(AttributeError):
        s.semi_axes = (2, 2, 2)
    assert s == Superquadric((1.0, 1.0, 1.0), (4.0, 4.0)) and hash(s) == hash(Superquadric((1, 1, 1), (4, 4)))


@pytest.mark.parametrize("e", [2.0, 3.0, 4.0, 5.5, 8.0, 20.0])
def test_single_exponent_support_matches_nested_norms(e):
    """e1 = e2 takes the single q-norm path (3 pow, roots for e = 2, 4, 8); it must agree
    with the general nested-norm path, reached by an exponent 1e-13 away, and the support
    point must be the maximiser of n . x over the surface (sampled)."""
    from sqdem.shape import support_hessian_scalar

    rng = np.random.default_rng(int(e * 10))
    shape = Superquadric((1.3, 0.7, 1.1), (e, e))
    verts, _ = shape.mesh(48)
    for _ in range(200):
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        single = np.array(support_hessian_scalar(*n, 1.3, 0.7, 1.1, e, e))
        nested = np.array(support_hessian_scalar(*n, 1.3, 0.7, 1.1, e, e * (1 + 1e-13)))
        assert np.allclose(single, nested, rtol=1e-9, atol=1e-9 * np.abs(nested).max())
        px, py, pz, h = support_point_scalar(*n, 1.3, 0.7, 1.1, e, e)
        assert np.allclose([px, py, pz, h], single[[1, 2, 3, 0]], rtol=1e-12, atol=1e-14)
        assert h >= (verts @ n).max() - 1e-12
        assert h <= (verts @ n).max() + 0.02  # the mesh is a fine sampling of the surface
