"""The "off" rolling and cohesion laws: no couple, no attraction (compiled away)."""

from __future__ import annotations

from numba import njit


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """No parameters."""
    return {}


@njit(cache=True, error_model="numpy", inline="always")
def force(geometry, params):
    """No attractive force (N)."""
    return 0.0


@njit(cache=True, error_model="numpy", inline="always")
def torque(geometry, motion, normal_force, scale, params, state, row, dt):
    """No couple (N m)."""
    return 0.0, 0.0, 0.0
