"""Oriented bounding boxes of superquadrics (half extents a, b, c): the separating-axis
test of two boxes, a cheap rejection before the narrow phase and a source of starting
directions for it (Gottschalk, Lin & Manocha, SIGGRAPH 1996: the 15 axes)."""

from __future__ import annotations

import math

from numba import njit

from ..rotation import rotate_scalar

#: a cross product of two box axes shorter than this (unit vectors) is a degenerate SAT axis (parallel edges)
PARALLEL_AXES_SINE = 1e-9
#: boxes count as separated along an axis only beyond this fraction of the pair's size (round-off)
SEPARATION_TOL = 1e-12


@njit(cache=True, error_model="numpy")
def obb_axes_overlap(qi, si, qj, sj, dx, dy, dz, axes_out):
    """Separating-axis test of the two oriented bounding boxes (half extents a, b, c).

    Fills axes_out[k] = (ax, ay, az, overlap along the axis) for the 15 SAT axes
    (degenerate cross products get overlap +inf) and returns True when some axis
    separates the boxes (then the superquadrics are apart too)."""
    # box axes in world: columns of R
    ri = (rotate_scalar(qi[0], qi[1], qi[2], qi[3], 1.0, 0.0, 0.0),
          rotate_scalar(qi[0], qi[1], qi[2], qi[3], 0.0, 1.0, 0.0),
          rotate_scalar(qi[0], qi[1], qi[2], qi[3], 0.0, 0.0, 1.0))  # fmt: skip
    rj = (rotate_scalar(qj[0], qj[1], qj[2], qj[3], 1.0, 0.0, 0.0),
          rotate_scalar(qj[0], qj[1], qj[2], qj[3], 0.0, 1.0, 0.0),
          rotate_scalar(qj[0], qj[1], qj[2], qj[3], 0.0, 0.0, 1.0))  # fmt: skip
    scale = max(si[0], si[1], si[2], sj[0], sj[1], sj[2])
    separated = False
    k = 0
    for kind in range(3):
        for m in range(3 if kind < 2 else 9):
            if kind == 0:
                ax, ay, az = ri[m]
            elif kind == 1:
                ax, ay, az = rj[m]
            else:
                u = ri[m // 3]
                v = rj[m % 3]
                ax = u[1] * v[2] - u[2] * v[1]
                ay = u[2] * v[0] - u[0] * v[2]
                az = u[0] * v[1] - u[1] * v[0]
                length = math.sqrt(ax * ax + ay * ay + az * az)
                if length < PARALLEL_AXES_SINE:
                    axes_out[k, 0] = 0.0
                    axes_out[k, 1] = 0.0
                    axes_out[k, 2] = 0.0
                    axes_out[k, 3] = math.inf
                    k += 1
                    continue
                ax, ay, az = ax / length, ay / length, az / length
            dist = ax * dx + ay * dy + az * dz
            if dist < 0.0:
                ax, ay, az, dist = -ax, -ay, -az, -dist
            rad_i = 0.0
            rad_j = 0.0
            for t in range(3):
                rad_i += si[t] * abs(ri[t][0] * ax + ri[t][1] * ay + ri[t][2] * az)
                rad_j += sj[t] * abs(rj[t][0] * ax + rj[t][1] * ay + rj[t][2] * az)
            overlap = rad_i + rad_j - dist
            axes_out[k, 0] = ax
            axes_out[k, 1] = ay
            axes_out[k, 2] = az
            axes_out[k, 3] = overlap
            if overlap < -SEPARATION_TOL * scale:
                separated = True
            k += 1
    return separated


@njit(cache=True, error_model="numpy", inline="always")
def least_overlap_axis(obb_axes):
    """Index of the SAT axis of least box overlap (obb_axes as filled by obb_axes_overlap)."""
    best = 0
    for k in range(15):
        if obb_axes[k, 3] < obb_axes[best, 3]:
            best = k
    return best
