"""Materials (SI): the properties of particle groups and walls, the rules that mix two
materials' properties into a pair's, per-pair overrides, the material table the contact
laws read, and the time-step guidance that follows from the materials."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import astuple, dataclass, fields

import numpy as np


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
    cohesion_energy_density : J/m^3, >= 0 (0 = off): the simplified JKR cohesion's k_c
        (sqdem.contact.laws.cohesion)
    """

    density: float
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction: float
    rolling_friction: float = 0.0
    cohesion_energy_density: float = 0.0

    def __post_init__(self) -> None:
        inf = math.inf
        checks = {
            "density": (0.0, inf, True, True, "finite and > 0 (kg/m^3)"),
            "youngs_modulus": (0.0, inf, True, True, "finite and > 0 (Pa)"),
            "poisson_ratio": (-1.0, 0.5, True, True, "in (-1, 0.5)"),
            "restitution": (0.0, 1.0, True, False, "in (0, 1]"),
            "friction": (0.0, inf, False, True, "finite and >= 0"),
            "rolling_friction": (0.0, inf, False, True, "finite and >= 0"),
            "cohesion_energy_density": (0.0, inf, False, True, "finite and >= 0 (J/m^3)"),
        }
        for name, (lo, hi, lo_open, hi_open, text) in checks.items():
            object.__setattr__(self, name, _check(name, getattr(self, name), lo, hi, lo_open, hi_open, text))


#: the material properties a pair mixes (geometric mean) and Simulation.set_pair may override
PAIR_PROPERTIES = ("restitution", "friction", "rolling_friction", "cohesion_energy_density")


def effective_modulus(e_i: float, nu_i: float, e_j: float, nu_j: float) -> float:
    """E* (Pa): 1/E* = (1 - nu_i^2)/E_i + (1 - nu_j^2)/E_j."""
    return 1.0 / ((1.0 - nu_i**2) / e_i + (1.0 - nu_j**2) / e_j)


def effective_shear_modulus(e_i: float, nu_i: float, e_j: float, nu_j: float) -> float:
    """G* (Pa): 1/G* = (2 - nu_i)/G_i + (2 - nu_j)/G_j, G = E / (2 (1 + nu)) (Mindlin)."""
    g_i, g_j = e_i / (2.0 * (1.0 + nu_i)), e_j / (2.0 * (1.0 + nu_j))
    return 1.0 / ((2.0 - nu_i) / g_i + (2.0 - nu_j) / g_j)


def rayleigh_time(radius: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time (s), the time a Rayleigh surface wave needs to cross a particle:
    pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (Li, Xu & Thornton, Powder Technol. 160, 219,
    2005). The usual DEM rule keeps dt below 10-20% of it."""
    shear = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


class MaterialTable:
    """The materials of a simulation (each once, by value), the pair overrides, and the
    table of every pair's contact-law parameters (rebuilt when either changes)."""

    def __init__(self) -> None:
        self.materials: list[Material] = []
        self.overrides: dict[tuple[str, int, int], float] = {}
        self._table: tuple[object, np.ndarray] | None = None  # (what it was built for, table)
        #: counts the changes (a material added, an override set): what was derived from an
        #: earlier revision is stale
        self.revision = 0

    def __len__(self) -> int:
        return len(self.materials)

    def __getitem__(self, k: int) -> Material:
        return self.materials[k]

    def index(self, material: Material) -> int:
        """The index of ``material`` (added if new)."""
        if not isinstance(material, Material):
            raise ValueError(f"material = {material!r} must be a sqdem.Material")
        for k, m in enumerate(self.materials):
            if m == material:
                return k
        self.materials.append(material)
        self._table = None
        self.revision += 1
        return len(self.materials) - 1

    def set_pair(self, a: int, b: int, **values: float | None) -> None:
        """Override the mixing rule of materials a and b for the PAIR_PROPERTIES given (None: keep)."""
        key = (min(a, b), max(a, b))
        for name, value in values.items():
            if value is None:
                continue
            if name not in PAIR_PROPERTIES:
                raise ValueError(f"{name!r} is not a pair property: one of {PAIR_PROPERTIES}")
            value = float(value)
            if name == "restitution":
                if not (math.isfinite(value) and 0.0 < value <= 1.0):
                    raise ValueError(f"restitution = {value!r} is out of range: it must be in (0, 1]")
            elif not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} = {value!r} is out of range: it must be finite and >= 0")
            self.overrides[(name, *key)] = value
        self._table = None
        self.revision += 1

    def pair_property(self, name: str, a: int, b: int) -> float:
        """A PAIR_PROPERTIES value between materials a and b: an override if set, else the
        geometric mean of the two materials' values."""
        key = (name, min(a, b), max(a, b))
        if key in self.overrides:
            return self.overrides[key]
        return math.sqrt(getattr(self.materials[a], name) * getattr(self.materials[b], name))

    def any_pair(self, name: str) -> bool:
        """Whether some pair of materials has a non-zero ``name`` (a law part is then needed)."""
        m = len(self.materials)
        return any(self.pair_property(name, a, b) > 0.0 for a in range(m) for b in range(m))

    def table(self, law, settings, fields_: Iterable[str]) -> np.ndarray:
        """(len(fields_), m, m): each pair's parameters of ``law`` (a contact.laws.ContactLaw)
        under ``settings``, in the order of ``fields_`` (0 where no part sets one)."""
        names = tuple(fields_)
        built_for = (law, settings, names, len(self.materials))
        if self._table is None or self._table[0] != built_for:
            m = len(self.materials)
            table = np.zeros((len(names), m, m))
            for a, ma in enumerate(self.materials):
                for b, mb in enumerate(self.materials):
                    values = law.pair_parameters(ma, mb, self._lookup(a, b), settings)
                    for k, name in enumerate(names):
                        table[k, a, b] = values.get(name, 0.0)
            self._table = (built_for, table)
        return self._table[1]

    def _lookup(self, a: int, b: int) -> Callable[[str], float]:
        return lambda name: self.pair_property(name, a, b)

    # -- checkpoints -------------------------------------------------------------------------
    def rows(self) -> np.ndarray:
        """The materials as rows of their fields (for checkpoints)."""
        return np.array([astuple(m) for m in self.materials], dtype=float).reshape(-1, len(fields(Material)))

    def overrides_json(self) -> str:
        return json.dumps([[*k, v] for k, v in self.overrides.items()])

    @classmethod
    def from_rows(cls, rows: np.ndarray, overrides_json: str) -> MaterialTable:
        """The table of :meth:`rows` and :meth:`overrides_json` ."""
        out = cls()
        out.materials = [Material(*r) for r in np.asarray(rows, dtype=float)]
        out.overrides = {(k[0], int(k[1]), int(k[2])): float(k[3]) for k in json.loads(overrides_json)}
        return out


def time_step_guidance(kinds, dt: float, impact_speed: float, contact_time) -> dict[str, float]:
    """Time scales (s) of the (shape, material) ``kinds`` present: the smallest Rayleigh time
    (each shape's smallest semi-axis as the radius, conservative for non-spheres), the
    shortest contact between equal particles (volume-equivalent radius) at
    ``impact_speed`` (m/s) by ``contact_time(R*, E*, m*, speed)``, and dt as fractions of both."""
    kinds = list(kinds)
    if not kinds:
        return {}
    t_rayleigh, t_contact = math.inf, math.inf
    for shape, mat in kinds:
        t_rayleigh = min(t_rayleigh, rayleigh_time(min(shape.semi_axes), mat.density, mat.youngs_modulus,
                                                   mat.poisson_ratio))  # fmt: skip
        r = (3.0 * shape.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
        e_star = effective_modulus(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus, mat.poisson_ratio)
        t_contact = min(t_contact, contact_time(r / 2, e_star, shape.mass(mat.density) / 2, impact_speed))
    return {"rayleigh_time": t_rayleigh, "hertz_time": t_contact, "dt_over_rayleigh": dt / t_rayleigh,
            "dt_over_hertz": dt / t_contact}  # fmt: skip
