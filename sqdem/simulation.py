"""Simulation: owns the particle store, domain, materials and force terms; runs the step loop.

One step (DESIGN.md §4)::

    integrate first half (kick, drift, orientation)
    exchange / borders when re-neighbouring is due (periodic wrap, lost particles, ghosts)
    neighbour list if stale                                  (contact issue)
    forces: gravity, user hooks, contacts and walls          (contacts: later issues)
    reverse communication of ghost forces                     (MPI issue)
    integrate second half (kick, omega)
    time, step, reporters
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from . import forces, integrate
from .domain import Domain
from .material import Material
from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric

__all__ = ["Simulation"]

log = logging.getLogger("sqdem")


class Simulation:
    """A DEM simulation of superquadric particles (SI units).

    Parameters
    ----------
    box : ((x0, y0, z0), (x1, y1, z1)), m
    periodic : per-axis periodic flags
    dt : time step, s, > 0
    gravity : m/s^2, world frame
    rotation_integrator : "no_squish" (default, second order), "richardson" or "seed"
        (the note's eqs. 11-14, first order); see sqdem.integrate.
    """

    def __init__(
        self,
        box: Sequence[Sequence[float]],
        periodic: Sequence[bool] = (False, False, False),
        dt: float = 1e-5,
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        rotation_integrator: str = integrate.DEFAULT_ROTATION,
    ) -> None:
        if len(box) != 2:
            raise ValueError(f"box = {box!r} must be ((x0, y0, z0), (x1, y1, z1))")
        self.domain = Domain(box[0], box[1], periodic)
        dt = float(dt)
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt = {dt!r} is out of range: it must be finite and > 0 (s)")
        self.dt = dt
        g = np.asarray(gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity = {gravity!r} must be a finite 3-vector (m/s^2)")
        self.gravity = g
        if rotation_integrator not in integrate.ROTATION_SCHEMES:
            raise ValueError(
                f"rotation_integrator = {rotation_integrator!r} is not one of {sorted(integrate.ROTATION_SCHEMES)}"
            )
        self.rotation_integrator = rotation_integrator
        self._scheme = integrate.ROTATION_SCHEMES[rotation_integrator]

        self.store = ParticleStore()
        self.materials: list[Material] = []
        self.shapes: list[Superquadric] = []
        self._external: list[forces.ExternalForce] = []
        self.step = 0
        self.time = 0.0
        self.lost_particles = 0
        self.lost_ids: list[int] = []
        self._forces_current = False

    # -- set-up ------------------------------------------------------------------------------
    def _material_index(self, material: Material) -> int:
        if not isinstance(material, Material):
            raise ValueError(f"material = {material!r} must be a sqdem.Material")
        for k, m in enumerate(self.materials):
            if m == material:
                return k
        self.materials.append(material)
        return len(self.materials) - 1

    def add_particles(
        self,
        shape: Superquadric,
        material: Material,
        positions,
        orientations=None,
        velocities=None,
        angular_velocities=None,
    ) -> np.ndarray:
        """Add particles of one shape and material; returns their ids.

        positions (n, 3) m; orientations (n, 4) unit quaternions (default identity);
        velocities (n, 3) m/s; angular_velocities (n, 3) rad/s, world frame.
        """
        if not isinstance(shape, Superquadric):
            raise ValueError(f"shape = {shape!r} must be a sqdem.Superquadric")
        mat = self._material_index(material)
        if shape not in self.shapes:
            self.shapes.append(shape)
        self.store.clear_ghosts()
        ids = self.store.add(shape, material.density, positions, orientations, velocities, angular_velocities,
                             type_id=self.shapes.index(shape), material=mat)  # fmt: skip
        self._remove_lost()
        self._forces_current = False
        return ids

    def add_force(self, hook: forces.ForceHook) -> None:
        """Add an external force hook, called once per step with
        ``(time, ids, positions, velocities, orientations, angular_velocities)`` of the
        local particles; it returns forces (n, 3) N, or (forces, torques) with torques
        (n, 3) N m, world frame. It must be vectorised (no per-particle Python loop)."""
        self._external.append(forces.ExternalForce(hook))
        self._forces_current = False

    # -- the step loop ---------------------------------------------------------------------
    def run(self, steps: int) -> None:
        """Advance by ``steps`` time steps."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps = {steps!r} is out of range: it must be >= 0")
        if not self._forces_current:
            self._compute_forces()
        for _ in range(steps):
            integrate.first_half(self.store, self.dt, self._scheme)
            self._exchange()
            self.time = (self.step + 1) * self.dt  # forces at the new time level
            self._compute_forces()
            integrate.second_half(self.store, self.dt)
            self.step += 1

    def _exchange(self) -> None:
        """Periodic wrap, removal of particles that left the box (ghosts: MPI issue)."""
        self._remove_lost()

    def _compute_forces(self) -> None:
        forces.reset_with_gravity(self.store, self.gravity)
        for ext in self._external:
            ext.apply(self.store, self.time)
        self._forces_current = True

    def _remove_lost(self) -> None:
        lost = self.domain.enforce(self.store)
        if lost.size:
            ids = self.store.remove(lost)
            self.lost_particles += len(ids)
            self.lost_ids.extend(int(i) for i in ids)
            log.warning("step %d: %d particle(s) left the box and were removed (ids %s); %d lost in total",
                        self.step, len(ids), ids[:10].tolist(), self.lost_particles)  # fmt: skip

    # -- observables -----------------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        return self.store.n_local

    def state(self) -> dict[str, np.ndarray]:
        """Per-particle state as arrays ordered by id: ids, positions (m), orientations,
        velocities (m/s), angular_velocities (rad/s, world), angular_momenta
        (kg m^2/s, world). Copies, all at the same whole step."""
        s = self.store
        order = np.argsort(s.array("id"), kind="stable")
        return {
            "ids": s.array("id")[order].copy(),
            "positions": s.array("x")[order].copy(),
            "orientations": s.array("q")[order].copy(),
            "velocities": s.array("v")[order].copy(),
            "angular_velocities": s.array("omega")[order].copy(),
            "angular_momenta": s.array("angmom")[order].copy(),
        }

    def kinetic_energy(self) -> tuple[float, float]:
        """(translational, rotational) kinetic energy, J. Rotational = 1/2 L_b . I^-1 L_b."""
        s = self.store
        trans = 0.5 * float(np.sum(s.array("mass") * np.sum(s.array("v") ** 2, axis=1)))
        l_body = np.einsum("nji,nj->ni", rotation_matrix(s.array("q")), s.array("angmom"))
        rot = 0.5 * float(np.sum(l_body**2 / s.array("inertia")))
        return trans, rot
