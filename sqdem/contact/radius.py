"""The effective radius R* of a contact: from the surfaces' curvature at the contact (or
the volume-equivalent radius), taken when the contact starts and held for its life.

Hertz's law is the gradient of the elastic energy 8/15 E* sqrt(R) delta^(5/2) only for a
fixed R, so letting R follow the contact point would create or destroy energy (1-5% in
oblique collisions of blocky particles). Where the geometry has changed materially (a
contact sliding from an edge onto a face), the current radius differs from the held one
by more than RADIUS_REFRESH_FACTOR, and it is taken instead."""

from __future__ import annotations

import math

from numba import njit

from .laws.records import STATE_RADIUS
from .narrow import VERIFY_INTERVAL
from .pairloop import stagger
from .support import body_hessian_forms, is_sphere, tangent_basis

RADIUS_CURVATURE = 0
RADIUS_VOLUME_EQUIVALENT = 1
#: contact_radius names of the modes
RADIUS_MODES = {"curvature": RADIUS_CURVATURE, "volume_equivalent": RADIUS_VOLUME_EQUIVALENT}
#: principal radii of curvature are clamped to these multiples of the least / largest semi-axis:
#: flat faces and sharp edges keep a finite stiffness
CURVATURE_RADIUS_LIMITS = (0.01, 10.0)
#: a held contact radius is re-evaluated when the current one differs from it by more than this factor
RADIUS_REFRESH_FACTOR = 2.0
#: the least 1 + c r in a wall contact's effective radius r / sqrt(1 + c r) (c = -1/R in a
#: drum): a blocky particle's Gaussian radius at a face can exceed the drum's radius
MIN_WALL_CURVATURE_FACTOR = 0.25


@njit(cache=True, error_model="numpy")
def surface_radius(q, s, nx, ny, nz, r_volume, mode):
    """Radius (m) of body (orientation q, shape s = (a, b, c, e1, e2)) at the surface point
    whose outward normal is the world unit n.

    mode RADIUS_CURVATURE: the Gaussian radius sqrt(rho1 rho2) of the principal radii of
    curvature there (the eigenvalues of the support function's Hessian in the tangent
    plane), each clamped to CURVATURE_RADIUS_LIMITS so that stiffness stays finite on flat
    faces and sharp edges; exact (= r) for spheres. mode RADIUS_VOLUME_EQUIVALENT:
    r_volume, LIGGGHTS' default, blind to where the contact is."""
    if mode == RADIUS_VOLUME_EQUIVALENT:
        return r_volume
    if is_sphere(s):
        return s[0]
    t1x, t1y, t1z, t2x, t2y, t2z = tangent_basis(nx, ny, nz)
    h11, h12, h22 = body_hessian_forms(q, s, nx, ny, nz, t1x, t1y, t1z, t2x, t2y, t2z, False)
    # principal radii: the eigenvalues of the 2 x 2 tangent Hessian, each clamped
    half_trace = 0.5 * (h11 + h22)
    root = math.sqrt(max(0.25 * (h11 - h22) ** 2 + h12 * h12, 0.0))
    lo = CURVATURE_RADIUS_LIMITS[0] * min(s[0], s[1], s[2])
    hi = CURVATURE_RADIUS_LIMITS[1] * max(s[0], s[1], s[2])
    rho1 = min(max(half_trace + root, lo), hi)
    rho2 = min(max(half_trace - root, lo), hi)
    return math.sqrt(rho1 * rho2)


@njit(cache=True, error_model="numpy", inline="always")
def row_radius(q, i, s, nx, ny, nz, r_volume, mode):
    """surface_radius of row i (a sphere's radius directly; the orientation passed as a
    tuple, not an array view, to keep reference counting out of the loop)."""
    if mode == RADIUS_CURVATURE and is_sphere(s):
        return s[0]
    return surface_radius((q[i, 0], q[i, 1], q[i, 2], q[i, 3]), s, nx, ny, nz, r_volume[i], mode)


@njit(cache=True, error_model="numpy", inline="always")
def radius_due(state, row, step, keys):
    """Whether contact ``row`` needs its current radius this step (for held_radius): when
    it starts, and every VERIFY_INTERVAL steps (staggered by the ids in keys[row], see
    pairloop.stagger) to catch a material change; the curvature's Hessian costs more than
    the force itself."""
    return state[row, STATE_RADIUS] <= 0.0 or (stagger(keys, row) + step) % VERIFY_INTERVAL == 0


@njit(cache=True, error_model="numpy", inline="always")
def held_radius(state, row, r_now):
    """Effective radius (m) contact ``row`` uses, and 1 if a held radius was refreshed, else 0
    (see the module docstring)."""
    held = state[row, STATE_RADIUS]
    if held > 0.0 and r_now <= RADIUS_REFRESH_FACTOR * held and held <= RADIUS_REFRESH_FACTOR * r_now:
        return held, 0
    state[row, STATE_RADIUS] = r_now
    return r_now, 1 if held > 0.0 else 0


@njit(cache=True, error_model="numpy", inline="always")
def wall_radius(r_particle, curvature):
    """Effective radius (m) of a particle of radius r at a wall of ``curvature`` c (1/m):
    Hertz's equivalent radius, the geometric mean of the two principal relative radii,
    r / sqrt(1 + c r) (Johnson, Contact Mechanics, 1985, 4.2). In a drum the particle's
    radius can exceed the drum's along the axis, where the relative curvature is the
    particle's alone: the factor is kept >= MIN_WALL_CURVATURE_FACTOR, so R* <= 2 r."""
    factor = max(1.0 + curvature * r_particle, MIN_WALL_CURVATURE_FACTOR)
    return r_particle / math.sqrt(factor)
