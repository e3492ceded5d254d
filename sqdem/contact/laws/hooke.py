"""LIGGGHTS' ``hooke`` normal law: a linear spring with linear damping.

F = k_n delta + 2 |beta| sqrt(k_n m*) d(delta)/dt, clipped at zero, with the stiffness
whose maximum overlap at the characteristic impact speed v (``hooke_velocity``, m/s)
equals Hertz's: k_n = 16/15 sqrt(R*) E* (15 m* v^2 / (16 sqrt(R*) E*))^(1/5). The
collision in units of the impact is x'' = -x - 2 |beta| x'. The tangential spring goes
with it as k_t = 4 G*/E* k_n (as for Hertz-Mindlin: 8 G* a = k_n 4 G*/E*)."""

from __future__ import annotations

import math
from functools import lru_cache

from numba import njit

from ...materials import effective_modulus
from . import damping

#: the tangential damping goes as this factor x |beta| sqrt(k_t m*)
TANGENTIAL_DAMPING = 2.0


def dimensionless_force(x: float, v: float, b: float) -> float:
    """The collision's force in units of the impact: x + 2 b v (x >= 0)."""
    return max(x, 0.0) + 2.0 * b * v


@lru_cache(maxsize=256)
def damping_beta(restitution: float, mode: str = "calibrated") -> float:
    """beta (<= 0) for the normal restitution in (0, 1]."""
    return damping.beta(restitution, mode, dimensionless_force)


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """E*, beta and the characteristic impact speed of materials a and b."""
    return {"e_star": effective_modulus(a.youngs_modulus, a.poisson_ratio, b.youngs_modulus, b.poisson_ratio),
            "beta": damping_beta(pair_property("restitution"), settings.damping),
            "hooke_velocity": settings.hooke_velocity}  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def stiffness(r_eff, e_eff, m_eff, velocity):
    """k_n (N/m) for R* (m), E* (Pa), m* (kg) and the characteristic impact ``velocity`` (m/s)."""
    root_r = math.sqrt(r_eff)
    return 16.0 / 15.0 * root_r * e_eff * (15.0 * m_eff * velocity * velocity / (16.0 * root_r * e_eff)) ** 0.2


@njit(cache=True, error_model="numpy", inline="always")
def tensile_force(geometry, overlap_rate, params):
    """(normal force (N; negative where the dashpot pulls harder than the spring pushes),
    tangential stiffness scale k_n / (2 E*) (m), tangential damping factor)."""
    k = stiffness(geometry.r_eff, params.e_star, geometry.m_eff, params.hooke_velocity)
    fn = k * geometry.overlap - 2.0 * params.beta * math.sqrt(k * geometry.m_eff) * overlap_rate
    return fn, k / (2.0 * params.e_star), TANGENTIAL_DAMPING


@njit(cache=True, error_model="numpy", inline="always")
def force(geometry, overlap_rate, params):
    """(normal force (N, >= 0): tensile_force's clipped at zero, its stiffness scale, its
    tangential damping factor)."""
    fn, scale, damping_factor = tensile_force(geometry, overlap_rate, params)
    return max(fn, 0.0), scale, damping_factor
