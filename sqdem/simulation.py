"""Simulation: owns the particle store, domain, materials and force terms; runs the step loop.

One step (DESIGN.md §4)::

    integrate first half (kick, drift, orientation)
    when the pair list is stale: exchange (periodic wrap, lost particles), borders
        (ghosts), neighbour list; else forward communication of the ghosts
    forces: gravity, user hooks, contact detection, contact and wall forces
    reverse communication of ghost forces
    integrate second half (kick, omega)
    time, step
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from . import forces, integrate
from .comm import SerialComm
from .contact import models
from .contact.detect import (
    FLAG_FALLBACK,
    FLAG_REJECTED_OBB,
    FLAG_REJECTED_SPHERE,
    FLAG_UNCONVERGED,
    detect_pairs,
)
from .contact.history import PairHistory
from .domain import Domain
from .material import Material
from .neighbor import NeighborList
from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric
from .walls import PlaneWall, WallSet

__all__ = ["Simulation", "STAT_NAMES"]

#: Cumulative run statistics in ``Simulation.stats`` (counts summed over steps).
STAT_NAMES = (
    "steps",
    "neighbor_builds",
    "pairs_listed",
    "rejected_bounding_sphere",
    "rejected_obb",
    "narrow_phase_calls",
    "contacts",
    "newton_iterations",
    "fallbacks",
    "unconverged",
    "wall_contacts",
    "radius_refreshes",
)

log = logging.getLogger("sqdem")

_NO_CONTACTS: dict[str, np.ndarray] = {
    name: np.empty((0, 3) if name in ("normal", "point") else 0, dtype=float if name in ("overlap", "normal", "point")
                   else np.int64)
    for name in ("pairs", "rows_i", "rows_j", "ids_i", "ids_j", "overlap", "normal", "point", "force")
}  # fmt: skip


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
    neighbor_skin : m, > 0; default 0.3 x the largest bounding radius (set when the run
        starts). The pair list is rebuilt when a particle has moved skin/2.
    contact_radius : "curvature" (default: Gaussian radius of curvature of each surface at
        the contact) or "volume_equivalent" (LIGGGHTS' default); see sqdem.contact.models.
    damping : "calibrated" (default: the restitution achieved equals the one requested) or
        "liggghts" (LIGGGHTS' closed-form damping coefficient).
    normal_model : "hertz" (default) or "hooke" (linear spring, LIGGGHTS' hooke: the
        stiffness whose maximum overlap at ``hooke_velocity`` (m/s, > 0) equals Hertz's).
    """

    def __init__(
        self,
        box: Sequence[Sequence[float]],
        periodic: Sequence[bool] = (False, False, False),
        dt: float = 1e-5,
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        rotation_integrator: str = integrate.DEFAULT_ROTATION,
        neighbor_skin: float | None = None,
        contact_radius: str = "curvature",
        damping: str = "calibrated",
        normal_model: str = "hertz",
        hooke_velocity: float = 1.0,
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
        self._ready = False  # ghosts and neighbour list built for the current particles
        if neighbor_skin is not None:
            NeighborList(neighbor_skin)  # validates
        self._skin = neighbor_skin
        self._skin_from_particles: float | None = None
        self.neighbor: NeighborList | None = None
        self.comm = SerialComm(self.domain)
        # per listed pair: warm-start normal (columns 0-2), tangential spring (3-5, m), held radius (6, m)
        self.history = PairHistory(7, scalar_columns=(6,))
        self.stats: dict[str, int] = dict.fromkeys(STAT_NAMES, 0)
        self.contacts: dict[str, np.ndarray] = _NO_CONTACTS
        modes = {"curvature": models.RADIUS_CURVATURE, "volume_equivalent": models.RADIUS_VOLUME_EQUIVALENT}
        if contact_radius not in modes:
            raise ValueError(f"contact_radius = {contact_radius!r} is not one of {sorted(modes)}")
        self._radius_mode = modes[contact_radius]
        if damping not in ("calibrated", "liggghts"):
            raise ValueError(f"damping = {damping!r} is not one of 'calibrated', 'liggghts'")
        self.damping = damping
        if normal_model not in models.NORMAL_MODELS:
            raise ValueError(f"normal_model = {normal_model!r} is not one of {sorted(models.NORMAL_MODELS)}")
        self.normal_model = normal_model
        hooke_velocity = float(hooke_velocity)
        if not math.isfinite(hooke_velocity) or hooke_velocity <= 0.0:
            raise ValueError(f"hooke_velocity = {hooke_velocity!r} is out of range: it must be finite and > 0 (m/s)")
        self.hooke_velocity = hooke_velocity
        self._pair_overrides: dict[tuple[str, int, int], float] = {}
        self._tables: tuple[np.ndarray, ...] | None = None  # see _material_tables
        self.walls = WallSet()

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
        self._ready = False
        return ids

    def add_force(self, hook: forces.ForceHook) -> None:
        """Add an external force hook, called once per step with
        ``(time, ids, positions, velocities, orientations, angular_velocities)`` of the
        local particles; it returns forces (n, 3) N, or (forces, torques) with torques
        (n, 3) N m, world frame. It must be vectorised (no per-particle Python loop)."""
        self._external.append(forces.ExternalForce(hook))
        self._forces_current = False

    def add_wall(self, point, normal, material: Material, velocity=(0.0, 0.0, 0.0), bounds=None) -> int:
        """Add a plane wall through ``point`` (m) with ``normal`` pointing into the
        particles' side, moving at constant ``velocity`` (m/s); infinite, or acting only
        where the contact point lies in ``bounds`` = ((x0, y0, z0), (x1, y1, z1)) (m, a world
        box that moves with the wall; +-inf leaves an axis open). Returns its index."""
        self.walls.add(PlaneWall.make(point, normal, self._material_index(material), velocity, bounds))
        self._tables = None
        self._forces_current = False
        return len(self.walls) - 1

    @property
    def wall_contacts(self) -> dict[str, np.ndarray]:
        """This step's particle-wall contacts: ids, walls, overlap (m), normal (particle ->
        wall), point (m), force (N, normal)."""
        return self.walls.contacts

    def set_pair(self, material_a: Material, material_b: Material, restitution: float | None = None,
                 friction: float | None = None, rolling_friction: float | None = None) -> None:  # fmt: skip
        """Override the mixing rules for one pair of materials: restitution in (0, 1],
        friction and rolling_friction >= 0."""
        a, b = self._material_index(material_a), self._material_index(material_b)
        key = (min(a, b), max(a, b))
        if restitution is not None:
            models.damping_beta(restitution)  # validates
            self._pair_overrides[("restitution", *key)] = float(restitution)
        for name, value in (("friction", friction), ("rolling_friction", rolling_friction)):
            if value is None:
                continue
            value = float(value)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} = {value!r} is out of range: it must be finite and >= 0")
            self._pair_overrides[(name, *key)] = value
        self._tables = None

    def pair_property(self, name: str, a: int, b: int) -> float:
        """Restitution, friction or rolling_friction between materials a and b (indices): an override
        if set, else the geometric mean of the two materials' values."""
        key = (name, min(a, b), max(a, b))
        if key in self._pair_overrides:
            return self._pair_overrides[key]
        return math.sqrt(getattr(self.materials[a], name) * getattr(self.materials[b], name))

    def _material_tables(self) -> tuple[np.ndarray, ...]:
        """(E*, G*, beta, friction, rolling friction) for every pair of materials."""
        if self._tables is None or len(self._tables[0]) != len(self.materials):
            m = len(self.materials)
            tables = np.empty((5, m, m))
            for a, ma in enumerate(self.materials):
                for b, mb in enumerate(self.materials):
                    elastic = (ma.youngs_modulus, ma.poisson_ratio, mb.youngs_modulus, mb.poisson_ratio)
                    tables[0, a, b] = models.effective_modulus(*elastic)
                    tables[1, a, b] = models.effective_shear_modulus(*elastic)
                    tables[2, a, b] = models.damping_beta(self.pair_property("restitution", a, b), self.damping,
                                                         self.normal_model)  # fmt: skip
                    tables[3, a, b] = self.pair_property("friction", a, b)
                    tables[4, a, b] = self.pair_property("rolling_friction", a, b)
            self._tables = tuple(tables)
        return self._tables

    #: dt above this fraction of the Rayleigh time draws a warning
    RAYLEIGH_FRACTION = 0.2

    def time_step_guidance(self, impact_speed: float = 1.0) -> dict[str, float]:
        """Time scales of the particles present (s): the smallest Rayleigh time (with each
        shape's smallest semi-axis as the radius, conservative for non-spheres), the
        shortest Hertz contact between equal particles (volume-equivalent radius) at
        ``impact_speed`` (m/s), and dt as fractions of both."""
        if not self.shapes:
            return {}
        t_rayleigh, t_hertz = math.inf, math.inf
        types, mats = self.store.array("type"), self.store.array("material")
        for t, m in {(int(a), int(b)) for a, b in zip(types, mats, strict=True)}:
            shape, mat = self.shapes[t], self.materials[m]
            t_rayleigh = min(t_rayleigh, models.rayleigh_time(min(shape.semi_axes), mat.density, mat.youngs_modulus,
                                                              mat.poisson_ratio))  # fmt: skip
            r = (3.0 * shape.volume / (4.0 * math.pi)) ** (1.0 / 3.0)
            e_star = models.effective_modulus(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                                              mat.poisson_ratio)  # fmt: skip
            t_hertz = min(t_hertz, models.hertz_reference(r / 2, e_star, shape.mass(mat.density) / 2, impact_speed)[1])
        return {"rayleigh_time": t_rayleigh, "hertz_time": t_hertz, "dt_over_rayleigh": self.dt / t_rayleigh,
                "dt_over_hertz": self.dt / t_hertz}  # fmt: skip

    def _check_time_step(self) -> None:
        if self.store.n_local < 2 and not self.walls:
            return  # nothing can touch
        g = self.time_step_guidance()
        if g and g["dt_over_rayleigh"] > self.RAYLEIGH_FRACTION:
            log.warning("dt = %g s is %.0f%% of the Rayleigh time %.3g s (keep it below %.0f%%); the Hertz contact "
                        "at 1 m/s lasts %.3g s = %.0f steps", self.dt, 100 * g["dt_over_rayleigh"],
                        g["rayleigh_time"], 100 * self.RAYLEIGH_FRACTION, g["hertz_time"],
                        g["hertz_time"] / self.dt)  # fmt: skip

    # -- the step loop ---------------------------------------------------------------------
    def run(self, steps: int) -> None:
        """Advance by ``steps`` time steps."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps = {steps!r} is out of range: it must be >= 0")
        if not self._ready:
            self._reneighbor()
            self._check_time_step()
            self._forces_current = False
        if not self._forces_current:
            self._compute_forces(spring_dt=0.0)  # forces of the current state: springs not stretched
        for _ in range(steps):
            integrate.first_half(self.store, self.dt, self._scheme)
            if self.neighbor.needs_rebuild(self.store):
                self._reneighbor()
            else:
                self.comm.forward(self.store)
            self.time = (self.step + 1) * self.dt  # forces at the new time level
            self._compute_forces()
            integrate.second_half(self.store, self.dt)
            self.step += 1
            self.stats["steps"] += 1

    def _reneighbor(self) -> None:
        """Exchange (periodic wrap, lost particles), borders (ghosts), pair list."""
        self.store.clear_ghosts()
        self._remove_lost()
        radius = self.store.array("bounding_radius")
        r_max = float(radius.max()) if len(radius) else 0.0
        if r_max > 0.0 and (self.neighbor is None or self._skin_from_particles is None):
            # the skin is fixed by the first particles (0.3 x their largest bounding radius)
            self._skin_from_particles = self._skin if self._skin is not None else 0.3 * r_max
            self.neighbor = NeighborList(self._skin_from_particles)
        elif self.neighbor is None:
            self.neighbor = NeighborList(1.0)  # no particles yet: an empty list until some arrive
        skin = self.neighbor.skin if r_max > 0.0 else 0.0
        self.comm.borders(self.store, 2.0 * r_max + skin)
        self.neighbor.build(self.store)
        ids = self.store.array("id", ghosts=True)
        self.history.rebuild(ids[self.neighbor.pairs_i], ids[self.neighbor.pairs_j])
        # volume-equivalent radii of locals and ghosts (m): rows change only here
        mass, density = self.store.array("mass", ghosts=True), self.store.array("density", ghosts=True)
        self._r_volume = np.cbrt(3.0 * mass / (4.0 * math.pi * density))
        self.stats["neighbor_builds"] += 1
        self._ready = True

    def _compute_forces(self, spring_dt: float | None = None) -> None:
        self._spring_dt = self.dt if spring_dt is None else spring_dt
        forces.reset_with_gravity(self.store, self.gravity)
        for ext in self._external:
            ext.apply(self.store, self.time)
        self._detect_contacts()
        self._contact_forces()
        self.comm.reverse(self.store)
        self._forces_current = True

    def _contact_forces(self) -> None:
        """Forces and torques of this step's particle and wall contacts."""
        s, c = self.store, self.contacts
        if not len(c["overlap"]) and not self.walls:
            return
        tables = self._material_tables()
        common = (s.full("x"), s.full("v"), s.full("omega"), s.full("q"), s.full("semi_axes"), s.full("blockiness"),
                  s.full("mass"), self._r_volume, s.full("material"))  # fmt: skip
        law = (*tables, self._radius_mode, models.NORMAL_MODELS[self.normal_model], self.hooke_velocity)
        if len(c["overlap"]):  # (the shared empty record is never written)
            force = np.empty(len(c["overlap"]))
            self.stats["radius_refreshes"] += models.apply_pair_forces(
                c["rows_i"], c["rows_j"], c["pairs"], c["overlap"], c["normal"], c["point"], *common, *law,
                self.history.data[:, 3:], self._spring_dt, s.full("f"), s.full("torque"), force,
            )  # fmt: skip
            c["force"] = force
        if self.walls:
            contacts, refreshes = self.walls.apply(s, self.time, common, law, self._spring_dt)
            self.stats["wall_contacts"] += contacts
            self.stats["radius_refreshes"] += refreshes

    def _detect_contacts(self) -> None:
        """Mid and narrow phase over the pair list; statistics; warm starts for next step."""
        nb, s = self.neighbor, self.store
        n_pairs = len(nb.pairs_i)
        if n_pairs == 0:
            self.contacts = _NO_CONTACTS
            return
        out = np.empty((n_pairs, 13))
        touching = np.empty(n_pairs, dtype=np.bool_)
        iterations = np.empty(n_pairs, dtype=np.int32)
        flags = np.empty(n_pairs, dtype=np.int8)
        detect_pairs(
            n_pairs, nb.pairs_i, nb.pairs_j, s.full("x"), s.full("q"), s.full("semi_axes"), s.full("blockiness"),
            s.full("bounding_radius"), self.history.data[:, :3], self.history.valid, out, touching, iterations, flags,
        )  # fmt: skip
        self.history.data[touching, :3] = out[touching, 1:4]
        self.history.data[~touching, 3:] = 0.0  # a pair that separates forgets its spring
        self.history.valid = touching.copy()
        st = self.stats
        rej_sphere = int(np.count_nonzero(flags & FLAG_REJECTED_SPHERE))
        rej_obb = int(np.count_nonzero(flags & FLAG_REJECTED_OBB))
        fallbacks = int(np.count_nonzero(flags & FLAG_FALLBACK))
        st["pairs_listed"] += n_pairs
        st["rejected_bounding_sphere"] += rej_sphere
        st["rejected_obb"] += rej_obb
        st["narrow_phase_calls"] += n_pairs - rej_sphere - rej_obb
        st["contacts"] += int(np.count_nonzero(touching))
        st["newton_iterations"] += int(iterations.sum())
        unconverged = int(np.count_nonzero(flags & FLAG_UNCONVERGED))
        if unconverged:
            st["unconverged"] += unconverged
            log.warning("step %d: %d contact(s) did not converge even in the fallback search", self.step, unconverged)
        if fallbacks:
            st["fallbacks"] += fallbacks
            log.info("step %d: %d contact(s) needed the fallback search (%d so far)", self.step, fallbacks,
                     st["fallbacks"])  # fmt: skip
        ids = s.array("id", ghosts=True)
        k = np.flatnonzero(touching)
        self.contacts = {
            "pairs": k,
            "rows_i": nb.pairs_i[k],
            "rows_j": nb.pairs_j[k],
            "ids_i": ids[nb.pairs_i[k]],
            "ids_j": ids[nb.pairs_j[k]],
            "overlap": out[k, 0],
            "normal": out[k, 1:4],
            "point": out[k, 4:7],
        }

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
        x = s.array("x")[order].copy()
        dom = self.domain
        for d in np.flatnonzero(dom.periodic):  # between re-neighbourings x may be past a face
            x[:, d] = dom.lo[d] + np.mod(x[:, d] - dom.lo[d], dom.length[d])
        return {
            "ids": s.array("id")[order].copy(),
            "positions": x,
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
