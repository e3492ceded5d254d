"""The simulation's contact forces and torques against a slow O(N^2) reference (DESIGN.md §8:
"a slow reference path that the fast one is tested against").

A small packing at rest on a plane floor: 10 spheres, ellipsoids and e = 4 superquadrics of
two materials, randomly oriented, neighbours overlapping by 1-5% of their size, most of the
bottom row pressed 1-5% into the floor, the rest apart. At rest (zero velocities) the
damping forces vanish and the tangential springs are not stretched (``run(0)`` evaluates
the current state with unstretched springs), rolling resistance acts only on a relative
rotation, so each contact carries only its Hertz force; with
``contact_radius="volume_equivalent"`` that is F = 4/3 E* sqrt(R* delta) delta with
1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j, R* = r_i r_j / (r_i + r_j) between particles and
R* = r_i on a plane, r = (3V / 4 pi)^(1/3).

The reference uses nothing of sqdem's contact code: every pair of particles (no neighbour
list) is solved by support-function duality (DESIGN.md §6) with the closed-form h(n) and its
gradient from tests/reference.py: g(n) = h_i(n) + h_j(-n) - n.(x_j - x_i) minimised over the
unit sphere by a dense grid and Nelder-Mead, then polished on its stationarity condition.
The contact point is the midpoint of the two support points P_i = x_i + grad h_i(n),
P_j = x_j + grad h_j(-n) (sqdem's convention, DESIGN.md §3); the force is -F n on i and +F n
on j, the torques (P - x) x F. For the plane (unit normal n_w into the particles' side,
through p): delta = h(-n_w) - (x - p).n_w, the deepest point D = x + grad h(-n_w), the force
+F n_w, and the contact point sqdem uses for the torque (sqdem/contact/detect.py,
plane_contact) is the midpoint of D and its projection on the plane, D + delta/2 n_w; the
reference takes the same point (for a force along n_w only the lever arm across n_w counts,
so D would give the same torque).
"""

import math

import numpy as np
import pytest
from scipy import optimize, special

import sqdem

from .reference import (
    _fibonacci_sphere,
    minimise_on_sphere,
    quat_to_matrix_via_products,
    support_gradient,
    support_value,
)

GLASS = sqdem.Material(2500.0, 5e6, 0.3, 0.5, 0.4, rolling_friction=0.1)
RUBBER = sqdem.Material(1100.0, 2e7, 0.45, 0.6, 0.8)
STEEL = sqdem.Material(7800.0, 2e8, 0.3, 0.7, 0.3, rolling_friction=0.05)
#: (shape, material) of the particles, millimetre sized
KINDS = [
    (sqdem.Superquadric.sphere(1.0e-3), GLASS),
    (sqdem.Superquadric.sphere(0.8e-3), RUBBER),
    (sqdem.Superquadric((1.3e-3, 0.8e-3, 0.9e-3)), GLASS),
    (sqdem.Superquadric((0.7e-3, 1.1e-3, 0.9e-3)), RUBBER),
    (sqdem.Superquadric((0.9e-3, 0.9e-3, 0.9e-3), (4.0, 4.0)), GLASS),
    (sqdem.Superquadric((1.1e-3, 0.8e-3, 1.0e-3), (4.0, 4.0)), RUBBER),
]
FLOOR = (np.zeros(3), np.array([0.0, 0.0, 1.0]))


def _random_quaternion(rng):
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def _volume(shape):
    """Volume (m^3) from the corrected eq. 6 (DESIGN.md §2; checked against quadrature in
    test_shape.py): 8abc G(1+1/e1) G(1+2/e1) G(1+1/e2)^2 / (G(1+3/e1) G(1+2/e2))."""
    a, b, c = shape.semi_axes
    e1, e2 = shape.blockiness
    g = special.gamma
    return 8 * a * b * c * g(1 + 1 / e1) * g(1 + 2 / e1) * g(1 + 1 / e2) ** 2 / (g(1 + 3 / e1) * g(1 + 2 / e2))


def _e_star(m1, m2):
    return 1.0 / ((1 - m1.poisson_ratio**2) / m1.youngs_modulus + (1 - m2.poisson_ratio**2) / m2.youngs_modulus)


def _hertz(e_star, r_eff, delta):
    return 4.0 / 3.0 * e_star * math.sqrt(r_eff * delta) * delta


class Body:
    """A particle as the reference sees it: world support value and support point."""

    def __init__(self, shape, material, x, q):
        self.shape, self.material = shape, material
        self.x, self.rot = np.asarray(x, float), quat_to_matrix_via_products(q)
        self.reach = float(np.linalg.norm(shape.semi_axes))  # the bounding box's corner: >= any surface point
        self.r_volume = (3.0 * _volume(shape) / (4.0 * math.pi)) ** (1.0 / 3.0)

    def h(self, n):
        """max over the body of n . (r - x) for world directions n (k, 3)."""
        return support_value(self.shape.semi_axes, self.shape.blockiness, np.atleast_2d(n) @ self.rot)

    def support_point(self, n):
        """x + grad h(n) for one world direction n (the closed form's gradient, tests/reference.py)."""
        return self.x + self.rot @ support_gradient(self.shape.semi_axes, self.shape.blockiness, n @ self.rot)[0]


GRID = _fibonacci_sphere(4000)


def penetration_depth(bi, bj):
    """min over unit n of g(n) = h_i(n) + h_j(-n) - n.(x_j - x_i), and its n (i -> j):
    Nelder-Mead in tangent coordinates (on g in units of the pair's size, so that its
    tolerances are relative) from the centre line and the two best of a dense grid of
    directions, each restarted until it stops moving; the best then polished (_polish)."""
    size = max(bi.shape.semi_axes + bj.shape.semi_axes)
    d = bj.x - bi.x

    def g(n):
        return (bi.h(n) + bj.h(-n) - n @ d) / size

    values = g(GRID)
    starts = [d / np.linalg.norm(d)] + [GRID[k] for k in np.argsort(values)[:2]]
    best = minimise_on_sphere(g, starts, restarts=4, xatol=1e-10, fatol=1e-15, moved=1e-9)
    return _polish(bi, bj, best[1])


def _polish(bi, bj, n0):
    """The minimiser refined by its stationarity condition, which pins it down to round-off
    where the values of g cannot: the gradient of g, P_i - P_j relative to the centres,
    (grad h_i(n) - grad h_j(-n) - d), must be along n (hybr, scipy's MINPACK). Near a flat
    face of a blocky body the support point moves by ~|n_k|^(q-2) per radian of n (q < 2), so
    an n good to the ~1e-8 rad that the values of g resolve would misplace the contact point
    and the torque far more than the comparison allows. Returns (depth (m), normal)."""
    size = max(bi.shape.semi_axes + bj.shape.semi_axes)
    d = bj.x - bi.x
    t1 = np.cross(n0, [1.0, 0.0, 0.0] if abs(n0[0]) < 0.6 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n0, t1)

    def unit(t):
        n = n0 + t[0] * t1 + t[1] * t2
        return n / np.linalg.norm(n)

    def tangential(t):
        n = unit(t)
        r = (bi.support_point(n) - bi.x) - (bj.support_point(-n) - bj.x) - d
        r -= (r @ n) * n
        return [r @ t1 / size, r @ t2 / size]

    sol = optimize.root(tangential, [0.0, 0.0], method="hybr", options={"xtol": 1e-15})
    n = unit(sol.x)
    assert np.abs(tangential(sol.x)).max() < 1e-13 and np.linalg.norm(n - n0) < 1e-5, (sol, n0)
    return bi.h(n)[0] + bj.h(-n)[0] - n @ d, n


def _touching_distance(si, qi, sj, qj, u):
    """The centre distance along unit u at which j starts to touch i (for building the
    packing only; bisection on sqdem.detect_contact)."""
    lo, hi = 0.0, si.bounding_radius + sj.bounding_radius
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sqdem.detect_contact(si, np.zeros(3), qi, sj, u * mid, qj) else (lo, mid)
    return hi


def _packing(rng):
    """(kind indices, positions, orientations): a zigzag row of 7 particles on the floor, each
    overlapping the one before by 1-5% of its size, most of them pressed 1-5% into the floor,
    two lifted off it; then 3 particles on top, each overlapping one of the row by 1-5%."""
    kinds, xs, qs = [], [], []

    def place(k, q, x):
        kinds.append(k)
        xs.append(x)
        qs.append(q)

    def floor_height(k, q, depth):  # centre height with the particle `depth` (m) into the floor
        shape = KINDS[k][0]
        down = support_value(shape.semi_axes, shape.blockiness, (-FLOOR[1] @ quat_to_matrix_via_products(q))[None])
        return down[0] - depth

    for m in range(7):
        k, q = m % len(KINDS), _random_quaternion(rng)
        size = max(KINDS[k][0].semi_axes)
        depth = -0.05 * size if m in (2, 5) else rng.uniform(0.01, 0.05) * size  # two lifted 5% off the floor
        if m == 0:
            place(k, q, np.array([0.0, 0.0, floor_height(k, q, depth)]))
            continue
        angle = (0.6 if m % 2 else -0.6) + rng.uniform(-0.2, 0.2)  # zigzag along +x
        prev_shape, target = KINDS[kinds[-1]][0], floor_height(k, q, depth)
        overlap = rng.uniform(0.01, 0.05) * min(size, max(prev_shape.semi_axes))
        elevation = 0.0
        for _ in range(30):  # the direction from the previous particle whose touching point is at that height
            u = np.array([np.cos(angle) * np.cos(elevation), np.sin(angle) * np.cos(elevation), np.sin(elevation)])
            x = xs[-1] + u * (_touching_distance(prev_shape, qs[-1], KINDS[k][0], q, u) - overlap)
            if abs(x[2] - target) < 1e-9 * size:
                break
            elevation += (target - x[2]) / np.linalg.norm(x - xs[-1])
        place(k, q, x)
    for m, below in enumerate((1, 3, 5)):
        k, q = (m * 2 + 1) % len(KINDS), _random_quaternion(rng)
        u = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 1.0])
        u /= np.linalg.norm(u)
        dist = _touching_distance(KINDS[kinds[below]][0], qs[below], KINDS[k][0], q, u)
        place(k, q, xs[below] + u * (dist - rng.uniform(0.01, 0.05) * max(KINDS[k][0].semi_axes)))
    return kinds, np.array(xs), np.array(qs)


def reference_forces(bodies, floor_material):
    """O(N^2) reference: per body the total force (N) and torque (N m); the touching pairs
    {(i, j): (depth (m), normal)}; the bodies touching the floor; and the smallest |g| / size
    of any pair whose bounding boxes' spheres overlap (how close to grazing the case is)."""
    n = len(bodies)
    force, torque = np.zeros((n, 3)), np.zeros((n, 3))
    pairs, floor, closest = {}, set(), math.inf
    for i in range(n):
        for j in range(i + 1, n):
            bi, bj = bodies[i], bodies[j]
            if np.linalg.norm(bj.x - bi.x) >= bi.reach + bj.reach:
                continue  # farther apart than the corners of the two bounding boxes reach
            depth, normal = penetration_depth(bi, bj)
            closest = min(closest, abs(depth) / max(bi.shape.semi_axes + bj.shape.semi_axes))
            if depth <= 0.0:
                continue
            pairs[(i, j)] = (depth, normal)
            point = 0.5 * (bi.support_point(normal) + bj.support_point(-normal))
            r_eff = bi.r_volume * bj.r_volume / (bi.r_volume + bj.r_volume)
            f = _hertz(_e_star(bi.material, bj.material), r_eff, depth) * normal  # on j
            force[i] -= f
            force[j] += f
            torque[i] += np.cross(point - bi.x, -f)
            torque[j] += np.cross(point - bj.x, f)
    p, nw = FLOOR
    for i, b in enumerate(bodies):
        depth = b.h(-nw)[0] - (b.x - p) @ nw
        if depth <= 0.0:
            continue
        floor.add(i)
        deepest = b.support_point(-nw)
        point = deepest + 0.5 * depth * nw  # midway between the deepest point and its projection on the plane
        f = _hertz(_e_star(b.material, floor_material), b.r_volume, depth) * nw
        force[i] += f
        torque[i] += np.cross(point - b.x, f)
    return force, torque, pairs, floor, closest


#: packings whose contacts include, between e = 4 bodies, one whose normal is within 2e-5 (seed 2) and 6e-6
#: (seed 3) of a face normal in a body's frame: the near-kink regime, where the contact point is ill-conditioned
SEEDS = [2, 3]


@pytest.mark.parametrize("seed", SEEDS)
def test_contact_forces_and_torques_match_brute_force_reference(seed):
    kinds, x, q = _packing(np.random.default_rng(seed))
    sim = sqdem.Simulation(box=((-0.01, -0.01, -0.005), (0.02, 0.02, 0.01)), dt=1e-6, gravity=(0.0, 0.0, 0.0),
                           contact_radius="volume_equivalent")  # fmt: skip
    ids = np.empty(len(kinds), dtype=np.int64)
    for k, (shape, material) in enumerate(KINDS):  # one add per kind; ids map back to the packing's order
        rows = np.flatnonzero(np.asarray(kinds) == k)
        if len(rows):
            ids[rows] = sim.add_particles(shape, material, x[rows], q[rows])
    sim.add_wall(FLOOR[0], FLOOR[1], STEEL)
    sim.run(0)

    bodies = [Body(*KINDS[k], x[i], q[i]) for i, k in enumerate(kinds)]
    ref_force, ref_torque, ref_pairs, ref_floor, closest = reference_forces(bodies, STEEL)
    # the case is what it claims to be: contacts of each kind, overlaps of 1-5%, no pair near
    # grazing (where "touching" would hang on round-off), a contact next to a blocky face normal
    assert len(ref_pairs) >= 9 and 5 <= len(ref_floor) < len(bodies), (ref_pairs, ref_floor)
    assert closest > 1e-3, closest
    depths = np.array([d for d, _ in ref_pairs.values()])
    assert depths.min() > 5e-3 * 0.7e-3 and depths.max() < 0.06 * 1.3e-3
    near_face = min(min(np.abs(n @ bodies[i].rot).min(), np.abs(n @ bodies[j].rot).min())
                    for (i, j), (_, n) in ref_pairs.items()
                    if bodies[i].shape.blockiness[0] > 2 and bodies[j].shape.blockiness[0] > 2)  # fmt: skip
    assert near_face < 1e-4

    # the same contacts, with the same overlaps
    index = {int(v): k for k, v in enumerate(ids)}
    c = sim.contacts
    got_pairs = {tuple(sorted((index[int(a)], index[int(b)]))): o
                 for a, b, o in zip(c["ids_i"], c["ids_j"], c["overlap"], strict=True)}  # fmt: skip
    assert set(got_pairs) == set(ref_pairs)
    assert {index[int(i)] for i in sim.wall_contacts["ids"]} == ref_floor
    for key, (depth, _) in ref_pairs.items():
        assert got_pairs[key] == pytest.approx(depth, rel=1e-8), key

    # the same forces and torques, per particle (rows matched by id). Tolerance: 1e-6 of the
    # largest force (and of it times the largest semi-axis for the torques). Both sides solve
    # the contact to round-off (sqdem: Newton to a tangential gradient of 1e-13 of the size;
    # the reference: its stationarity polish to 1e-13), and they agree to ~1e-13, except
    # next to a blocky face normal, where the support point moves by ~|n_k|^(q-2) per radian
    # of normal and the agreement is 1e-9 (measured; seed 2); 1e-6 leaves room for that
    # conditioning and still catches any wrong radius, modulus, mixing, sign or lever arm
    # (errors of order 1).
    order = np.array([index[int(i)] for i in sim.store.array("id")])
    f, tq = np.empty_like(ref_force), np.empty_like(ref_torque)
    f[order], tq[order] = sim.store.array("f"), sim.store.array("torque")
    f_max = np.abs(ref_force).max()
    size = max(max(shape.semi_axes) for shape, _ in KINDS)
    np.testing.assert_allclose(f, ref_force, rtol=0, atol=1e-6 * f_max)
    np.testing.assert_allclose(tq, ref_torque, rtol=0, atol=1e-6 * f_max * size)
    assert np.abs(ref_torque).max() > 0.05 * f_max * size  # the off-centre contacts of non-spheres do turn them
