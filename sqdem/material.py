"""Materials: elastic and frictional properties of particle groups and walls (SI)."""

from __future__ import annotations

import math
from dataclasses import dataclass


def _check(name: str, value: float, lo: float, hi: float, lo_open: bool, hi_open: bool, text: str) -> float:
    value = float(value)
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        raise ValueError(f"{name} = {value!r} is out of range: it must be {text}")
    return value


@dataclass(frozen=True)
class Material:
    """Material of a particle group or a wall.

    density : kg/m^3, > 0
    youngs_modulus : Pa, > 0
    poisson_ratio : in (-1, 0.5)
    restitution : normal coefficient of restitution, in (0, 1]
    friction : Coulomb sliding friction coefficient, >= 0
    rolling_friction : rolling resistance coefficient, >= 0 (0 = off)
    """

    density: float
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction: float
    rolling_friction: float = 0.0

    def __post_init__(self) -> None:
        inf = math.inf
        checks = {
            "density": (0.0, inf, True, True, "finite and > 0 (kg/m^3)"),
            "youngs_modulus": (0.0, inf, True, True, "finite and > 0 (Pa)"),
            "poisson_ratio": (-1.0, 0.5, True, True, "in (-1, 0.5)"),
            "restitution": (0.0, 1.0, True, False, "in (0, 1]"),
            "friction": (0.0, inf, False, True, "finite and >= 0"),
            "rolling_friction": (0.0, inf, False, True, "finite and >= 0"),
        }
        for name, (lo, hi, lo_open, hi_open, text) in checks.items():
            object.__setattr__(self, name, _check(name, getattr(self, name), lo, hi, lo_open, hi_open, text))
