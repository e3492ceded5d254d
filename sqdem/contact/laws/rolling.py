"""Rolling resistance as a constant directional torque (LIGGGHTS' ``rolling_friction cdt``).

The couple (N m) of magnitude mu_r F_n R* along the relative angular velocity
w = omega_i - omega_j (a wall's angular velocity for j; zero when w = 0); it acts as -m on i
and +m on j. Parameter: the pair's rolling_friction mu_r."""

from __future__ import annotations

import math

from numba import njit


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """The rolling friction coefficient of materials a and b."""
    return {"rolling_friction": pair_property("rolling_friction")}


@njit(cache=True, error_model="numpy", inline="always")
def torque(geometry, motion, normal_force, scale, params, state, row, dt):
    """The couple on j (N m); the lever is geometry.r_rolling (no state)."""
    mu_r = params.rolling_friction
    if not mu_r > 0.0:
        return 0.0, 0.0, 0.0
    magnitude = mu_r * normal_force * geometry.r_rolling
    wx, wy, wz = motion.wx, motion.wy, motion.wz
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    return magnitude * wx / w, magnitude * wy / w, magnitude * wz / w
