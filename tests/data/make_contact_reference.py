"""Regenerate tests/data/contact_reference.npz: random superquadric pairs with their
penetration depth and normal computed by tests/reference.py's independent solver (dense
direction grid + scipy Nelder-Mead on the support-function duality, DESIGN.md §6).

Configurations: random shapes (e1, e2 in [2, 20], aspect ratios up to 5:1), uniformly
random orientations, j placed along a random direction at a target depth (log-uniform
from 1e-7 to 5% of the smaller semi-axis) or a target gap (separated pairs); sqdem only
helps place the pairs (a bisection to the touching distance), the stored truth is the
reference solver's. Plus families: blocky e = 20 face-to-face and edge-to-face, 5:1
needles, near-touching pairs. Slow: a few minutes.

    python tests/data/make_contact_reference.py
"""

import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import sqdem  # noqa: E402
from sqdem.rotation import axis_angle_to_quat, quat_multiply, random_quaternions  # noqa: E402
from tests.reference import penetration_depth_reference  # noqa: E402

rng = np.random.default_rng(20261214)


def random_shape(max_aspect=5.0):
    e1, e2 = (rng.choice([2.0, 3.0, 4.0, 6.0, 10.0, 20.0]) if rng.random() < 0.5 else rng.uniform(2, 20)
              for _ in range(2))  # fmt: skip
    base = rng.uniform(0.5, 1.0)
    axes = base * rng.uniform(1.0, max_aspect ** (1 / 2), 3)
    axes[rng.integers(3)] *= rng.uniform(1.0, max_aspect ** (1 / 2))
    axes = np.minimum(axes, axes.min() * max_aspect)
    return sqdem.Superquadric(tuple(axes), (e1, e2))


def touching_distance(si, qi, sj, qj, u):
    lo, hi = 0.0, si.bounding_radius + sj.bounding_radius
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        if sqdem.detect_contact(si, [0, 0, 0], qi, sj, u * mid, qj) is None:
            hi = mid
        else:
            lo = mid
    return hi


def place(si, qi, sj, qj, depth, u=None):
    """x_j along u at about the given depth (> 0) or gap (< 0), in metres."""
    if u is None:
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
    s0 = touching_distance(si, qi, sj, qj, u)
    c = sqdem.detect_contact(si, [0, 0, 0], qi, sj, u * s0 * (1 - 1e-12), qj)
    cos = max(abs(c.normal @ u), 0.05) if c is not None else 1.0
    return u * (s0 - depth / cos)


cases = []


def add(family, si, qi, sj, qj, xj):
    depth, normal = penetration_depth_reference(si, np.zeros(3), qi, sj, xj, qj)
    cases.append((family, si, qi, sj, qj, xj, depth, normal))


for _ in range(1000):  # random overlapping pairs
    si, sj = random_shape(), random_shape()
    qi, qj = random_quaternions(2, rng)
    smin = min(si.semi_axes + sj.semi_axes)
    add("random", si, qi, sj, qj, place(si, qi, sj, qj, 10 ** rng.uniform(-7, np.log10(0.05)) * smin))
for _ in range(200):  # random separated pairs
    si, sj = random_shape(), random_shape()
    qi, qj = random_quaternions(2, rng)
    smin = min(si.semi_axes + sj.semi_axes)
    add("separated", si, qi, sj, qj, place(si, qi, sj, qj, -(10 ** rng.uniform(-7, -2)) * smin))
for _ in range(60):  # near-touching, both sides of zero
    si, sj = random_shape(), random_shape()
    qi, qj = random_quaternions(2, rng)
    smin = min(si.semi_axes + sj.semi_axes)
    add("near-touching", si, qi, sj, qj, place(si, qi, sj, qj, rng.choice([-1, 1]) * 10 ** rng.uniform(-9, -7) * smin))
cube = sqdem.Superquadric((1.0, 1.0, 1.0), (20.0, 20.0))
brick = sqdem.Superquadric((1.0, 0.6, 0.4), (20.0, 20.0))
for k in range(60):  # blocky face to face, small tilts and offsets
    tilt = axis_angle_to_quat(rng.standard_normal(3), rng.uniform(0, 0.05))
    qi = random_quaternions(1, rng)[0]
    qj = quat_multiply(qi, tilt)
    si, sj = (cube, cube) if k % 2 else (cube, brick)
    r = sqdem.rotation_matrix(qi)
    u = r @ np.array([1.0, rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)])
    u /= np.linalg.norm(u)
    add("blocky-face", si, qi, sj, qj, place(si, qi, sj, qj, 10 ** rng.uniform(-7, -1.5) * 0.4, u))
for k in range(60):  # blocky edge (rotated 45 degrees) to face
    qi = random_quaternions(1, rng)[0]
    qj = quat_multiply(qi, axis_angle_to_quat([0, 0, 1.0], np.pi / 4 + rng.uniform(-0.05, 0.05)))
    si, sj = cube, (cube if k % 2 else brick)
    add("blocky-edge", si, qi, sj, qj, place(si, qi, sj, qj, 10 ** rng.uniform(-7, -1.5) * 0.4))
needle = sqdem.Superquadric((0.2, 0.2, 1.0), (2.0, 2.0))
blocky_needle = sqdem.Superquadric((0.2, 0.2, 1.0), (10.0, 4.0))
for k in range(60):  # 5:1 needles, random and nearly parallel
    si, sj = (needle, blocky_needle) if k % 2 else (blocky_needle, blocky_needle)
    qi = random_quaternions(1, rng)[0]
    qj = random_quaternions(1, rng)[0] if k % 3 else quat_multiply(qi, axis_angle_to_quat(rng.standard_normal(3), 0.02))
    add("needle", si, qi, sj, qj, place(si, qi, sj, qj, 10 ** rng.uniform(-7, -1.5) * 0.2))

out = pathlib.Path(__file__).parent / "contact_reference.npz"
np.savez_compressed(
    out,
    family=np.array([c[0] for c in cases]),
    shape_i=np.array([[*c[1].semi_axes, *c[1].blockiness] for c in cases]),
    q_i=np.array([c[2] for c in cases]),
    shape_j=np.array([[*c[3].semi_axes, *c[3].blockiness] for c in cases]),
    q_j=np.array([c[4] for c in cases]),
    x_j=np.array([c[5] for c in cases]),
    depth=np.array([c[6] for c in cases]),
    normal=np.array([c[7] for c in cases]),
)
print(f"wrote {len(cases)} cases to {out}")
