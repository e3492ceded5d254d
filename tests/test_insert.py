"""Insertion: regions, lattices, random packings, pouring (independent checks)."""

import math

import numpy as np
import pytest

from sqdem import ParticleStore, Superquadric, detect_contact
from sqdem.insert import (
    Box,
    Cylinder,
    Inserted,
    InsertionError,
    Pour,
    Sphere,
    insertion_rng,
    lattice,
    pack,
)
from sqdem.rotation import world_to_body

MM = 1e-3
MIXED = [
    Superquadric.sphere(0.6 * MM),
    Superquadric((0.8 * MM, 0.5 * MM, 0.4 * MM)),  # ellipsoid
    Superquadric((0.5 * MM,) * 3, (4.0, 4.0)),  # rounded cube
    Superquadric((0.6 * MM, 0.4 * MM, 0.5 * MM), (8.0, 4.0)),  # blocky, e1 != e2
]
CUBE = Superquadric((0.5 * MM,) * 3, (4.0, 4.0))


def _skewed_cylinder():
    return Cylinder(center=(0.1, -0.2, 0.3), axis=(1.0, 2.0, -2.0), radius=0.4, length=1.5)


def _moment_ok(samples, expected, name):
    """Sample mean of a per-sample quantity against its exact mean, 5 standard errors."""
    err = 5.0 * samples.std() / math.sqrt(len(samples))
    assert abs(samples.mean() - expected) < err, f"{name}: {samples.mean()} vs {expected} (+- {err})"


# --- regions ------------------------------------------------------------------------------
def test_box_sampling_moments(rng):
    box = Box((0.0, -1.0, 2.0), (1.0, 1.0, 2.5))
    for margin in (0.0, 0.1):
        p = box.sample(rng, 200_000, margin=margin)
        assert p.shape == (200_000, 3)
        size = box.hi - box.lo - 2 * margin
        centre = 0.5 * (box.lo + box.hi)
        for k in range(3):
            _moment_ok(p[:, k], centre[k], f"mean {k}")
            _moment_ok((p[:, k] - centre[k]) ** 2, size[k] ** 2 / 12, f"variance {k}")
        assert np.all(p >= box.lo + margin) and np.all(p <= box.hi - margin)
    assert box.volume == pytest.approx(1.0)
    assert box.inner_volume(0.1) == pytest.approx(0.8 * 1.8 * 0.3)


def test_cylinder_sampling_moments_skewed_axis(rng):
    cyl = _skewed_cylinder()
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    np.testing.assert_allclose(cyl.axis, u)
    for margin in (0.0, 0.05):
        p = cyl.sample(rng, 200_000, margin=margin)
        d = p - cyl.center
        s = d @ u
        perp = d - s[:, None] * u
        r2 = np.einsum("ij,ij->i", perp, perp)
        R, L = cyl.radius - margin, cyl.length - 2 * margin
        _moment_ok(s, 0.0, "axial mean")
        _moment_ok(s**2, L**2 / 12, "axial second moment")
        _moment_ok(r2, R**2 / 2, "radial second moment")
        _moment_ok(r2**2, R**4 / 3, "radial fourth moment")
        for k in range(3):
            _moment_ok(perp[:, k], 0.0, f"cross-section mean {k}")
        assert np.all(np.abs(s) <= L / 2 + 1e-12) and np.all(r2 <= R**2 * (1 + 1e-12))
    assert cyl.volume == pytest.approx(math.pi * 0.4**2 * 1.5)


def test_sphere_sampling_moments(rng):
    ball = Sphere((1.0, 2.0, 3.0), 0.5)
    for margin in (0.0, 0.2):
        p = ball.sample(rng, 200_000, margin=margin)
        d = p - ball.center
        r2 = np.einsum("ij,ij->i", d, d)
        R = 0.5 - margin
        _moment_ok(r2, 3 / 5 * R**2, "E|x-c|^2")
        for k in range(3):
            _moment_ok(d[:, k], 0.0, f"mean {k}")
            _moment_ok(d[:, k] ** 2, R**2 / 5, f"second moment {k}")
        _moment_ok((r2 <= (R / 2) ** 2).astype(float), 1 / 8, "inner half-radius ball")
        assert np.all(r2 <= R**2 * (1 + 1e-12))
    assert ball.volume == pytest.approx(4 / 3 * math.pi * 0.125)


def test_contains_against_hand_written(rng):
    box = Box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    cyl = _skewed_cylinder()
    ball = Sphere((0.0, 0.0, 0.0), 1.0)
    u = cyl.axis

    def in_box(p, m):
        return np.all((p >= m[:, None]) & (p <= np.array([1.0, 2.0, 3.0]) - m[:, None]), axis=1)

    def in_cylinder(p, m):  # point by point: axial offset and distance from the axis
        d = [x - cyl.center for x in p]
        return np.array([abs(v @ u) <= 0.75 - mi and np.linalg.norm(np.cross(v, u)) <= 0.4 - mi
                         for v, mi in zip(d, m, strict=True)])  # fmt: skip

    def in_ball(p, m):
        return np.array([math.sqrt(x @ x) <= 1.0 - mi for x, mi in zip(p, m, strict=True)])

    for region, inside in ((box, in_box), (cyl, in_cylinder), (ball, in_ball)):
        lo, hi = region.bounds()
        p = lo - 0.1 + rng.random((3000, 3)) * (hi - lo + 0.2)
        m = rng.random(3000) * 0.2
        np.testing.assert_array_equal(region.contains(p, m), inside(p, m))
        np.testing.assert_array_equal(region.contains(p), inside(p, np.zeros(3000)))
        assert region.contains(p[0]).shape == ()
        # bounds really bound: every sample inside, and samples come close to each face
        s = region.sample(rng, 50_000)
        assert np.all(s >= lo) and np.all(s <= hi)
        assert np.all(s.min(axis=0) - lo < 0.05 * (hi - lo)) and np.all(hi - s.max(axis=0) < 0.05 * (hi - lo))
        assert np.all(region.contains(s))


def test_cylinder_bounds_exact():
    cyl = _skewed_cylinder()
    lo, hi = cyl.bounds()
    # extreme points of the two rim circles, brute force
    t = np.linspace(0, 2 * np.pi, 200_001)
    rims = [cyl.center + e * cyl.length / 2 * cyl.axis + cyl.radius * (np.cos(t)[:, None] * cyl._e1 +
                                                                      np.sin(t)[:, None] * cyl._e2)
            for e in (-1, 1)]  # fmt: skip
    pts = np.concatenate(rims)
    np.testing.assert_allclose(lo, pts.min(axis=0), atol=1e-9)
    np.testing.assert_allclose(hi, pts.max(axis=0), atol=1e-9)


def test_region_validation():
    with pytest.raises(ValueError, match=r"Cylinder radius = -1.0 is out of range: it must be finite and > 0 \(m\)"):
        Cylinder((0, 0, 0), (0, 0, 1), -1.0, 1.0)
    with pytest.raises(ValueError, match="Cylinder length = inf is out of range"):
        Cylinder((0, 0, 0), (0, 0, 1), 1.0, math.inf)
    with pytest.raises(ValueError, match="Cylinder axis"):
        Cylinder((0, 0, 0), (0, 0, 0), 1.0, 1.0)
    with pytest.raises(ValueError, match=r"Box hi = .* every entry > lo"):
        Box((0, 0, 0), (1, 0, 1))
    with pytest.raises(ValueError, match="Box lo"):
        Box((0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="Sphere radius = 0.0 is out of range"):
        Sphere((0, 0, 0), 0.0)
    with pytest.raises(ValueError, match=r"margin = 0.6 is out of range for Sphere.*\[0, 0.5\] \(m\)"):
        Sphere((0, 0, 0), 0.5).sample(np.random.default_rng(0), 10, margin=0.6)
    with pytest.raises(ValueError, match="margin = -0.1"):
        Box((0, 0, 0), (1, 1, 1)).contains(np.zeros((2, 3)), margin=-0.1)
    with pytest.raises(TypeError, match="Generator"):
        Box((0, 0, 0), (1, 1, 1)).sample(0, 10)


# --- lattice --------------------------------------------------------------------------------
def test_lattice_box_counts_and_order():
    box = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert len(lattice(box, 0.25)) == 125  # 0, 0.25, ..., 1 on each axis
    sites = lattice(box, 0.2, margin=0.1)  # 0.1, 0.3, ..., 0.9
    assert len(sites) == 125
    np.testing.assert_allclose(sites[0], [0.1, 0.1, 0.1])
    np.testing.assert_allclose(sites[1], [0.3, 0.1, 0.1])  # x fastest
    np.testing.assert_allclose(sites[5], [0.1, 0.3, 0.1])
    np.testing.assert_allclose(sites[25], [0.1, 0.1, 0.3])  # z slowest
    assert len(lattice(box, (0.5, 0.25, 1.0))) == 3 * 5 * 2
    # x: 0.05, ..., 0.95 (on the shrunk boundary, kept); y: 7 sites; z: 10
    assert len(lattice(Box((0, 0, 0), (1.0, 2.0, 3.0)), 0.3, margin=0.05)) == 4 * 7 * 10
    with pytest.raises(ValueError, match="spacing = -1"):
        lattice(box, -1)


def test_lattice_ball_and_cylinder():
    ball = Sphere((0.0, 0.0, 0.0), 2.0)
    sites = lattice(ball, 1.0)
    # integer points with |p| <= 2
    g = np.arange(-2, 3)
    pts = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    assert len(sites) == np.count_nonzero(np.einsum("ij,ij->i", pts, pts) <= 4)
    assert len(lattice(ball, 1.0, margin=1.0)) == 7  # |p| <= 1: the centre and 6 neighbours
    cyl = Cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.0, 2.0)
    assert len(lattice(cyl, 1.0)) == 3 * 5  # z in {-1, 0, 1}; (x, y) with x^2 + y^2 <= 1
    skew = _skewed_cylinder()
    assert np.all(skew.contains(lattice(skew, 0.1, margin=0.05), 0.05 - 1e-9))


# --- packing ----------------------------------------------------------------------------------
def _assert_no_overlaps(x, q, shapes, x2=None, q2=None, shapes2=None):
    """Every pair (of one set, or across two sets), the O(n^2) way."""
    n = len(x)
    for i in range(n):
        others = range(i + 1, n) if x2 is None else range(len(x2))
        for j in others:
            xj, qj, sj = (x[j], q[j], shapes[j]) if x2 is None else (x2[j], q2[j], shapes2[j])
            c = detect_contact(shapes[i], x[i], q[i], sj, xj, qj)
            assert c is None, f"particles {i} and {j} overlap by {c.overlap}"


def _assert_inside_box(box, res):
    r = np.array([s.bounding_radius for s in res.shapes])
    assert np.all(box.contains(res.positions, r))
    # the actual surface: support function along the six face normals
    for x, q, s in zip(res.positions, res.orientations, res.shapes, strict=True):
        for k in range(3):
            for sign in (-1.0, 1.0):
                n = np.zeros(3)
                n[k] = sign
                h = s.support(world_to_body(q, n))[1]
                assert sign * x[k] + h <= (box.hi[k] if sign > 0 else -box.lo[k]) + 1e-15


@pytest.fixture(scope="module")
def mixed_pack():
    box = Box((0.0, 0.0, 0.0), (12 * MM, 12 * MM, 9 * MM))
    return box, pack(box, MIXED, 200, np.random.default_rng(7), fractions=[0.1, 0.3, 0.4, 0.2])


def test_pack_mixed_shapes_no_overlaps_and_inside(mixed_pack):
    box, res = mixed_pack
    assert isinstance(res, Inserted) and len(res) == 200
    assert res.positions.shape == (200, 3) and res.orientations.shape == (200, 4)
    np.testing.assert_allclose(np.linalg.norm(res.orientations, axis=1), 1.0)
    np.testing.assert_array_equal(res.velocities, 0.0)
    phi = sum(s.volume for s in res.shapes) / box.volume
    assert phi > 0.1  # dense enough that many bounding spheres overlap
    _assert_no_overlaps(res.positions, res.orientations, res.shapes)
    _assert_inside_box(box, res)


def test_pack_fractions_and_order(mixed_pack):
    _, res = mixed_pack
    counts = np.bincount(res.template, minlength=4)
    np.testing.assert_array_equal(counts, [20, 60, 80, 40])
    # uneven request: each count within rounding of n * fraction
    res = pack(Box((0, 0, 0), (0.02, 0.02, 0.02)), MIXED, 37, np.random.default_rng(1), fractions=[1, 1, 1, 0.5])
    counts = np.bincount(res.template, minlength=4)
    assert counts.sum() == 37 and np.all(np.abs(counts - 37 * np.array([1, 1, 1, 0.5]) / 3.5) < 1)
    vols = np.array([s.volume for s in res.shapes])
    assert np.all(np.diff(vols) <= 0)  # placed largest first
    with pytest.raises(ValueError, match="fractions"):
        pack(Box((0, 0, 0), (1, 1, 1)), MIXED, 3, np.random.default_rng(1), fractions=[1, -1, 0, 0])
    with pytest.raises(ValueError, match="fractions"):
        pack(Box((0, 0, 0), (1, 1, 1)), MIXED, 3, np.random.default_rng(1), fractions=[0, 0, 0, 0])


def test_pack_cylinder_and_sphere_regions():
    for region in (Cylinder((0, 0, 0), (1, 1, 0), 5 * MM, 10 * MM), Sphere((0.01, 0, 0), 6 * MM)):
        res = pack(region, MIXED, 60, np.random.default_rng(3))
        r = np.array([s.bounding_radius for s in res.shapes])
        assert np.all(region.contains(res.positions, r))
        _assert_no_overlaps(res.positions, res.orientations, res.shapes)


def test_pack_reproducible():
    box = Box((0, 0, 0), (10 * MM, 10 * MM, 10 * MM))
    a = pack(box, MIXED, 80, insertion_rng(5))
    b = pack(box, MIXED, 80, insertion_rng(5))
    c = pack(box, MIXED, 80, insertion_rng(6))
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.orientations.tobytes() == b.orientations.tobytes()
    np.testing.assert_array_equal(a.template, b.template)
    assert not np.array_equal(a.positions, c.positions)


def test_pack_reproducible_dense():
    # dense enough for the void grid and the threaded contact kernel to take part
    side = (600 * CUBE.volume / 0.2) ** (1 / 3)
    box = Box((0, 0, 0), (side,) * 3)
    a = pack(box, [CUBE], 600, insertion_rng(1))
    b = pack(box, [CUBE], 600, insertion_rng(1))
    assert a.positions.tobytes() == b.positions.tobytes()
    assert a.orientations.tobytes() == b.orientations.tobytes()


def test_void_grid_only_kills_covered_cells(rng):
    """A dead cell lies wholly within inr_j + inr_min of some centre: any centre there makes
    the inscribed balls, hence the particles, overlap."""
    from sqdem.insert.packing import _VoidGrid

    region = Sphere((0.0, 0.0, 0.0), 5.0)
    grid = _VoidGrid(region, margin_min=0.5, inr_min=0.3)
    outside = ~grid.alive.copy()
    x = region.sample(rng, 40, margin=0.5)
    inr = 0.3 + rng.random(40) * 0.4
    grid.kill(x, inr)
    dead = np.argwhere(~grid.alive & ~outside)
    assert len(dead) > 1000
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    for cell in dead[rng.choice(len(dead), 300, replace=False)]:
        pts = grid.lo + (cell + corners) * grid.h
        d = np.linalg.norm(pts[:, None, :] - x[None], axis=2)  # (8 corners, 40 centres)
        assert np.any(np.all(d < inr + 0.3, axis=0))
    # cells dead from the start are outside the centre domain of every template
    centres = grid.lo + (np.argwhere(outside) + 0.5) * grid.h
    assert not np.any(region.contains(centres, 0.5 - 0.5 * math.sqrt(3) * grid.h))
    # and drawn points are uniform on the live cells, inside the region shrunk by the margin
    pts, drawn = grid.sample(region, rng, np.full(5000, 0.5))
    assert np.all(drawn) and np.all(region.contains(pts, 0.5))
    cells = np.floor((pts - grid.lo) / grid.h).astype(int)
    assert np.all(grid.alive[cells[:, 0], cells[:, 1], cells[:, 2]])


def test_insertion_rng():
    a = insertion_rng(3, 1, 4).random(5)
    np.testing.assert_array_equal(a, np.random.default_rng([3, 1, 4]).random(5))
    assert not np.array_equal(a, insertion_rng(3, 1, 5).random(5))
    with pytest.raises(ValueError, match="seed = -1"):
        insertion_rng(-1)


def test_pack_overfull_raises():
    box = Box((0.0, 0.0, 0.0), (5 * MM, 5 * MM, 5 * MM))
    with pytest.raises(InsertionError) as info:
        pack(box, [CUBE], 200, np.random.default_rng(0), max_attempts_per_particle=50)
    err = info.value
    assert isinstance(err, ValueError)
    msg = str(err)
    phi = 200 * CUBE.volume / box.volume
    assert "cannot place 200 particles in Box((0, 0, 0), (0.005, 0.005, 0.005))" in msg
    assert "(volume 1.25e-07 m^3)" in msg and "after 50 attempts each" in msg
    assert f"solid fraction of {phi:.2g}" in msg
    assert f"placed {err.placed} " in msg and 0 < err.placed < 200
    assert err.requested == 200 and err.solid_fraction == pytest.approx(phi)
    # a template whose bounding sphere cannot fit at all
    with pytest.raises(InsertionError, match="cannot fit"):
        pack(Sphere((0, 0, 0), 0.5 * MM), [CUBE], 1, np.random.default_rng(0))


def test_pack_avoids_existing():
    box = Box((0.0, 0.0, 0.0), (10 * MM, 10 * MM, 10 * MM))
    first = pack(box, MIXED, 60, np.random.default_rng(1))
    # existing as an Inserted, as (positions, orientations, shapes) and (templates, index)
    forms = [
        first,
        (first.positions, first.orientations, first.shapes),
        (first.positions, first.orientations, (list(MIXED), first.template)),
    ]
    store = ParticleStore()
    for t, s in enumerate(MIXED):
        rows = first.template == t
        store.add(s, 2500.0, first.positions[rows], first.orientations[rows])
    forms.append(store)
    results = [pack(box, MIXED, 50, np.random.default_rng(2), existing=e) for e in forms]
    for r in results[1:]:
        np.testing.assert_array_equal(r.positions, results[0].positions)
    res = results[0]
    _assert_no_overlaps(res.positions, res.orientations, res.shapes, first.positions, first.orientations, first.shapes)
    _assert_no_overlaps(res.positions, res.orientations, res.shapes)
    # the existing particles changed the result
    assert not np.array_equal(res.positions, pack(box, MIXED, 50, np.random.default_rng(2)).positions)


def test_pack_dense_monodisperse():
    """1000 cubes at a solid fraction of 0.15 (no timing asserted: see benchmarks)."""
    n = 1000
    side = (n * CUBE.volume / 0.15) ** (1 / 3)
    box = Box((0, 0, 0), (side,) * 3)
    res = pack(box, [CUBE], n, np.random.default_rng(0))
    assert len(res) == n
    # spot-check overlaps among close pairs
    from scipy.spatial import cKDTree

    pairs = cKDTree(res.positions).query_pairs(2 * CUBE.bounding_radius, output_type="ndarray")
    assert len(pairs) > 100
    for i, j in pairs[:400]:
        assert detect_contact(CUBE, res.positions[i], res.orientations[i], CUBE, res.positions[j],
                              res.orientations[j]) is None  # fmt: skip


# --- pouring ----------------------------------------------------------------------------------
def test_pour_counts_number_rate():
    box = Box((0, 0, 0), (0.1, 0.1, 0.1))
    p = Pour(box, [CUBE], rate=1000.0, start=0.1, stop=0.3)
    assert [p.count(t) for t in (0.0, 0.1, 0.1005, 0.15, 0.2, 0.3, 5.0)] == [0, 0, 0, 50, 100, 200, 200]
    assert p.due(0.15) and not p.due(0.1)
    assert len(p.insert(0.05)) == 0 and p.inserted == 0
    ev = Pour(box, [CUBE], rate=1000.0, start=0.1, stop=0.32, interval=0.05)
    # events at 0.1, 0.15, ..., each inserting the particles due by the end of its interval
    assert [ev.count(t) for t in (0.09, 0.1, 0.149, 0.15, 0.3, 0.31, 0.32, 1.0)] == [0, 50, 50, 100, 220, 220, 220, 220]
    with pytest.raises(ValueError, match="rate = -1.0 is out of range"):
        Pour(box, [CUBE], rate=-1.0)
    with pytest.raises(ValueError, match="stop"):
        Pour(box, [CUBE], rate=1.0, start=1.0, stop=0.5)
    with pytest.raises(ValueError, match="by = 'volume'"):
        Pour(box, [CUBE], rate=1.0, by="volume")
    with pytest.raises(ValueError, match="densities"):
        Pour(box, [CUBE], rate=1.0, by="mass")


def test_pour_counts_mass_rate():
    box = Box((0, 0, 0), (0.1, 0.1, 0.1))
    small, big = Superquadric.sphere(0.5 * MM), Superquadric.sphere(1.0 * MM)
    dens = [2500.0, 1000.0]
    p = Pour(box, [small, big], rate=0.01, by="mass", densities=dens, fractions=[3, 1])
    mean_mass = 0.75 * small.mass(2500.0) + 0.25 * big.mass(1000.0)
    assert p.mean_mass == pytest.approx(mean_mass)
    for t in (0.0, 0.013, 0.5, 2.0):
        assert p.count(t) == math.floor(0.01 * t / mean_mass)
    # over a long pour the inserted mass tracks the mass rate
    res = p.insert(0.05)
    assert len(res) == p.count(0.05) == p.inserted
    mass = sum(dens[t] * [small, big][t].volume for t in res.template)
    assert mass == pytest.approx(0.01 * 0.05, rel=0.02)


def test_pour_insert_fractions_velocity_and_deficit():
    box = Box((0, 0, 0), (6 * MM, 6 * MM, 6 * MM))
    p = Pour(box, MIXED, rate=2000.0, fractions=[0.1, 0.2, 0.3, 0.4], velocity=(0.0, 0.0, -1.5), seed=3)
    res = p.insert(0.01)  # 20 particles
    assert len(res) == 20 and p.inserted == 20 and p.deficit == 0
    np.testing.assert_array_equal(res.velocities, np.tile([0.0, 0.0, -1.5], (20, 1)))
    _assert_no_overlaps(res.positions, res.orientations, res.shapes)
    # far more than fits: no error, a deficit, and nothing overlaps (the due particles are
    # placed in sequence order up to the first that finds no room, here possibly the first)
    allp = res
    more = p.insert(1.0, existing=allp)
    assert len(more) < 1980 and p.inserted == 20 + len(more) and p.deficit == 2000 - p.inserted > 0
    _assert_no_overlaps(more.positions, more.orientations, more.shapes, allp.positions, allp.orientations, allp.shapes)
    _assert_no_overlaps(more.positions, more.orientations, more.shapes)
    # the particles leave: the owed ones come at the next event
    n_before = p.inserted
    nxt = p.insert(1.0, existing=None)
    assert len(nxt) > 0 and p.inserted == n_before + len(nxt)
    # template mix of a long sequence follows the fractions within a few particles
    long = Pour(Box((0, 0, 0), (1.0, 1.0, 1.0)), MIXED, rate=1.0, fractions=[0.1, 0.2, 0.3, 0.4])
    seq = long.insert(3000.0).template
    assert len(seq) == 3000
    for k in (100, 1000, 3000):
        counts = np.bincount(seq[:k], minlength=4)
        assert np.all(np.abs(counts - k * np.array([0.1, 0.2, 0.3, 0.4])) <= 3), (k, counts)


def _concat(parts, templates):
    return Inserted(np.concatenate([p.positions for p in parts]), np.concatenate([p.orientations for p in parts]),
                    np.concatenate([p.template for p in parts]), tuple(templates))  # fmt: skip


def test_pour_restart_safe():
    region = Cylinder((0, 0, 0), (0, 0, 1), 3 * MM, 4 * MM)
    kw = dict(rate=5000.0, interval=0.002, velocity=(0, 0, -1), seed=11, index=2)
    times = [0.0, 0.002, 0.004, 0.006, 0.008]

    def run(pour, events, parts):
        out = []
        for t in events:
            r = pour.insert(t, existing=_concat(parts + out, MIXED) if parts + out else None)
            out.append(r)
        return out

    a = Pour(region, MIXED, **kw)
    full = run(a, times, [])
    assert sum(len(r) for r in full) == a.inserted > 0
    # checkpoint after the second event, a fresh Pour restarted from `inserted`
    a2 = Pour(region, MIXED, **kw)
    head = run(a2, times[:2], [])
    b = Pour(region, MIXED, **kw)
    b.inserted = a2.inserted
    tail = run(b, times[2:], head)
    for x, y in zip(full[2:], tail, strict=True):
        assert x.positions.tobytes() == y.positions.tobytes()
        assert x.orientations.tobytes() == y.orientations.tobytes()
        np.testing.assert_array_equal(x.template, y.template)
    assert b.inserted == a.inserted
    with pytest.raises(ValueError, match="inserted = -3"):
        b.inserted = -3


def test_pour_with_interval_zero_inserts_at_every_step():
    """interval 0 means an event at every step (it divided by zero in the step loop once)."""
    import sqdem

    sim = sqdem.Simulation(box=((0, 0, 0), (0.02, 0.02, 0.04)), dt=1e-5, gravity=(0, 0, 0))
    mat = sqdem.Material(2500, 5e6, 0.3, 0.5, 0.5)
    pour = Pour(Box((0, 0, 0.01), (0.02, 0.02, 0.04)), [Superquadric((5e-4,) * 3, (2, 2))], 2e5, interval=0.0,
                start=2e-5, stop=8e-5)  # fmt: skip
    sim.add_pour(pour, [mat])
    seen = []
    for _ in range(12):
        sim.run(1)
        seen.append(sim.n_particles)
    # rate 2e5/s: 2 per step of 1e-5 s from t = 2e-5 s to the stop at 8e-5 s (12 in all)
    assert seen[0] == 0 and seen[-1] == 12
    assert all(b - a in (0, 2) for a, b in zip(seen, seen[1:], strict=False))
