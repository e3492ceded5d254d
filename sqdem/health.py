"""Health checks of a running simulation: a run whose physics has gone wrong stops and says so.

Every HEALTH_EVERY steps (and at the end of each ``run``) ``Simulation`` asks
:func:`diagnose` whether

* a particle's position, velocity, orientation, angular momentum, force or torque is not
  finite (NaN or inf);
* a contact's overlap exceeds ``max_overlap_fraction`` of the smaller particle's smallest
  semi-axis (default OVERLAP_FRACTION: a contact that deep is far outside what the contact
  law models, and the next steps throw the pair apart);
* a particle's centre is on a wall's solid side by more than its bounding radius (it went
  through the wall: walls.WallSet.wrong_side; unbounded planes, drums, posts), or its
  centre's straight path since the last check went through a mesh wall's face (a mesh has
  no solid side: walls.WallSet.through_mesh, Simulation._through_mesh);
* the kinetic energy grew past ENERGY_GROWTH times what the run could have supplied since
  the last check: the kinetic energy then, plus the elastic energy the contacts held then
  (bounded by the sum of force times overlap), plus the whole mass falling the box's height
  along gravity, plus the kinetic energy of every particle added since, plus the whole mass
  at twice the fastest wall surface's speed, and above the whole mass at QUIET_SPEED. (Not
  checked while external force hooks act: their work is unknown.)

The first failure found is a :class:`HealthError` (``on_failure = "stop"``, the default)
naming the step, the check, up to MAX_NAMED particles (ids and positions) and the likely
cause (dt against the Rayleigh and Hertz times, the fastest particle against the Hertz
contact's speed); with ``on_failure = "warn"`` it is logged once per check and the run goes
on. Each check is O(particles + contacts) in NumPy or a Numba kernel; every HEALTH_EVERY
steps they cost under 1% of a bed's step (docs/performance.md). Under MPI every rank takes
part and every rank raises the same error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: steps between health checks (each also runs at the end of a ``run``)
HEALTH_EVERY = 20
#: the default limit of a contact's overlap, as a fraction of the smaller particle's
#: smallest semi-axis (the thermo's "max overlap" column measures the same ratio)
OVERLAP_FRACTION = 0.3
#: the kinetic energy may grow to this many times what the run could have supplied (the
#: bound is generous: a blow-up grows it by orders of magnitude within a few checks)
ENERGY_GROWTH = 10.0
#: the energy check ignores kinetic energies below the whole mass moving at this speed (m/s):
#: a bed at rest may go from none to round-off, a blow-up is far above it
QUIET_SPEED = 1e-3
#: the most particles a failure names
MAX_NAMED = 5
#: the exit status of ``sqdem run`` when a health check stops the run (2: bad input)
EXIT_STATUS = 3
ON_FAILURE = ("stop", "warn")


class HealthError(RuntimeError):
    """A health check failed: ``step``, ``check`` (its name), ``ids`` and ``positions`` (m)
    of the particles concerned, ``message`` (one line, with the likely cause)."""

    def __init__(self, step: int, check: str, ids, positions, message: str) -> None:
        super().__init__(message)
        self.step, self.check = step, check
        self.ids, self.positions = np.asarray(ids, dtype=np.int64), np.asarray(positions, dtype=float)


@njit(cache=True, error_model="numpy")
def _non_finite_rows(n, x, v, q, angmom, f, torque, out):
    """out[i] = whether row i has a non-finite value in any of the arrays; returns the count."""
    count = 0
    for i in range(n):
        bad = False
        for d in range(3):
            if not (math.isfinite(x[i, d]) and math.isfinite(v[i, d]) and math.isfinite(angmom[i, d])
                    and math.isfinite(f[i, d]) and math.isfinite(torque[i, d])):  # fmt: skip
                bad = True
        for d in range(4):
            if not math.isfinite(q[i, d]):
                bad = True
        out[i] = bad
        count += bad
    return count


def non_finite_rows(store) -> np.ndarray:
    """The local rows of ``store`` with a non-finite position, velocity, orientation,
    angular momentum, force or torque."""
    n = store.n_local
    out = np.empty(n, dtype=np.bool_)
    count = _non_finite_rows(n, store.array("x"), store.array("v"), store.array("q"), store.array("angmom"),
                             store.array("f"), store.array("torque"), out)  # fmt: skip
    return np.flatnonzero(out) if count else np.empty(0, dtype=np.int64)


@njit(cache=True, error_model="numpy")
def _kinetic(n, mass, v, omega, angmom):
    total = 0.0
    for i in range(n):
        total += mass[i] * (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        total += omega[i, 0] * angmom[i, 0] + omega[i, 1] * angmom[i, 1] + omega[i, 2] * angmom[i, 2]
    return 0.5 * total


def kinetic_energy(store) -> float:
    """The local particles' kinetic energy (J), 1/2 m v^2 + 1/2 omega . L (the energy check's:
    one pass, no rotation matrices; Simulation.kinetic_energy splits the two parts)."""
    return float(_kinetic(store.n_local, store.array("mass"), store.array("v"), store.array("omega"),
                          store.array("angmom")))  # fmt: skip


def likely_cause(guidance: dict, fastest: float) -> str:
    """A sentence on what usually makes a run blow up, from the time-step guidance and the
    fastest particle's speed (m/s)."""
    if not guidance:
        return "no particles"
    parts = [f"dt = {100 * guidance['dt_over_rayleigh']:.0f}% of the Rayleigh time {guidance['rayleigh_time']:.3g} s"]
    parts.append(f"a Hertz contact at 1 m/s lasts {guidance['dt_over_hertz'] ** -1:.0f} steps")
    if fastest > 0.0 and math.isfinite(fastest):
        parts.append(f"the fastest particle moves at {fastest:.3g} m/s")
    advice = ("reduce dt (keep it below 20% of the Rayleigh time), or the speeds, or raise the stiffness"
              if guidance["dt_over_rayleigh"] > 0.2 else "check the speeds, the stiffness and the walls' motion")
    return "; ".join(parts) + f": {advice}"
