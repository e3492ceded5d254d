"""Cohesion by LIGGGHTS' simplified JKR model (``cohesion sjkr``).

An attractive normal force F_c = k_c A while the bodies overlap, with k_c the cohesion
energy density (J/m^3) and A = 2 pi R* delta the area of the intersection circle of two
spheres of radius R* overlapping by delta, to first order in delta (the same R* as the
Hertz law's). It adds to the normal law's repulsion: F_n = F_Hertz - F_c, attractive where
F_c wins; it vanishes as delta -> 0, so a pair parts where the net force has pulled it to
zero overlap. Coulomb's limit and rolling resistance keep using the repulsive part
(LIGGGHTS' ``tangential_reduce on``). With Hertz' repulsion the largest net attraction,
the pull-off force, is (2/3) pi^3 R*^2 k_c^3 / E*^2 at delta = pi^2 R* k_c^2 / E*^2.

Parameter: the pair's cohesion_energy_density (sqdem.Material; mixed as the geometric mean,
overridable with Simulation.set_pair; a wall uses its material's)."""

from __future__ import annotations

import math

from numba import njit


def pair_parameters(a, b, pair_property, settings) -> dict[str, float]:
    """The cohesion energy density of materials a and b (J/m^3)."""
    return {"cohesion_energy_density": pair_property("cohesion_energy_density")}


@njit(cache=True, error_model="numpy", inline="always")
def force(geometry, params):
    """The attractive force (N, >= 0)."""
    return params.cohesion_energy_density * 2.0 * math.pi * geometry.r_eff * geometry.overlap


def pull_off_force(r_eff: float, e_star: float, energy_density: float) -> float:
    """The largest net attraction (N) of Hertz' repulsion plus this cohesion."""
    return 2.0 / 3.0 * math.pi**3 * r_eff**2 * energy_density**3 / e_star**2
