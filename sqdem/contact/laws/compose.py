"""Composing a contact law from its parts, and the records it reads."""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from numba import njit

from ..._jit import specialise
from .. import patch
from . import cohesion, epsd2, hertz, hooke, mindlin, off, rolling
from .records import PairParams

#: the registered parts, by the name a simulation or a case file gives
NORMAL_LAWS = {"hertz": hertz, "hooke": hooke}
TANGENTIAL_LAWS = {"mindlin": mindlin}
ROLLING_LAWS = {"off": off, "cdt": rolling, "epsd2": epsd2}
COHESION_LAWS = {"off": off, "sjkr": cohesion}


def damping_beta(restitution: float, damping: str = "calibrated", model: str = "hertz") -> float:
    """beta (<= 0) of the normal ``model`` ("hertz" or "hooke") for the normal restitution in
    (0, 1] by the ``damping`` mode ("calibrated" or "liggghts"; see laws.damping)."""
    if model not in NORMAL_LAWS:
        raise ValueError(f"normal_model = {model!r} is not one of {sorted(NORMAL_LAWS)}")
    return NORMAL_LAWS[model].damping_beta(restitution, damping)


@dataclass(frozen=True)
class LawSettings:
    """Simulation-wide settings the parts' parameters depend on: the damping mode
    ("calibrated" or "liggghts") and the Hooke law's characteristic impact speed (m/s)."""

    damping: str = "calibrated"
    hooke_velocity: float = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def pair_params(table, a, b):
    """The PairParams of materials a and b from a material table (len(PairParams._fields), m, m)."""
    return PairParams(table[0, a, b], table[1, a, b], table[2, a, b], table[3, a, b], table[4, a, b], table[5, a, b],
                      table[6, a, b])  # fmt: skip


def _normal_force(geometry, overlap_rate, params):  # placeholders of _evaluate, bound by ContactLaw.evaluate
    raise NotImplementedError


_cohesion_force = _tangential_force = _rolling_torque = _normal_force


def _evaluate(geometry, motion, params, state, row, dt):
    """One contact: (force on j (N), couple on j (N m), normal force (N; < 0 attractive)).
    The force on i is minus that, and its couple minus the couple; the lever arms' torques
    are the loop's."""
    nx, ny, nz = geometry.nx, geometry.ny, geometry.nz
    vn = motion.vx * nx + motion.vy * ny + motion.vz * nz
    repulsion, scale, damping_factor = _normal_force(geometry, -vn, params)
    fn = repulsion - _cohesion_force(geometry, params)
    load = abs(repulsion)  # (friction and rolling resistance scale with |F_n|, as LIGGGHTS': a tensile law's too)
    ftx, fty, ftz = _tangential_force(geometry, motion, vn, load, scale, damping_factor, params, state, row, dt)
    mx, my, mz = _rolling_torque(geometry, motion, load, scale, params, state, row, dt)
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, mx, my, mz, fn


@dataclass(frozen=True)
class ContactLaw:
    """A contact law: the names of its four parts (see sqdem.contact.laws) and the contact
    model, the geometry its normal law sees: "point" (the deepest point) or "patch" (faces
    in contact as a pressure over a patch: sqdem.contact.patch; Hertz's normal law only);
    ``limit_force`` False lets the normal law's damped force turn tensile at the end of a
    contact (LIGGGHTS' default, limitForce off) instead of clipping it at zero."""

    normal: str = "hertz"
    tangential: str = "mindlin"
    rolling: str = "off"
    cohesion: str = "off"
    model: str = "point"
    limit_force: bool = True

    def __post_init__(self) -> None:
        for part, registry in self._registries().items():
            if getattr(self, part) not in registry:
                raise ValueError(f"{part} law = {getattr(self, part)!r} is not one of {sorted(registry)}")
        if self.model not in patch.CONTACT_MODELS:
            raise ValueError(f"contact_model = {self.model!r} is not one of {list(patch.CONTACT_MODELS)}")
        if self.model == "patch" and not self.limit_force:
            raise ValueError("contact_model = 'patch' needs limit_normal_force = True (its patch pressure is the "
                             "spring's)")
        if self.model == "patch" and self.normal != "hertz":
            raise ValueError(f"contact_model = 'patch' needs normal_model = 'hertz' (its equivalent point contact is"
                             f" Hertz's), not {self.normal!r}")  # fmt: skip

    @staticmethod
    def _registries() -> dict:
        return {"normal": NORMAL_LAWS, "tangential": TANGENTIAL_LAWS, "rolling": ROLLING_LAWS,
                "cohesion": COHESION_LAWS}  # fmt: skip

    @property
    def name(self) -> str:
        """e.g. "hertz_mindlin_off_off" (and "_patch" for the patch model, "_tensile" without
        the force limit)."""
        name = "_".join((self.normal, self.tangential, self.rolling, self.cohesion))
        name = name if self.model == "point" else f"{name}_{self.model}"
        return name if self.limit_force else f"{name}_tensile"

    @property
    def tag(self) -> str:
        """The compiled evaluator's tag: the name and a digest of the parts' sources. Numba's
        disk cache checks only the source file of the function compiled, so a kernel
        specialised on a law whose module changed would otherwise load stale machine code."""
        return f"{self.name}_{_source_digest(self.parts)}"

    @property
    def parts(self) -> tuple:
        """The parts' modules: normal, tangential, rolling, cohesion."""
        return tuple(registry[getattr(self, part)] for part, registry in self._registries().items())

    def pair_parameters(self, a, b, pair_property, settings: LawSettings) -> dict[str, float]:
        """Every part's parameters of materials a and b (``pair_property(name)``: the pair's mixed
        or overridden restitution, friction, ...)."""
        out: dict[str, float] = {}
        for part in self.parts:
            out.update(part.pair_parameters(a, b, pair_property, settings))
        return out

    @property
    def evaluate(self):
        """The jitted evaluator of one contact (see _evaluate; compiled once per law)."""
        return _compiled_evaluate(self)


@cache
def _source_digest(parts: tuple) -> str:
    return source_digest(*parts, sys.modules[__name__], sys.modules[PairParams.__module__], patch)


def source_digest(*modules) -> str:
    """A short digest of the modules' source files."""
    digest = hashlib.sha1()
    for module in modules:
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:10]


@cache
def _compiled_evaluate(law: ContactLaw):
    normal, tangential, rolling, cohesion = law.parts
    return specialise(_evaluate, law.tag, inline="always",
                      _normal_force=normal.force if law.limit_force else normal.tensile_force,
                      _tangential_force=tangential.force, _rolling_torque=rolling.torque,
                      _cohesion_force=cohesion.force)  # fmt: skip
