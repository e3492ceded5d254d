"""Hertz's normal law with LIGGGHTS-type damping (the default normal law).

F = 4/3 E* sqrt(R* delta) delta + gamma_n d(delta)/dt, clipped at zero (the force never
turns tensile: where damping would pull, the bodies part), with
gamma_n = 2 sqrt(5/6) |beta| sqrt(2 E* sqrt(R* delta) m*). In units of the impact the
collision obeys x'' = -x^(3/2) - sqrt(5) |beta| x^(1/4) x', so the restitution depends on
beta alone (sqdem.contact.laws.damping). The tangential spring (mindlin) goes with it
as k_t = 8 G* sqrt(R* delta).

Parameters: E* (1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j), beta from the pair's
restitution ("calibrated": the simulated collision rebounds at exactly that restitution;
"liggghts": LIGGGHTS' closed form, kept to reproduce LIGGGHTS runs)."""

from __future__ import annotations

import math
from functools import lru_cache

from numba import njit

from ...materials import effective_modulus
from . import damping

SQRT_5_6 = math.sqrt(5.0 / 6.0)
#: the tangential damping goes as this factor x |beta| sqrt(k_t m*)
TANGENTIAL_DAMPING = 2.0 * SQRT_5_6


def dimensionless_force(x: float, v: float, b: float) -> float:
    """The collision's force in units of the impact: x^(3/2) + sqrt(5) b x^(1/4) v (x >= 0)."""
    c = math.sqrt(5.0) * b
    xp = max(x, 0.0)
    return xp**1.5 + c * xp**0.25 * v


@lru_cache(maxsize=256)
def damping_beta(restitution: float, mode: str = "calibrated") -> float:
    """beta (<= 0) for the normal restitution in (0, 1] (see the module docstring)."""
    return damping.beta(restitution, mode, dimensionless_force)


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """E* and beta of materials a and b."""
    return {"e_star": effective_modulus(a.youngs_modulus, a.poisson_ratio, b.youngs_modulus, b.poisson_ratio),
            "beta": damping_beta(pair_property("restitution"), settings.damping)}  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def damped_force(overlap, overlap_rate, r_eff, e_eff, m_eff, beta):
    """The spring's and the dashpot's normal force (N; negative where the dashpot pulls
    harder than the spring pushes): overlap (m), overlap_rate d(overlap)/dt (m/s, > 0 while
    approaching), r_eff (m), e_eff = E* (Pa), m_eff (kg), beta (<= 0)."""
    root = math.sqrt(r_eff * overlap)
    elastic = 4.0 / 3.0 * e_eff * root * overlap
    gamma = damping_factor(beta) * math.sqrt(2.0 * e_eff * root * m_eff)
    return elastic + gamma * overlap_rate


@njit(cache=True, error_model="numpy", inline="always")
def normal_force_magnitude(overlap, overlap_rate, r_eff, e_eff, m_eff, beta):
    """Normal force magnitude (N, >= 0): damped_force clipped at zero."""
    return max(damped_force(overlap, overlap_rate, r_eff, e_eff, m_eff, beta), 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def damping_factor(beta):
    """The damping rule's factor: a mode of stiffness k and inertia m is damped by
    gamma = damping_factor sqrt(k m) (the normal one here, the patch's rocking in
    contact.patch)."""
    return 2.0 * SQRT_5_6 * (-beta)


@njit(cache=True, error_model="numpy", inline="always")
def force(geometry, overlap_rate, params):
    """(normal force (N, >= 0), tangential stiffness scale sqrt(R* delta) (m), tangential damping factor)."""
    fn = normal_force_magnitude(geometry.overlap, overlap_rate, geometry.r_eff, params.e_star, geometry.m_eff,
                                params.beta)  # fmt: skip
    return fn, math.sqrt(geometry.r_eff * geometry.overlap), TANGENTIAL_DAMPING


@njit(cache=True, error_model="numpy", inline="always")
def tensile_force(geometry, overlap_rate, params):
    """As force, not clipped: the damped force may pull at the end of a contact
    (LIGGGHTS' default, limitForce off)."""
    fn = damped_force(geometry.overlap, overlap_rate, geometry.r_eff, params.e_star, geometry.m_eff, params.beta)
    return fn, math.sqrt(geometry.r_eff * geometry.overlap), TANGENTIAL_DAMPING


def reference(r_eff: float, e_eff: float, m_eff: float, speed: float) -> tuple[float, float]:
    """Undamped Hertz impact, analytic: (maximum overlap (m), contact duration (s)).

    delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5); t_c = 2.94328 delta_max / v
    (Johnson, Contact Mechanics, 1985, section 11.4)."""
    delta_max = (15.0 * m_eff * speed**2 / (16.0 * e_eff * math.sqrt(r_eff))) ** 0.4
    return delta_max, 2.94328 * delta_max / speed
