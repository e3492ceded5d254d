"""Rolling resistance as an elastic-plastic spring (LIGGGHTS' ``rolling_friction epsd2``).

The couple on j (N m) is a spring in the relative rolling rotation: each step it grows by
k_r w_t dt, where w_t is the tangential part of w = omega_i - omega_j (a wall's angular
velocity for j; twisting about the normal does not load it) and k_r = k_t R*^2 (k_t the
tangential spring's stiffness, 8 G* scale: Mindlin's), and it is capped at mu_r |F_n| R*,
where the spring slips (Iwashita and Oda 1998; Ai et al., Powder Technol. 206, 2011,
model C without its dashpot, as LIGGGHTS' epsd2). It acts as -m on i and +m on j. A body
below the cap comes to rest at a finite rolling angle instead of chattering as under the
constant torque (contact.laws.rolling); without a dashpot its rolling oscillation is not
damped. The spring lives in the contact state's STATE_ROLLING columns. Parameter: the
pair's rolling_friction mu_r."""

from __future__ import annotations

import math

from numba import njit

from .records import STATE_ROLLING


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """The rolling friction coefficient of materials a and b."""
    return {"rolling_friction": pair_property("rolling_friction")}


@njit(cache=True, error_model="numpy", inline="always")
def torque(geometry, motion, normal_force, scale, params, state, row, dt):
    """The couple on j (N m); updates the spring state[row, STATE_ROLLING:+3] in place."""
    r = STATE_ROLLING
    mu_r = params.rolling_friction
    if not mu_r > 0.0:
        state[row, r] = 0.0
        state[row, r + 1] = 0.0
        state[row, r + 2] = 0.0
        return 0.0, 0.0, 0.0
    nx, ny, nz = geometry.nx, geometry.ny, geometry.nz
    wn = motion.wx * nx + motion.wy * ny + motion.wz * nz
    k_r = 8.0 * params.g_star * scale * geometry.r_rolling * geometry.r_rolling
    mx = state[row, r] + k_r * (motion.wx - wn * nx) * dt
    my = state[row, r + 1] + k_r * (motion.wy - wn * ny) * dt
    mz = state[row, r + 2] + k_r * (motion.wz - wn * nz) * dt
    magnitude = math.sqrt(mx * mx + my * my + mz * mz)
    cap = mu_r * normal_force * geometry.r_rolling
    if magnitude > cap:
        factor = cap / magnitude
        mx, my, mz = mx * factor, my * factor, mz * factor
    state[row, r] = mx
    state[row, r + 1] = my
    state[row, r + 2] = mz
    return mx, my, mz
