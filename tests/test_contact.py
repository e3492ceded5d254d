"""Contact detection against the independent support-function-duality reference."""

import pathlib

import numpy as np
import pytest

import sqdem
from sqdem.rotation import axis_angle_to_quat, random_quaternions, rotation_matrix

from .reference import penetration_depth_reference, support_value

DATA = pathlib.Path(__file__).parent / "data" / "contact_reference.npz"
BAND = 1e-9  # relative to the pair's largest semi-axis: "touching" tolerance band


def _shape(row):
    return sqdem.Superquadric(tuple(row[:3]), tuple(row[3:]))


def _check(si, qi, sj, xj, qj, depth, normal, failures, label):
    size = max(si.semi_axes + sj.semi_axes)
    c = sqdem.detect_contact(si, np.zeros(3), qi, sj, xj, qj)
    if depth > BAND * size:
        if c is None:
            failures.append(f"{label}: missed contact, depth {depth:.3e}")
            return None
        rel = abs(c.overlap - depth) / depth
        angle = np.degrees(np.arccos(np.clip(c.normal @ normal, -1, 1)))
        if rel > 0.02 or angle > 1.0:
            failures.append(f"{label}: overlap {c.overlap:.6e} vs {depth:.6e} ({rel:.1e}), normal off {angle:.3f} deg")
        return rel, angle, c.iterations, c.fallback
    if depth < -BAND * size and c is not None:
        failures.append(f"{label}: contact {c.overlap:.3e} reported for a pair {-depth:.3e} apart")
    return None


def _touching_bracket(si, qi, sj, qj, u, iterations, hi=None):
    """(lo, hi) around the distance along the unit u at which j (orientation qj) starts to
    touch i (at the origin, orientation qi): bisection on detect_contact from [0, hi]
    (default: the sum of the bounding radii)."""
    lo, hi = 0.0, si.bounding_radius + sj.bounding_radius if hi is None else hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sqdem.detect_contact(si, np.zeros(3), qi, sj, u * mid, qj) else (lo, mid)
    return lo, hi


@pytest.mark.skipif(not DATA.exists(), reason="run tests/data/make_contact_reference.py")
def test_against_stored_reference(record_property):
    d = np.load(DATA)
    failures, results = [], []
    families = {}
    for k in range(len(d["depth"])):
        si, sj = _shape(d["shape_i"][k]), _shape(d["shape_j"][k])
        r = _check(si, d["q_i"][k], sj, d["x_j"][k], d["q_j"][k], d["depth"][k], d["normal"][k], failures,
                   f"case {k} ({d['family'][k]})")  # fmt: skip
        families[str(d["family"][k])] = families.get(str(d["family"][k]), 0) + 1
        if r is not None:
            results.append(r)
    res = np.array(results)
    summary = dict(cases=len(d["depth"]), touching=len(res), max_overlap_rel_err=float(res[:, 0].max()),
                   max_normal_err_deg=float(res[:, 1].max()), mean_iterations=float(res[:, 2].mean()),
                   fallback_fraction=float(res[:, 3].mean()), families=families)  # fmt: skip
    record_property("summary", summary)
    print(summary)
    assert not failures, "\n".join(failures[:20])
    assert len(d["depth"]) >= 1400 and (d["depth"] < 0).sum() >= 150 and len(res) >= 1000
    assert res[:, 3].any()  # some cases go through the fallback, and are right too


def test_live_reference_random_pairs(rng):
    """A fresh batch solved by the reference here, so the stored data cannot go stale."""
    failures = []
    for k in range(12):
        si = sqdem.Superquadric(tuple(rng.uniform(0.4, 1.5, 3)), tuple(rng.uniform(2, 20, 2)))
        sj = sqdem.Superquadric(tuple(rng.uniform(0.4, 1.5, 3)), tuple(rng.uniform(2, 20, 2)))
        qi, qj = random_quaternions(2, rng)
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        # place j a little inside the touching distance along u
        _, hi = _touching_bracket(si, qi, sj, qj, u, 50)
        xj = u * (hi - rng.choice([-1, 1]) * 10 ** rng.uniform(-6, -2))
        depth, normal = penetration_depth_reference(si, np.zeros(3), qi, sj, xj, qj)
        _check(si, qi, sj, xj, qj, depth, normal, failures, f"live {k}")
    assert not failures, "\n".join(failures)


def test_spheres_exact(rng):
    for _ in range(200):
        ri, rj = rng.uniform(0.1, 2.0, 2)
        xi = rng.uniform(-1, 1, 3)
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        xj = xi + u * (ri + rj) * rng.uniform(0.9, 1.1)
        c = sqdem.detect_contact(sqdem.Superquadric.sphere(ri), xi, random_quaternions(1, rng)[0],
                                 sqdem.Superquadric.sphere(rj), xj, random_quaternions(1, rng)[0])  # fmt: skip
        dx, dy, dz = xj - xi
        dist = float(np.sqrt(dx * dx + dy * dy + dz * dz))  # d = |x_j - x_i|, correctly rounded terms
        if ri + rj - dist > 0:
            assert c.overlap == ri + rj - dist  # exactly
            np.testing.assert_allclose(c.normal, (xj - xi) / dist, rtol=1e-15)
            np.testing.assert_allclose(c.point_i, xi + ri * c.normal, atol=1e-15)
            np.testing.assert_allclose(c.point_j, xj - rj * c.normal, atol=1e-15)
        else:
            assert c is None


def test_swap_gives_same_overlap_opposite_normal(rng):
    for _ in range(100):
        si = sqdem.Superquadric(tuple(rng.uniform(0.5, 1.5, 3)), tuple(rng.uniform(2, 12, 2)))
        sj = sqdem.Superquadric(tuple(rng.uniform(0.5, 1.5, 3)), tuple(rng.uniform(2, 12, 2)))
        qi, qj = random_quaternions(2, rng)
        xi, xj = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3) + [1.2, 0, 0]
        a = sqdem.detect_contact(si, xi, qi, sj, xj, qj)
        b = sqdem.detect_contact(sj, xj, qj, si, xi, qi)
        assert (a is None) == (b is None)
        if a is not None:
            assert a.overlap == b.overlap
            np.testing.assert_array_equal(a.normal, -b.normal)
            np.testing.assert_array_equal(a.point, b.point)


def test_blocky_face_to_face_and_edge():
    cube = sqdem.Superquadric((1.0, 1.0, 1.0), (20.0, 20.0))
    q = axis_angle_to_quat([1, 2, 3], 0.4)
    r = rotation_matrix(q)
    for depth in (1e-7, 1e-4, 0.05):
        # centred: by symmetry the overlap is the depth along the face normal
        c = sqdem.detect_contact(cube, np.zeros(3), q, cube, r @ np.array([2.0 - depth, 0.0, 0.0]), q)
        assert c.overlap == pytest.approx(depth, abs=1e-14) and c.normal @ r[:, 0] > 1 - 1e-12
        # offset along the face: the rounded rims make the true depth smaller; the reference says how much
        for offset in (0.3, 0.9):
            xj = r @ np.array([2.0 - depth, offset, -offset / 2])
            c = sqdem.detect_contact(cube, np.zeros(3), q, cube, xj, q)
            ref, normal = penetration_depth_reference(cube, np.zeros(3), q, cube, xj, q)
            assert c.overlap == pytest.approx(ref, rel=1e-3) and c.normal @ normal > np.cos(np.radians(0.01))
    # edge (cube turned 45 degrees about z) onto a face: overlap along x
    qj = axis_angle_to_quat([0, 0, 1], np.pi / 4)
    reach = support_value((1, 1, 1), (20, 20), np.array([[-np.sqrt(0.5), np.sqrt(0.5), 0.0]]))[0]
    for depth in (1e-6, 1e-3, 0.03):
        c = sqdem.detect_contact(cube, np.zeros(3), [1, 0, 0, 0], cube, [1.0 + reach - depth, 0.0, 0.0], qj)
        assert c.overlap == pytest.approx(depth, abs=1e-14)
        np.testing.assert_allclose(c.normal, [1, 0, 0], atol=1e-9)


def test_needles_stacked_and_side_by_side():
    needle = sqdem.Superquadric((0.2, 0.2, 1.0), (2.0, 2.0))
    qx = axis_angle_to_quat([0, 1, 0], np.pi / 2)  # long axis along world x
    # parallel, stacked in z: overlap 0.4 - 0.399 along z
    c = sqdem.detect_contact(needle, [0, 0, 0], qx, needle, [0.0, 0.0, 0.399], qx)
    assert c.overlap == pytest.approx(0.001, rel=1e-9) and abs(c.normal[2]) == pytest.approx(1.0, abs=1e-9)
    # blocky 5:1 rods side by side, offset by half their length: the end-to-end local
    # minimum of g (overlap ~1 along x) must not be taken for the contact (~0.002 along y)
    rod = sqdem.Superquadric((0.2, 0.2, 1.0), (10.0, 2.0))
    xj = np.array([1.0, 0.398, 0.0])
    c = sqdem.detect_contact(rod, [0, 0, 0], qx, rod, xj, qx)
    depth, normal = penetration_depth_reference(rod, np.zeros(3), qx, rod, xj, qx)
    assert depth < 0.003 and c.overlap == pytest.approx(depth, rel=1e-6)
    assert np.degrees(np.arccos(min(1.0, c.normal @ normal))) < 1e-3


def test_warm_start_converges_faster(rng):
    """A touching pair moved by 1e-5 of its size, warm-started from its last normal: at most
    3 Newton steps (the persisting path's budget), fewer than the cold start needed, to the
    contact the independent reference finds at the new position (overlap to round-off of
    the reference's minimum, normal within its Nelder-Mead tolerance)."""
    si = sqdem.Superquadric((1.0, 0.7, 0.5), (6.0, 4.0))
    for trial in range(6):
        qi, qj = random_quaternions(2, rng)
        if trial == 0:
            xj = np.array([1.2, 0.3, 0.2])
        else:  # 2% of the size deep along a random direction
            u = rng.standard_normal(3)
            u /= np.linalg.norm(u)
            xj = u * (_touching_bracket(si, qi, si, qj, u, 50)[1] - 0.02)
        cold = sqdem.detect_contact(si, np.zeros(3), qi, si, xj, qj)
        step = rng.standard_normal(3) + 2.0 * cold.normal  # mostly along the normal: the overlap changes by ~1e-5
        moved = xj + 1e-5 * step / np.linalg.norm(step)
        warm = sqdem.detect_contact(si, np.zeros(3), qi, si, moved, qj, warm_normal=cold.normal)
        assert warm.iterations <= 3 and warm.iterations < cold.iterations, (trial, warm.iterations, cold.iterations)
        for c, x in ((cold, xj), (warm, moved)):
            depth, normal = penetration_depth_reference(si, np.zeros(3), qi, si, x, qj)
            assert c.overlap == pytest.approx(depth, rel=1e-9), trial
            assert np.degrees(np.arccos(min(1.0, c.normal @ normal))) < 1e-4, trial
        # and the 1e-5 move changed the overlap by more than that tolerance: the warm result is not the old one
        assert abs(warm.overlap - cold.overlap) > 1e-8


def test_wall_contact_against_support_reference(rng):
    for _ in range(200):
        shape = sqdem.Superquadric(tuple(rng.uniform(0.5, 2.0, 3)), tuple(rng.uniform(2, 20, 2)))
        q = random_quaternions(1, rng)[0]
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        p = rng.uniform(-1, 1, 3)
        x = p + n * rng.uniform(0.2, 2.5)
        reach = support_value(shape.semi_axes, shape.blockiness, (rotation_matrix(q).T @ -n)[None])[0]
        depth = reach - (x - p) @ n
        c = sqdem.detect_wall_contact(shape, x, q, p, n)
        if depth > 0:
            assert c.overlap == pytest.approx(depth, rel=1e-12, abs=1e-14)
            np.testing.assert_allclose(c.normal, -n, atol=1e-15)
            assert (c.point_i - p) @ n == pytest.approx(-depth, abs=1e-12)  # deepest point, below the plane
            assert shape.inside_outside((rotation_matrix(q).T @ (c.point_i - x))[None])[0] == pytest.approx(1, 1e-9)
        else:
            assert c is None
    ball = sqdem.Superquadric.sphere(0.5)
    c = sqdem.detect_wall_contact(ball, [0, 0, 0.4], [1, 0, 0, 0], [0, 0, 0], [0, 0, 1])
    assert c.overlap == 0.5 - 0.4


def test_bad_input():
    s = sqdem.Superquadric((1, 1, 1))
    with pytest.raises(ValueError, match="x_j"):
        sqdem.detect_contact(s, [0, 0, 0], [1, 0, 0, 0], s, [0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        sqdem.detect_contact("ball", [0, 0, 0], [1, 0, 0, 0], s, [0, 0, 1], [1, 0, 0, 0])


def _moving_pair(si, qi, sj, qj, xj, velocity, spin, steps):
    """Body i fixed at the origin, body j moved by ``velocity`` (m) and turned by ``spin``
    (rad, about its direction) each step; each step the pair is detected followed from
    the last step's result (no box-axis verification) and cold, and the two must agree on
    the status. Yields (step, status, Newton iterations, path, the warm start's kind, the
    followed record, the cold record, x_j, q_j, next step's warm start)."""
    from sqdem.contact import narrow as detect

    row_i, row_j = np.r_[si.semi_axes, si.blockiness], np.r_[sj.semi_axes, sj.blockiness]
    warm, kind = np.zeros(3), detect.WARM_NONE
    turn = axis_angle_to_quat(spin, np.linalg.norm(spin))
    for step in range(steps):
        xj = xj + velocity
        qj = sqdem.rotation.quat_normalize(sqdem.rotation.quat_multiply(turn, qj))
        args = (np.zeros(3), qi, row_i, si.bounding_radius, xj, qj, row_j, sj.bounding_radius)
        fast, full = np.empty(13), np.empty(13)
        status, iters, *_, path, wx, wy, wz = detect.superquadric_pair(*args, warm, kind, np.empty((15, 4)), fast,
                                                                       False)  # fmt: skip
        assert detect.superquadric_pair(*args, np.zeros(3), detect.WARM_NONE, np.empty((15, 4)), full)[0] == status
        warm = np.array([wx, wy, wz])
        yield step, status, iters, path, kind, fast, full, xj, qj, warm
        kind = detect.WARM_NORMAL


@pytest.mark.parametrize("blockiness", [(4.0, 4.0), (8.0, 8.0), (6.0, 3.0), (2.0, 2.0)])
def test_persisting_contact_matches_full_solve(rng, blockiness):
    """A contact followed step by step from its last normal (a few Newton steps with the
    quadratic model's prediction, narrow.PERSIST_*) agrees with a cold full solve, and
    that one with the independent reference, while the pair slides and turns slowly."""
    from sqdem.contact import narrow as detect

    si = sqdem.Superquadric((1.0, 0.8, 0.6), blockiness)
    sj = sqdem.Superquadric((0.7, 0.9, 0.8), blockiness[::-1])
    row_i, row_j = np.r_[si.semi_axes, si.blockiness], np.r_[sj.semi_axes, sj.blockiness]
    qi, qj = random_quaternions(2, rng)
    u = rng.standard_normal(3)
    u /= np.linalg.norm(u)
    _, hi = _touching_bracket(si, qi, sj, qj, u, 60)
    xj = u * (hi - 1e-3)  # 1e-3 of the size deep
    velocity, spin = rng.standard_normal(3) * 1e-5, rng.standard_normal(3) * 1e-5  # per step: m, rad
    persisted = 0
    steps = list(_moving_pair(si, qi, sj, qj, xj, velocity, spin, 40))
    for step, status, iters, _, kind, fast, full, *_ in steps:
        assert status == detect.TOUCHING
        assert abs(fast[0] - full[0]) <= 1e-9 * 1.0, step
        assert np.degrees(np.arccos(min(1.0, fast[1:4] @ full[1:4]))) < 1e-4, step
        persisted += kind == detect.WARM_NORMAL and iters <= max(detect.PERSIST_ITERATIONS,
                                                                   detect.PERSIST_CHART_ITERATIONS)  # fmt: skip
    *_, xj, qj, warm = steps[-1]
    kind = detect.WARM_NORMAL
    depth, normal = penetration_depth_reference(si, np.zeros(3), qi, sj, xj, qj)
    assert fast[0] == pytest.approx(depth, rel=1e-6)
    assert persisted >= 30
    # then the pair parts: the followed contact never reports a non-positive overlap, and
    # stops touching when the full solve does (within one step: 1e-5 of the size)
    fast_status = detect.TOUCHING
    for step in range(400):
        xj = xj + 1e-5 * normal
        args = (np.zeros(3), qi, row_i, si.bounding_radius, xj, qj, row_j, sj.bounding_radius)
        fast, full = np.empty(13), np.empty(13)
        fast_status, _, *_, wx, wy, wz = detect.superquadric_pair(*args, warm, kind, np.empty((15, 4)), fast, False)
        full_status = detect.superquadric_pair(*args, np.zeros(3), detect.WARM_NONE, np.empty((15, 4)), full)[0]
        assert (fast_status == detect.TOUCHING) == (full_status == detect.TOUCHING), step
        if fast_status != detect.TOUCHING:
            break
        assert 0.0 < fast[0] and abs(fast[0] - full[0]) <= 1e-9, step
        warm = np.array([wx, wy, wz])
    assert fast_status != detect.TOUCHING


@pytest.mark.parametrize("blockiness", [4.0, 8.0])
@pytest.mark.parametrize("twist", [0.0, 0.4])
def test_followed_face_contacts_converge_in_chart_coordinates(rng, blockiness, twist):
    """Blocky bodies resting face on face (aligned or twisted about the normal) or on an
    edge, sliding and turning slowly: near the face normals g has near-kinks where plain
    Newton diverges (docs/performance.md); the chart steps (narrow._chart_step) follow the
    contact in a few evaluations, and agree with the full solve and with the independent
    reference."""
    from sqdem.contact import narrow as detect

    e = blockiness
    si = sqdem.Superquadric((1.0, 0.9, 0.7), (e, e))
    sj = sqdem.Superquadric((0.8, 1.0, 0.6), (e, e))
    qi = np.array([1.0, 0.0, 0.0, 0.0])
    tilt = axis_angle_to_quat(rng.standard_normal(3), 2e-3)
    qj = sqdem.rotation.quat_multiply(tilt, axis_angle_to_quat([0.0, 0.0, 1.0], twist))
    u = np.array([0.25, -0.15, 1.0])
    u /= np.linalg.norm(u)
    _, hi = _touching_bracket(si, qi, sj, qj, u, 60)
    xj = u * (hi - 1e-3)
    velocity, spin = np.array([2e-5, -1e-5, 0.0]), rng.standard_normal(3) * 2e-6  # per step: m, rad
    followed = 0
    steps = list(_moving_pair(si, qi, sj, qj, xj, velocity, spin, 40))
    for step, status, _, path, _, fast, full, *_ in steps:
        assert status == detect.TOUCHING
        assert abs(fast[0] - full[0]) <= 1e-9, step
        followed += path == detect.PATH_FOLLOWED
    *_, xj, qj, _ = steps[-1]
    depth, _ = penetration_depth_reference(si, np.zeros(3), qi, sj, xj, qj)
    assert fast[0] == pytest.approx(depth, rel=1e-6)
    assert followed >= 36  # of the 39 followed steps (0 for e = 8 aligned before the chart steps)


def test_persisting_grazing_contact_never_reports_negative_overlap(rng):
    """A pair touching by 1e-12 of its size, followed from a normal 1e-5 rad off: the
    quadratic model predicts a minimum below zero, so the persisting path must hand the
    pair to the full solve rather than report a non-positive overlap (a NaN force)."""
    from sqdem.contact import narrow as detect

    for trial in range(20):
        si = sqdem.Superquadric((1.0, 0.8, 0.6), (4.0, 4.0))
        sj = sqdem.Superquadric((0.7, 0.9, 0.8), (3.0, 5.0))
        qi, qj = random_quaternions(2, rng)
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        lo, _ = _touching_bracket(si, qi, sj, qj, u, 80, hi=3.0)
        xj = u * (lo - 1e-12)
        c = sqdem.detect_contact(si, np.zeros(3), qi, sj, xj, qj)
        assert c is not None and 0 < c.overlap < 1e-10
        off = np.cross(c.normal, rng.standard_normal(3))
        warm = c.normal + 1e-5 * off / np.linalg.norm(off)
        out = np.empty(13)
        row_i, row_j = np.r_[si.semi_axes, si.blockiness], np.r_[sj.semi_axes, sj.blockiness]
        status = detect.superquadric_pair(np.zeros(3), qi, row_i, si.bounding_radius, xj, qj, row_j, sj.bounding_radius,
                                          warm, detect.WARM_NORMAL, np.empty((15, 4)), out, False)[0]  # fmt: skip
        assert status != detect.TOUCHING or out[0] > 0.0, trial
