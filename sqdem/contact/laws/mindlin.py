"""Mindlin's tangential spring with damping and Coulomb's limit (LIGGGHTS' ``tangential
history``).

The spring s (m, the relative tangential displacement of j, per-contact state) is turned
into the current tangent plane with its length kept, then stretched by the tangential
relative velocity times dt; the force is -k_t s - gamma_t v_t with k_t = 8 G* x (the normal
law's tangential scale) and gamma_t = (the normal law's factor) |beta| sqrt(k_t m*); past
mu F_n it slides: the force is capped at mu F_n and the spring reset to match.

Parameters: G* (1/G* = (2 - nu_i)/G_i + (2 - nu_j)/G_j) and the pair's friction mu."""

from __future__ import annotations

import math

from numba import njit

from ...materials import effective_shear_modulus


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """G* and the friction coefficient of materials a and b."""
    return {"g_star": effective_shear_modulus(a.youngs_modulus, a.poisson_ratio, b.youngs_modulus, b.poisson_ratio),
            "friction": pair_property("friction")}  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def force(geometry, motion, vn, fn, scale, damping_factor, params, state, row, dt):
    """Tangential force (N) on j; updates the spring state[row, 0:3] (m) in place (rows,
    not views, keep the loop free of reference counting). vn is the normal relative
    velocity (m/s), fn the normal force the limit applies to (N)."""
    nx, ny, nz = geometry.nx, geometry.ny, geometry.nz
    mu = params.friction
    if mu <= 0.0:
        state[row, 0] = 0.0
        state[row, 1] = 0.0
        state[row, 2] = 0.0
        return 0.0, 0.0, 0.0
    tx, ty, tz = motion.vx - vn * nx, motion.vy - vn * ny, motion.vz - vn * nz  # tangential relative velocity
    sx, sy, sz = state[row, 0], state[row, 1], state[row, 2]
    old = math.sqrt(sx * sx + sy * sy + sz * sz)
    sn = sx * nx + sy * ny + sz * nz
    sx, sy, sz = sx - sn * nx, sy - sn * ny, sz - sn * nz
    new = math.sqrt(sx * sx + sy * sy + sz * sz)
    if new > 0.0:
        sx, sy, sz = sx * (old / new), sy * (old / new), sz * (old / new)
    sx, sy, sz = sx + tx * dt, sy + ty * dt, sz + tz * dt
    kt = 8.0 * params.g_star * scale
    gamma_t = damping_factor * (-params.beta) * math.sqrt(kt * geometry.m_eff)
    ftx, fty, ftz = -kt * sx - gamma_t * tx, -kt * sy - gamma_t * ty, -kt * sz - gamma_t * tz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    limit = mu * fn
    if ft > limit:  # sliding: cap at mu F_n and reset the spring to match (as LIGGGHTS)
        ratio = limit / ft
        ftx, fty, ftz = ftx * ratio, fty * ratio, ftz * ratio
        if kt > 0.0:
            sx, sy, sz = -(ftx + gamma_t * tx) / kt, -(fty + gamma_t * ty) / kt, -(ftz + gamma_t * tz) / kt
    state[row, 0] = sx
    state[row, 1] = sy
    state[row, 2] = sz
    return ftx, fty, ftz
