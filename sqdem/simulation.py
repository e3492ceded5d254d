"""Simulation: owns the parts of a run and runs the step loop (docs/architecture.md).

It holds the particle store, the domain and its decomposition (``comm``: one ghost path for
one process and MPI), the material table (sqdem.materials: mixing, overrides, the contact
law's parameters), the walls, the pours, the contact pipeline (sqdem.contact.pipeline:
detection, forces, the pair history) and the observables. Files are the I/O side's
(sqdem.io: case files, checkpoints through io.snapshot, output).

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
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from . import forces, health, integrate
from .comm import Decomposition
from .contact import laws
from .contact.history import PairHistory
from .contact.pipeline import ContactPipeline, SphereForces
from .contact.radius import RADIUS_MODES
from .contact.slots import deepest_single
from .domain import Domain
from .materials import Material, MaterialTable, time_step_guidance
from .mpi import make_comm
from .neighbor import NeighborList
from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric
from .walls import CylinderWall, MeshWall, PlaneWall, WallSet

__all__ = ["Simulation", "State", "STAT_NAMES"]

_STATE_FIELDS = ("ids", "positions", "orientations", "velocities", "angular_velocities", "angular_momenta")


@dataclass
class _PourJob:
    """A pour (sqdem.insert.Pour: its schedule) and the simulation's material index of
    each of its templates."""

    pour: object
    materials: list[int]
    last_step: int = -1  # the step at which it last inserted


@dataclass(frozen=True, eq=False)
class State(Mapping):
    """Per-particle state at one whole step, rows ordered by id (also readable as a
    mapping: ``st["positions"]``): ids, positions (m, wrapped into periodic boxes),
    orientations (unit quaternions w, x, y, z), velocities (m/s), angular_velocities
    (rad/s, world), angular_momenta (kg m^2/s, world); and the time (s) and step."""

    time: float
    step: int
    ids: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    angular_momenta: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in _STATE_FIELDS:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self):
        return iter(_STATE_FIELDS)

    def __len__(self) -> int:
        return len(_STATE_FIELDS)

    @property
    def n_particles(self) -> int:
        return len(self.ids)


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
    # (added later: checkpoints without them start them at 0)
    "contacts_made",  # pair contacts that touch this step and did not the step before
    "contacts_broken",  # ... that touched the step before and do not now
    "followed",  # pairs decided by following last step's contact normal (narrow.PATH_FOLLOWED)
    "kept_apart",  # pairs proved apart by last step's separating direction (PATH_KEPT_APART)
    "full_solves",  # pairs that took the full solve (PATH_SOLVED)
    "bounded_apart",  # pairs apart last step and proved still apart by their motion since (PATH_BOUNDED_APART)
    "model_switches",  # contacts that switched between the point model and the patch (contact.patch: held model)
)

#: statistics that count events every rank sees (steps, re-neighbourings): global values are
#: the maximum over ranks, not the sum
EVENT_STATS = ("steps", "neighbor_builds")

#: Phases of the step loop timed in ``Simulation.timing`` (s, summed over steps).
TIMING_PHASES = ("neighbor", "detection", "forces", "integration", "communication")

log = logging.getLogger("sqdem")


def _energy_bound(shape: Superquadric, density: float, velocities, angular_velocities) -> float:
    """An upper bound of the kinetic energy (J) of particles added with these velocities."""
    total = 0.0
    if velocities is not None:
        total += 0.5 * shape.mass(density) * float(np.sum(np.asarray(velocities, dtype=float) ** 2))
    if angular_velocities is not None:
        total += 0.5 * float(np.max(shape.inertia(density))) * float(np.sum(np.asarray(angular_velocities, float) ** 2))
    return total if math.isfinite(total) else 0.0


#: no contact seen since the last health check (Simulation._deepest_seen)
_NOTHING_SEEN = (0.0, 0, np.empty(0, dtype=np.int64), np.empty((0, 3)))


def _fmt_point(x) -> str:
    return "[" + ", ".join(f"{v:g}" for v in x) + "]"


def _describe(wall) -> str:
    """A wall in a few words, for messages."""
    if isinstance(wall, PlaneWall):
        return f"a plane through {_fmt_point(wall.point)} m with normal {_fmt_point(wall.normal)}"
    if isinstance(wall, CylinderWall):
        return (f"a cylinder of radius {wall.radius:g} m about {_fmt_point(wall.axis)} through "
                f"{_fmt_point(wall.point)} m, particles {'inside' if wall.inside else 'outside'}")  # fmt: skip
    return f"the mesh '{wall.name}' of {len(wall.faces)} triangles"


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
        the contact) or "volume_equivalent" (LIGGGHTS' default); see sqdem.contact.radius.
    damping : "calibrated" (default: the restitution achieved equals the one requested) or
        "liggghts" (LIGGGHTS' closed-form damping coefficient).
    normal_model : "hertz" (default) or "hooke" (linear spring, LIGGGHTS' hooke: the
        stiffness whose maximum overlap at ``hooke_velocity`` (m/s, > 0) equals Hertz's).
    contact_model : "point" (default: every contact at its deepest point) or "patch"
        (blocky particles' faces in contact, with each other and with plane walls, as a
        pressure over the patch: its force at the patch's centre, from the energy of the
        overlap; with Hertz's normal law only); see sqdem.contact.patch.
    rolling_model : "cdt" (default: a constant torque mu_r F_n R* against the relative
        rotation, LIGGGHTS' cdt) or "epsd2" (an elastic-plastic rolling spring capped at
        that torque, LIGGGHTS' epsd2: a body comes to rest); used where a pair has
        rolling_friction > 0; see sqdem.contact.laws.
    limit_normal_force : True (default): the damped normal force is clipped at zero, so
        that where the dashpot would pull at the end of a contact the bodies part
        (LIGGGHTS' limitForce on); False: it may turn tensile there (LIGGGHTS' default,
        limitForce off: a lower restitution for the same damping; point model only).
    processor_grid : (px, py, pz) subdomains of an MPI run (default: the grid of least
        subdomain surface for the number of processes); see sqdem.mpi.
    rebalance_threshold : in an MPI run, at a re-neighbouring where the most loaded rank
        holds more than this times the mean number of particles (> 1), the slab boundaries
        move to equal shares (sqdem.comm.GhostComm.rebalance); 0 never rebalances.
    comm : the mpi4py communicator to run on (default: MPI.COMM_WORLD when started by
        ``mpiexec -n P`` with P > 1, else one process).
    debug_checks : at every re-neighbouring, check that every particle is owned by
        exactly one rank, the one whose subdomain holds it, and none went missing
        (RuntimeError otherwise); costs a gather of all ids.

    Under MPI the same script runs on every rank: the set-up methods take the same global
    arguments everywhere and each rank keeps the particles in its subdomain; ``run``,
    ``state``, ``frame``, ``kinetic_energy``, ``n_particles``, ``totals`` and
    ``max_overlap_ratio`` are collective (every rank must call them) and return global
    values.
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
        contact_model: str = "point",
        limit_normal_force: bool = True,
        rolling_model: str = "cdt",
        allow_large_dt: bool = False,
        on_failure: str = "stop",
        max_overlap_fraction: float = health.OVERLAP_FRACTION,
        max_lost: float | None = None,
        processor_grid: Sequence[int] | None = None,
        rebalance_threshold: float = 1.2,
        comm=None,
        debug_checks: bool = False,
    ) -> None:
        if len(box) != 2:
            raise ValueError(f"box = {box!r} must be ((x0, y0, z0), (x1, y1, z1))")
        self.domain = Domain(box[0], box[1], periodic)
        dt = float(dt)
        if not math.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"dt = {dt!r} is out of range: it must be finite and > 0 (s)")
        self.dt = dt
        #: run with dt above the Rayleigh time (RAYLEIGH_LIMIT) anyway, warned, not refused
        self.allow_large_dt = bool(allow_large_dt)
        if on_failure not in health.ON_FAILURE:
            raise ValueError(f"on_failure = {on_failure!r} is not one of {list(health.ON_FAILURE)}")
        #: what a failed health check does (sqdem.health): "stop" (raise HealthError) or "warn"
        self.on_failure = on_failure
        max_overlap_fraction = float(max_overlap_fraction)
        if not 0.0 < max_overlap_fraction <= 1.0:
            raise ValueError(f"max_overlap_fraction = {max_overlap_fraction!r} is out of range: it must be > 0 and "
                             "<= 1 (of the smaller particle's smallest semi-axis)")  # fmt: skip
        self.max_overlap_fraction = max_overlap_fraction
        if max_lost is not None:
            max_lost = float(max_lost)
            if not (math.isfinite(max_lost) and max_lost > 0.0 and (max_lost < 1.0 or max_lost == int(max_lost))):
                raise ValueError(f"max_lost = {max_lost!r} is out of range: it must be a fraction in (0, 1) of the "
                                 "particles added, or a whole count >= 1 (or None: no limit)")  # fmt: skip
        #: the health check's limit of particles lost through the box: a fraction (< 1) of those
        #: added, or a count; None: losses are counted and logged only
        self.max_lost = max_lost
        self._energy_reference: tuple[float, float] | None = None  # kinetic, elastic energy at the last check (J)
        self._energy_added = 0.0  # kinetic energy brought by particles added since (J)
        self._health_warned: set[str] = set()
        #: the deepest contact since the last health check: (ratio, step, ids, positions); every step's
        #: contacts are looked at (a transient overlap between checks is not missed)
        self._deepest_seen = _NOTHING_SEEN
        #: where the particles were at the last health check (step, time (s), ids, positions (m)), while
        #: there are mesh walls: a mesh has no solid side, so tunnelling is a path through a face
        self._positions_then: tuple | None = None
        self._smallest: tuple[int, float] = (-1, math.inf)  # (shapes counted, their smallest semi-axis (m))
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
        #: the materials, their pair overrides and the contact laws' parameter table
        self.material_table = MaterialTable()
        self._law_cache: tuple | None = None  # (material table, its revision, law, parameter table): _law_table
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
        rebalance_threshold = float(rebalance_threshold)
        if not (rebalance_threshold == 0.0 or 1.0 < rebalance_threshold < math.inf):
            raise ValueError(f"rebalance_threshold = {rebalance_threshold!r} is out of range: it must be > 1 (or 0: "
                             "never rebalance)")  # fmt: skip
        self.rebalance_threshold = rebalance_threshold
        self.processor_grid = None if processor_grid is None else tuple(int(g) for g in processor_grid)
        self.comm = make_comm(self.domain, comm, self.processor_grid)
        self.rebalances = 0
        self.debug_checks = bool(debug_checks)
        self._cutoff = 0.0  # the ghost cut-off of the last re-neighbouring (m)
        #: detection and contact forces, with the pair history and this step's contacts
        self.pipeline = ContactPipeline()
        self.stats: dict[str, int] = dict.fromkeys(STAT_NAMES, 0)
        #: wall-clock seconds spent in each phase of the step loop, summed (TIMING_PHASES)
        self.timing: dict[str, float] = dict.fromkeys(TIMING_PHASES, 0.0)
        if contact_radius not in RADIUS_MODES:
            raise ValueError(f"contact_radius = {contact_radius!r} is not one of {sorted(RADIUS_MODES)}")
        self.contact_radius = contact_radius
        if damping not in ("calibrated", "liggghts"):
            raise ValueError(f"damping = {damping!r} is not one of 'calibrated', 'liggghts'")
        self.damping = damping
        if normal_model not in laws.NORMAL_LAWS:
            raise ValueError(f"normal_model = {normal_model!r} is not one of {sorted(laws.NORMAL_LAWS)}")
        self.normal_model = normal_model
        #: clip the damped normal force at zero (see the class docstring)
        self.limit_normal_force = bool(limit_normal_force)
        if rolling_model not in ("cdt", "epsd2"):
            raise ValueError(f"rolling_model = {rolling_model!r} is not one of 'cdt', 'epsd2'")
        #: the rolling law where a pair has rolling friction (see the class docstring)
        self.rolling_model = rolling_model
        self._contact_model = "point"
        self.contact_model = contact_model
        hooke_velocity = float(hooke_velocity)
        if not math.isfinite(hooke_velocity) or hooke_velocity <= 0.0:
            raise ValueError(f"hooke_velocity = {hooke_velocity!r} is out of range: it must be finite and > 0 (m/s)")
        self.hooke_velocity = hooke_velocity
        self.law_settings = laws.LawSettings(damping, hooke_velocity)
        self.walls = WallSet()
        self.pours: list[_PourJob] = []
        self._dt_checked: tuple[int, int] | None = None

    # -- set-up ------------------------------------------------------------------------------
    @property
    def history(self) -> PairHistory:
        """The pair list's history (warm starts, the contact law's per-contact state)."""
        return self.pipeline.history

    @property
    def contacts(self) -> dict[str, np.ndarray]:
        """This step's particle-particle contacts: pairs (indices into the pair list), rows_i,
        rows_j, ids_i, ids_j, overlap (m), normal (i -> j), point (m), force (N, normal; < 0
        attractive), force_vector (N, the whole force on j); every key always present."""
        return self.pipeline.contacts

    @property
    def materials(self) -> list[Material]:
        """The materials in use (each once), in the order of their indices."""
        return self.material_table.materials

    def _material_index(self, material: Material) -> int:
        return self.material_table.index(material)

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
        self._check_placement(positions)
        mat = self._material_index(material)
        if shape not in self.shapes:
            self.shapes.append(shape)
        self.store.clear_ghosts()
        self.pipeline.forget()  # the contacts' rows are about to change
        select = self.comm.select_owned(self.domain)
        ids = self.store.add(shape, material.density, positions, orientations, velocities, angular_velocities,
                             type_id=self.shapes.index(shape), material=mat, select=select)  # fmt: skip
        self._energy_added += _energy_bound(shape, material.density, velocities, angular_velocities)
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

    def add_wall(self, point, normal, material: Material, velocity=(0.0, 0.0, 0.0), bounds=None,
                 angular_velocity=(0.0, 0.0, 0.0), origin=None) -> int:  # fmt: skip
        """Add a plane wall through ``point`` (m) with ``normal`` pointing into the
        particles' side, moving at constant ``velocity`` (m/s) and turning at constant
        ``angular_velocity`` (rad/s, world) about ``origin`` (m at t = 0, moving with the
        wall; default ``point``); infinite, or acting only where the contact point lies in
        ``bounds`` = ((x0, y0, z0), (x1, y1, z1)) (m, a world box at t = 0 that moves and
        turns with the wall; +-inf leaves an axis open). Returns its index."""
        return self._add_wall(PlaneWall.make(point, normal, self._material_index(material), velocity, bounds,
                                             angular_velocity, origin))  # fmt: skip

    def add_cylinder(self, point, axis, radius: float, material: Material, inside: bool = True,
                     angular_velocity: float = 0.0, axial=None) -> int:  # fmt: skip
        """Add a cylinder wall of ``radius`` (m) about the axis through ``point`` (m) along
        ``axis``, the particles ``inside`` it (a drum) or outside (a post), turning about its
        axis at ``angular_velocity`` (rad/s, right-handed about ``axis``: counter-clockwise seen from its tip), acting
        where the contact point's coordinate along the axis from ``point`` lies in ``axial``
        = (t0, t1) m (default: everywhere). Returns its wall index."""
        return self._add_wall(CylinderWall.make(point, axis, radius, inside, self._material_index(material),
                                                angular_velocity, axial))  # fmt: skip

    def add_mesh(self, mesh, material: Material, scale: float = 1.0, offset=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                 angular_velocity=(0.0, 0.0, 0.0), origin=(0.0, 0.0, 0.0),
                 merge_angle: float = 20.0) -> int:  # fmt: skip
        """Add a triangle-mesh wall: ``mesh`` an STL file's path (ASCII or binary) or a
        (vertices (n, 3), faces (m, 3)) pair; its coordinates times ``scale``, then moved by
        ``offset`` (m), are its position at t = 0; it moves at constant ``velocity`` (m/s)
        and turns at constant ``angular_velocity`` (rad/s, world) about ``origin`` (m at t =
        0, moving with it; also the reference point of its torque). Contacts of one
        particle whose normals are within ``merge_angle`` (degrees) are one (a flat or gently
        curved surface). The mesh is validated (sqdem.mesh: degenerate and duplicate
        triangles dropped with a warning; open, non-manifold and inconsistently wound
        meshes reported in ``sim.walls.walls[k].report``). Returns its wall index."""
        return self._add_wall(MeshWall.make(mesh, self._material_index(material), scale, offset, velocity,
                                            angular_velocity, origin, merge_angle))  # fmt: skip

    def _add_wall(self, wall: PlaneWall | CylinderWall | MeshWall) -> int:
        """Add a validated wall; returns its index. A particle already on its solid side
        (WallSet.wrong_side) is an error naming it."""
        index = self.walls.add(wall)
        rows = self.store.array("x")
        k, _ = self.walls.wrong_side(rows, self.time, [index])
        if self.comm.max(np.array([k >= 0], dtype=np.int64))[0]:  # (any rank's)
            self.walls.discard_last()
            found = self.comm.allgather({"ids": self.store.array("id")[[k]] if k >= 0 else np.empty(0, np.int64),
                                         "x": rows[[k]] if k >= 0 else np.empty((0, 3))})  # fmt: skip
            raise ValueError(f"wall {index} ({_describe(wall)}) has particle id {int(found['ids'][0])} at "
                             f"{_fmt_point(found['x'][0])} m on its solid side: the particles must be on its free "
                             "side")  # fmt: skip
        self._forces_current = False
        return index

    def _check_placement(self, positions) -> None:
        """ValueError naming the first of ``positions`` (m) that the box or a wall would
        remove or expel at once: outside the box along a non-periodic axis, or on a wall's
        solid side (WallSet.wrong_side). (Malformed positions are the store's to report.)"""
        x = np.asarray(positions, dtype=float) if np.ndim(positions) == 2 else None
        if x is None or x.shape[1:] != (3,) or not np.all(np.isfinite(x)):
            return
        dom = self.domain
        out = ((x < dom.lo) | (x > dom.hi)) & ~np.asarray(dom.periodic)
        if out.any():
            k, d = np.argwhere(out)[0]
            raise ValueError(f"positions[{k}] = {_fmt_point(x[k])} m is outside the box along {'xyz'[d]}: it must be "
                             f"within [{dom.lo[d]:g}, {dom.hi[d]:g}] m (a non-periodic axis)")  # fmt: skip
        k, w = self.walls.wrong_side(x, self.time)
        if k >= 0:
            raise ValueError(f"positions[{k}] = {_fmt_point(x[k])} m is on the solid side of wall {w} "
                             f"({_describe(self.walls.walls[w])}): it must be on its free side")  # fmt: skip

    def _largest_reach(self) -> float:
        """The largest bounding-box corner radius (m) of the particle kinds (the same on
        every rank: the meshes' bins, and so their contacts, do not depend on the ranks)."""
        return max((float(np.linalg.norm(sh.semi_axes)) for sh in self.shapes), default=0.0)

    def wall_loads(self) -> np.ndarray:
        """This step's load on each wall (in the order added: planes, cylinders, meshes):
        force on the wall (N) and torque about its reference point (N m; a plane's point, a
        cylinder's axis point, a mesh's origin), (n_walls, 6); all ranks' particles (collective under MPI)."""
        loads = self.walls.loads if len(self.walls.loads) == len(self.walls) else np.zeros((len(self.walls), 6))
        return self.comm.sum(np.ascontiguousarray(loads))

    @property
    def wall_contacts(self) -> dict[str, np.ndarray]:
        """This step's particle-wall contacts: ids, walls, overlap (m), normal (particle ->
        wall), point (m), force (N, normal)."""
        return self.walls.contacts

    def set_pair(self, material_a: Material, material_b: Material, restitution: float | None = None,
                 friction: float | None = None, rolling_friction: float | None = None,
                 cohesion_energy_density: float | None = None) -> None:  # fmt: skip
        """Override the mixing rules for one pair of materials: restitution in (0, 1],
        friction, rolling_friction and cohesion_energy_density (J/m^3) >= 0."""
        a, b = self._material_index(material_a), self._material_index(material_b)
        self.material_table.set_pair(a, b, restitution=restitution, friction=friction,
                                     rolling_friction=rolling_friction,
                                     cohesion_energy_density=cohesion_energy_density)  # fmt: skip

    def pair_property(self, name: str, a: int, b: int) -> float:
        """Restitution, friction, rolling_friction or cohesion_energy_density between
        materials a and b (indices): an override if set, else the geometric mean of the two
        materials' values."""
        return self.material_table.pair_property(name, a, b)

    @property
    def contact_model(self) -> str:
        """ "point" or "patch" (see the class docstring); may be changed between runs."""
        return self._contact_model

    @contact_model.setter
    def contact_model(self, model: str) -> None:
        laws.ContactLaw(self.normal_model, model=model, limit_force=self.limit_normal_force)  # (validates them)
        self._contact_model = model
        self._law_cache = None

    @property
    def contact_law(self) -> laws.ContactLaw:
        """The contact law of this simulation's materials: its normal model, Mindlin
        friction, rolling resistance where some pair has it, cohesion where some pair has it."""
        mt = self.material_table
        return laws.ContactLaw(self.normal_model, "mindlin",
                               self.rolling_model if mt.any_pair("rolling_friction") else "off",
                               "sjkr" if mt.any_pair("cohesion_energy_density") else "off",
                               self.contact_model, self.limit_normal_force)  # fmt: skip

    def _law_table(self) -> tuple[laws.ContactLaw, np.ndarray]:
        """The contact law and its material table (laws.PairParams columns), derived again
        only when the materials or their overrides changed (not every step)."""
        mt, cache = self.material_table, self._law_cache
        if cache is None or cache[0] is not mt or cache[1] != mt.revision:  # (restore replaces the table)
            law = self.contact_law
            cache = self._law_cache = (mt, mt.revision, law, mt.table(law, self.law_settings, laws.PairParams._fields))
        return cache[2], cache[3]

    #: dt above this fraction of the Rayleigh time draws a warning
    RAYLEIGH_FRACTION = 0.2
    #: dt above this fraction of the Rayleigh time is refused (unless allow_large_dt): a
    #: contact then lasts a few steps, and a bed blows apart (examples/settling.toml at 19 x
    #: its Rayleigh time threw all 240 particles through the walls)
    RAYLEIGH_LIMIT = 1.0

    def time_step_guidance(self, impact_speed: float = 1.0) -> dict[str, float]:
        """Time scales of the particles present (s): the smallest Rayleigh time (with each
        shape's smallest semi-axis as the radius, conservative for non-spheres), the
        shortest Hertz contact between equal particles (volume-equivalent radius) at
        ``impact_speed`` (m/s), and dt as fractions of both (every rank's particles:
        collective under MPI). See sqdem.materials.time_step_guidance."""
        if not self.shapes:
            return {}
        kinds = np.unique(np.column_stack([self.store.array("type"), self.store.array("material")]), axis=0)
        kinds = np.unique(self.comm.allgather({"kinds": kinds.astype(np.int64)})["kinds"], axis=0)  # every rank's
        pairs = [(self.shapes[int(t)], self.materials[int(m)]) for t, m in kinds]
        return time_step_guidance(pairs, self.dt, impact_speed, lambda *a: laws.NORMAL_LAWS["hertz"].reference(*a)[1])

    def check_time_step(self) -> None:
        """Refuse dt above RAYLEIGH_LIMIT of the particles' Rayleigh time (ValueError, unless
        allow_large_dt), warn above RAYLEIGH_FRACTION; once per set of shapes and materials,
        and only where something can touch (collective under MPI). Every run calls it."""
        kinds = (len(self.shapes), len(self.materials))  # (the same on every rank)
        if self._dt_checked == kinds or (self.n_particles < 2 and not self.walls):
            return  # checked for these particles already, or nothing can touch
        self._dt_checked = kinds
        g = self.time_step_guidance()
        if g and g["dt_over_rayleigh"] > self.RAYLEIGH_LIMIT and not self.allow_large_dt:
            self._dt_checked = None  # (checked again at the next run)
            raise ValueError(f"dt = {self.dt:g} s is out of range: it is {100 * g['dt_over_rayleigh']:.0f}% of the "
                             f"Rayleigh time {g['rayleigh_time']:.3g} s and must be at most "
                             f"{100 * self.RAYLEIGH_LIMIT:.0f}% of it (below {100 * self.RAYLEIGH_FRACTION:.0f}% "
                             "advised; allow_large_dt = true runs it anyway)")  # fmt: skip
        if g and g["dt_over_rayleigh"] > self.RAYLEIGH_FRACTION:
            log.warning("dt = %g s is %.0f%% of the Rayleigh time %.3g s (keep it below %.0f%%); the Hertz contact "
                        "at 1 m/s lasts %.3g s = %.0f steps", self.dt, 100 * g["dt_over_rayleigh"],
                        g["rayleigh_time"], 100 * self.RAYLEIGH_FRACTION, g["hertz_time"],
                        g["hertz_time"] / self.dt)  # fmt: skip
        self._check_mesh_sizes()

    def _check_mesh_sizes(self) -> None:
        """Warn of a mesh wall smaller across than the largest particle: usually a wrong
        scale (an STL in mm read as m, or one in m scaled by 0.001)."""
        largest = 2.0 * max((sh.bounding_radius for sh in self.shapes), default=0.0)
        for k, wall in enumerate(self.walls.walls):
            if isinstance(wall, MeshWall):
                size = float(np.linalg.norm(wall.vertices.max(axis=0) - wall.vertices.min(axis=0)))
                if size < largest:
                    log.warning("mesh wall %d ('%s') is %.3g m across, less than the largest particle (%.3g m): is "
                                "its scale right? (an STL in mm needs scale 0.001, one in m scale 1)", k, wall.name,
                                size, largest)  # fmt: skip

    # -- the step loop ---------------------------------------------------------------------
    def run(self, steps: int) -> None:
        """Advance by ``steps`` time steps (pours insert at their event steps)."""
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps = {steps!r} is out of range: it must be >= 0")
        end = self.step + steps
        if steps:
            self._remember_positions()  # (the paths start here: the user may have moved particles between runs)
        while True:  # segments between pour events; run(0) only brings forces and contacts up to date
            for job in self.pours:
                if job.last_step != self.step and job.pour.next_event(self.step, self.dt) == self.step:
                    self._pour(job)
            upcoming = [job.pour.next_event(self.step + 1, self.dt) for job in self.pours]
            self._advance(min([end] + [s for s in upcoming if s is not None]) - self.step)
            if self.step >= end:
                break
        if steps and self.step % health.HEALTH_EVERY:
            self.check_health()  # (a run's last steps are checked too)

    def _advance(self, steps: int) -> None:
        """The step loop proper."""
        if not self._ready:
            self._reneighbor()
            self.check_time_step()
            self._forces_current = False
        if not self._forces_current:
            self._compute_forces(spring_dt=0.0)  # forces of the current state: springs not stretched
        if self._energy_reference is None and steps:  # the energy check's first reference
            self._energy_reference, self._energy_added = self._energies(), 0.0
        clock, t = time.perf_counter, self.timing
        for _ in range(steps):
            t0 = clock()
            integrate.first_half(self.store, self.dt, self._scheme)
            t1 = clock()
            if self.comm.any(self.neighbor.needs_rebuild(self.store)):
                self._reneighbor()
                t["neighbor"] += clock() - t1
            else:
                self.comm.forward(self.store)
                t["communication"] += clock() - t1
            self.time = (self.step + 1) * self.dt  # forces at the new time level
            self._compute_forces()
            self._track_overlap()
            t2 = clock()
            integrate.second_half(self.store, self.dt)
            t["integration"] += clock() - t2 + t1 - t0
            self.step += 1
            self.stats["steps"] += 1
            if self.step % health.HEALTH_EVERY == 0:
                self.check_health()

    def scale_particles(self, factor: float, hold_mass: bool = False) -> None:
        """Scale every particle's semi-axes by ``factor`` (> 0) about its centre: particle
        growth (sqdem.prepare). Bounding and volume-equivalent radii follow; masses go as
        factor^3 and inertias as factor^5, or with ``hold_mass`` masses stay and inertias go
        as factor^2. Velocities and angular velocities are kept (the angular momenta are
        scaled with the inertias). The kinds' shapes are scaled alike, the pair list is
        rebuilt before the next step and the energy check starts afresh (growth feeds the
        contacts' energy). Collective under MPI (the same factor everywhere)."""
        f = float(factor)
        if not (math.isfinite(f) and f > 0.0):
            raise ValueError(f"factor = {factor!r} is out of range: it must be finite and > 0")
        s = self.store
        s.clear_ghosts()
        s.array("semi_axes")[:] *= f
        s.array("bounding_radius")[:] *= f
        inertia_power = 2 if hold_mass else 5
        if hold_mass:
            s.array("density")[:] /= f**3
        else:
            s.array("mass")[:] *= f**3
        s.array("inertia")[:] *= f**inertia_power
        s.array("angmom")[:] *= f**inertia_power
        self.shapes = [Superquadric(tuple(f * a for a in sh.semi_axes), sh.blockiness) for sh in self.shapes]
        self._smallest = (-1, math.inf)
        self._geometry_changed()

    def scale_box(self, factors) -> None:
        """Scale the box's periodic axes by ``factors`` (three numbers > 0, 1 along the open
        axes) about its centre c, the particles' centres mapped with it, x -> c + f (x - c):
        stress-controlled compression (sqdem.prepare.compress). Velocities are kept (they are
        the particles' motion relative to the box's homogeneous strain), the contacts keep
        their history; the pair list is rebuilt before the next step and the energy check
        starts afresh (a compression feeds the contacts' energy). Collective under MPI, with
        the same factors everywhere: every subdomain maps onto its scaled self, so no
        particle changes rank."""
        f = np.asarray(factors, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)) or np.any(f <= 0.0):
            raise ValueError(f"factors = {np.asarray(factors).tolist()!r} must be three finite numbers > 0")
        dom = self.domain
        fixed = ~dom.periodic & (f != 1.0)
        if fixed.any():
            axis = "xyz"[int(np.argmax(fixed))]
            raise ValueError(f"factors = {f.tolist()!r}: the box is not periodic along {axis}, whose factor must be 1 "
                             "(its walls do not move with the box)")  # fmt: skip
        centre = 0.5 * (dom.lo + dom.hi)
        s = self.store
        s.clear_ghosts()
        x = s.array("x")
        x[:] = centre + f * (x - centre)
        lo, hi = centre + f * (dom.lo - centre), centre + f * (dom.hi - centre)
        self.domain = Domain(lo, hi, dom.periodic)
        dec = self.comm.dec
        edges = [centre[d] + f[d] * (dec.edges[d] - centre[d]) for d in range(3)]
        self.comm.dec = Decomposition(lo, hi, dec.periodic, dec.grid, dec.rank, edges)
        self._geometry_changed()

    def _geometry_changed(self) -> None:
        """After scale_particles or scale_box: every gap changed without any travel, so no
        pair's separation certificate holds; no contacts until the next detection (the
        ghosts' rows are gone); the pair list and the forces are stale; the energy check
        starts afresh (the change fed the contacts' energy)."""
        self.pipeline.forget_separations()
        self.pipeline.forget()
        self._ready = False
        self._forces_current = False
        self._energy_reference = None

    def refresh_contacts(self) -> None:
        """Work this step's contacts out again (``contacts``, ``wall_contacts``, the forces),
        springs not advanced: a simulation read from a checkpoint has its particles' forces
        but not its contact table. For measuring (sqdem.analysis); a run goes on as well."""
        self._forces_current = False
        self.run(0)

    # -- health --------------------------------------------------------------------------------
    def check_health(self) -> None:
        """Run the health checks now (sqdem.health; the step loop does every HEALTH_EVERY
        steps): raise the first failure's HealthError (on_failure = "stop") or log it, once
        per check (on_failure = "warn"). Collective under MPI."""
        failure = self._diagnose()
        if failure is None:
            return
        if self.on_failure == "stop":
            raise failure
        if failure.check not in self._health_warned:
            self._health_warned.add(failure.check)
            log.warning("%s (on_failure = 'warn': going on; this check is not reported again)", failure)

    def _diagnose(self) -> health.HealthError | None:
        s, comm = self.store, self.comm
        rows = health.non_finite_rows(s)
        if comm.any(len(rows) > 0):
            return self._failure("non-finite", rows, "a particle's state is not finite (NaN or inf)")
        x = s.array("x")
        k, w = self.walls.wrong_side(x, self.time, margin=s.array("bounding_radius"))
        if comm.any(k >= 0):
            w = int(comm.max(w))  # (the same wall named on every rank)
            wall = f" (wall {w}: {_describe(self.walls.walls[w])})"
            return self._failure("tunnelling", np.array([k] if k >= 0 else [], dtype=np.int64),
                                 f"a particle went through a wall{wall}: its centre is beyond it by more than its "
                                 "bounding radius")  # fmt: skip
        k, w, face, since = self._through_mesh()
        if comm.any(k >= 0):
            w, face, since = (int(comm.max(v)) for v in (w, face, since))  # (one rank's, named on every rank)
            return self._failure("tunnelling", np.array([k] if k >= 0 else [], dtype=np.int64),
                                 f"a particle went through a wall (wall {w}: {_describe(self.walls.walls[w])}): its "
                                 f"centre crossed its face {face} since step {since}")  # fmt: skip
        worst, seen_at, ids, x = self._deepest_seen
        self._deepest_seen = _NOTHING_SEEN
        top = float(comm.max(worst))
        if top > self.max_overlap_fraction:
            mine = worst == top  # (the rank, or ranks, that saw it; named as they were then)
            return self._failure("overlap", np.empty(0, dtype=np.int64), f"at step "
                                 f"{int(comm.max(seen_at if mine else 0))} an overlap of {100 * top:.0f}% of the "
                                 "smaller particle's smallest semi-axis (the limit, max_overlap_fraction: "
                                 f"{100 * self.max_overlap_fraction:.0f}%)",
                                 seen=(ids, x) if mine else None)  # fmt: skip
        if self.max_lost is not None:
            limit = self.max_lost * s.next_id if self.max_lost < 1.0 else self.max_lost
            if self.lost_particles > limit:
                return health.HealthError(self.step, "lost", self.lost_ids[-health.MAX_NAMED:],
                                          np.empty((0, 3)), f"step {self.step}: lost check failed: "
                                          f"{self.lost_particles} of the {s.next_id} particles added left the box, "
                                          f"more than max_lost = {self.max_lost:g}; the last ids lost: "
                                          f"{self.lost_ids[-health.MAX_NAMED:]}")  # fmt: skip
        previous, self._energy_reference = self._energy_reference, self._energies()
        energy = self._energy_reference[0]
        added, self._energy_added = self._energy_added, 0.0  # (every rank adds every particle's: global already)
        if previous is not None and not self._external:
            reference, stored_then = previous
            supplied = reference + stored_then + added
            # (gravity's and the walls' share, and the floor, only where the rest is exceeded)
            if energy > health.ENERGY_GROWTH * supplied and energy > health.ENERGY_GROWTH * (
                    supplied + self._energy_supply()) and energy > 0.5 * self._total_mass() * health.QUIET_SPEED**2:
                speed = np.linalg.norm(s.array("v"), axis=1)
                fastest = np.argsort(speed)[::-1][: health.MAX_NAMED]
                return self._failure("energy", fastest, f"the kinetic energy grew to {energy:.3g} J from "
                                     f"{reference:.3g} J since the last check, more than {health.ENERGY_GROWTH:g} x "
                                     "what gravity, the walls and the particles added could supply")  # fmt: skip
        return None

    def _remember_positions(self) -> None:
        """Keep where the local particles are now, for the next check's paths (only while
        there are mesh walls)."""
        if not self.walls.has_meshes:
            self._positions_then = None
            return
        self._positions_then = (self.step, self.time, self.store.array("id").copy(), self.store.array("x").copy())

    def _through_mesh(self) -> tuple[int, int, int, int]:
        """The first local row whose centre went through a mesh wall's face since the last
        check (its straight path, the minimum image, relative to the mesh; a particle that
        came to this rank since is followed from the next check), the wall, the face and the
        step of the last check, or (-1, -1, -1, -1); then keeps where the particles are now.

        Paths shorter than (1 - max_overlap_fraction) times the particle's smallest
        semi-axis are not followed: a centre at distance d from a face overlaps it by at
        least the smallest semi-axis minus d, so such a path through a face has an overlap
        beyond the limit at its ends, which the overlap check sees (at the start the
        previous check's, at the end this one's). Only the fast are followed."""
        then = self._positions_then
        self._remember_positions()
        if then is None or self._positions_then is None:
            return -1, -1, -1, -1
        step_then, time_then, ids_then, x_then = then
        if not len(ids_then):
            return -1, -1, -1, -1
        ids, x = self.store.array("id"), self.store.array("x")
        if np.array_equal(ids, ids_then):  # (the usual case: the same rows)
            rows, end, then = np.arange(len(ids)), x, x_then
        else:
            order = np.argsort(ids_then)
            at = order[np.minimum(np.searchsorted(ids_then, ids, sorter=order), len(order) - 1)]
            rows = np.flatnonzero(ids_then[at] == ids)
            end, then = x[rows], x_then[at[rows]]
        start = end - self.domain.minimum_image(end - then)
        semi = self.store.array("semi_axes")[rows]
        shortest = (1.0 - self.max_overlap_fraction) * np.minimum(np.minimum(semi[:, 0], semi[:, 1]), semi[:, 2])
        k, w, face = self.walls.through_mesh(start, end, time_then, self.time, self._largest_reach(), shortest)
        return (int(rows[k]), w, face, step_then) if k >= 0 else (-1, -1, -1, -1)

    def _track_overlap(self) -> None:
        """Keep this step's deepest contact (pairs and walls) if it is the deepest since the
        last health check (local: no communication). Skipped when no overlap reaches the
        limit even against the smallest particle present (the usual step: two maxima)."""
        w = self.walls.contacts
        deepest = max(self.pipeline.max_overlap(), float(w["overlap"].max()) if len(w["overlap"]) else 0.0)
        if deepest <= self.max_overlap_fraction * self._smallest_semi_axis():
            return
        ratio, i, j = self._deepest_here()
        if ratio > self._deepest_seen[0]:
            rows = [r for r in (i, j) if r >= 0]
            self._deepest_seen = (ratio, self.step + 1, self.store.array("id", ghosts=True)[rows].copy(),
                                  self.store.array("x", ghosts=True)[rows].copy())  # fmt: skip

    def _deepest_here(self) -> tuple[float, int, int]:
        """This rank's deepest contact of this step, pairs and walls: (its overlap over the
        smaller of the two particles' smallest semi-axes, row i, row j (-1: a wall)), or
        (0, -1, -1) without contacts."""
        semi = self.store.array("semi_axes", ghosts=True)
        ratio, i, j = self.pipeline.deepest(semi)
        w = self.walls.contacts
        wall_ratio, k = deepest_single(w["overlap"], w["rows"], semi) if len(w["rows"]) else (0.0, -1)
        return (wall_ratio, int(w["rows"][k]), -1) if wall_ratio > ratio else (ratio, i, j)

    def _smallest_semi_axis(self) -> float:
        """The smallest semi-axis of the shapes present (m; of every rank: the shapes are)."""
        if self._smallest[0] != len(self.shapes):
            self._smallest = (len(self.shapes), min((min(sh.semi_axes) for sh in self.shapes), default=math.inf))
        return self._smallest[1]

    def _energies(self) -> tuple[float, float]:
        """(kinetic energy, an upper bound of the elastic energy the contacts hold) now (J,
        all ranks'): the second the sum of normal force times overlap (Hertz's energy is 2/5
        of it, Hooke's 1/2)."""
        w = self.wall_contacts
        elastic = self.pipeline.elastic_bound() + float(np.abs(w["force"]) @ w["overlap"])
        kinetic, elastic = self.comm.sum(np.array([health.kinetic_energy(self.store), elastic]))
        return float(kinetic), float(elastic)

    def _total_mass(self) -> float:
        return float(self.comm.sum(float(np.sum(self.store.array("mass")))))

    def _energy_supply(self) -> float:
        """What gravity and the walls can give the particles between two health checks at
        most (J): the whole mass falling the box's height along gravity, and moving at twice
        the fastest wall surface's speed (inf along a periodic axis of gravity)."""
        mass = self._total_mass()
        g = float(np.linalg.norm(self.gravity))
        dom = self.domain
        height = 0.0
        if g > 0.0:
            along = np.abs(self.gravity) / g
            height = math.inf if np.any(along[np.asarray(dom.periodic)] > 0.0) else float(along @ dom.length)
        speed = self.walls.fastest_surface(float(np.linalg.norm(dom.length)))
        return mass * (g * height + 2.0 * speed * speed)

    def _failure(self, check: str, rows: np.ndarray, what: str, seen=None) -> health.HealthError:
        """The HealthError of ``check`` at this step, naming the particles of the local
        ``rows`` and the (ids, positions) ``seen`` of every rank (collective)."""
        s = self.store
        ids, x = (s.array("id")[rows], s.array("x")[rows]) if seen is None else seen
        found = self.comm.allgather({"ids": np.asarray(ids, dtype=np.int64),
                                     "x": np.asarray(x, dtype=float).reshape(-1, 3)})  # fmt: skip
        ids, order = np.unique(found["ids"], return_index=True)
        ids, x = ids[: health.MAX_NAMED], found["x"][order][: health.MAX_NAMED]
        named = ", ".join(f"{i} at {_fmt_point(p)} m" for i, p in zip(ids.tolist(), x, strict=True))
        speeds = np.linalg.norm(s.array("v"), axis=1)
        fastest = float(self.comm.max(float(np.max(speeds[np.isfinite(speeds)], initial=0.0))))
        cause = health.likely_cause(self.time_step_guidance(), fastest)
        more = f" (of {len(found['ids'])})" if len(found["ids"]) > health.MAX_NAMED else ""
        message = f"step {self.step}: {check} check failed: {what}; particle(s){more} {named}; likely cause: {cause}"
        return health.HealthError(self.step, check, ids, x, message)

    # -- pours -------------------------------------------------------------------------------
    def add_pour(self, pour, materials: Sequence[Material]) -> None:
        """Insert particles at a rate during the run: ``pour`` is a sqdem.insert.Pour,
        ``materials[k]`` the material of its template k. Insertion happens at the whole
        steps nearest after each of the pour's event times."""
        if len(materials) != len(pour.templates):
            raise ValueError(f"materials has {len(materials)} entries; the pour has {len(pour.templates)} templates")
        self.pours.append(_PourJob(pour, [self._material_index(m) for m in materials]))

    def _pour(self, job: _PourJob) -> None:
        job.last_step = self.step
        self.store.clear_ghosts()
        self._ready = False
        new = job.pour.insert(self.time, existing=self.existing_particles())
        for k in np.unique(new.template):
            rows = new.template == k
            shape = job.pour.templates[k]
            velocity = np.broadcast_to(np.asarray(job.pour.velocity, dtype=float), (int(rows.sum()), 3))
            self.add_particles(shape, self.materials[job.materials[k]], new.positions[rows], new.orientations[rows],
                               velocity)  # fmt: skip
        if job.pour.deficit:
            log.info("step %d: the pour region is full; %d particle(s) owed", self.step, job.pour.deficit)

    def existing_particles(self) -> tuple[np.ndarray, np.ndarray, tuple[list[Superquadric], np.ndarray]]:
        """(positions (n, 3) m, orientations (n, 4), (shapes, shape index per particle)) of
        all particles, as sqdem.insert takes them to avoid overlaps; collective under MPI,
        where every rank then inserts the same new particles (the same seed and the same
        existing ones, ordered by id) and keeps its share."""
        s = self.store
        rows = self.comm.gather_by_id({"ids": s.array("id"), "x": s.array("x"), "q": s.array("q"),
                                       "type": s.array("type")})  # fmt: skip
        return rows["x"], rows["q"], (self.shapes, rows["type"])

    def _reneighbor(self) -> None:
        """Exchange (periodic wrap, lost particles), borders (ghosts), pair list."""
        self.store.clear_ghosts()
        self._migrate()
        self._remove_lost()
        if self.debug_checks:
            self._check_ownership()
        radius = self.store.array("bounding_radius")
        r_max = self.comm.max(float(radius.max()) if len(radius) else 0.0)
        if r_max > 0.0 and self.store.n_local > self.SORT_MIN_PARTICLES:
            self._sort_by_cell(2.0 * r_max)
        if r_max > 0.0 and (self.neighbor is None or self._skin_from_particles is None):
            # the skin is fixed by the first particles (0.3 x their largest bounding radius)
            if self._skin_from_particles is None:
                self._skin_from_particles = self._skin if self._skin is not None else 0.3 * r_max
            self.neighbor = NeighborList(self._skin_from_particles)
        elif self.neighbor is None:
            self.neighbor = NeighborList(1.0)  # no particles yet: an empty list until some arrive
        skin = self.neighbor.skin if r_max > 0.0 else 0.0
        self._cutoff = 2.0 * r_max + skin
        if self.comm.too_thin(self._cutoff):  # larger particles arrived since a rebalance
            self._migrate(rebalance=True)
        self.comm.borders(self.store, self._cutoff)
        self.neighbor.build(self.store)
        ids = self.store.array("id", ghosts=True)
        self.history.rebuild(ids[self.neighbor.pairs_i], ids[self.neighbor.pairs_j])
        # volume-equivalent radii of locals and ghosts (m): rows change only here
        self._update_volume_radii()
        self.stats["neighbor_builds"] += 1
        self._ready = True

    #: rebalance only when the most loaded rank holds at least this many particles above the mean
    REBALANCE_MIN_EXCESS = 16

    #: a rebalance asks for slabs this fraction above the cut-off, so that a slab of exactly
    #: the cut-off does not fail comm.too_thin after the round-off of the new boundaries
    REBALANCE_CUTOFF_MARGIN = 1e-9

    def _migrate(self, rebalance: bool = False) -> None:
        """Particles that left their subdomain move to the rank that owns them (under MPI), with
        the contact histories they own (a pair's by its lower id, a wall contact's by its
        particle); first, when the load is uneven (or ``rebalance``: a slab is thinner than
        the cut-off), the slab boundaries move (rebalance)."""
        counts = self.comm.counts(self.store.n_local)
        excess = counts.max() - counts.mean()
        if rebalance or (self.rebalance_threshold and self._cutoff > 0.0 and excess >= self.REBALANCE_MIN_EXCESS
                         and counts.max() > self.rebalance_threshold * counts.mean()):  # fmt: skip
            if self.comm.rebalance(self.store, self._cutoff * (1.0 + self.REBALANCE_CUTOFF_MARGIN)):
                self.rebalances += 1
        self.comm.migrate(self.store, (self.history, self.walls))

    def _check_ownership(self) -> None:
        """Every particle inserted and not lost is owned by exactly one rank, the one whose
        subdomain holds it (debug_checks)."""
        s = self.store
        ids = self.comm.allgather({"ids": s.array("id")})["ids"]
        misplaced = int(self.comm.sum(int(np.count_nonzero(~self.comm.owns(s.array("x"))))))
        inserted = self._inserted_ids()
        unique, counts = np.unique(ids, return_counts=True)
        missing = np.setdiff1d(inserted, unique)
        if len(unique) != len(ids) or len(missing) or len(unique) != len(inserted) or misplaced:
            raise RuntimeError(f"step {self.step}: particle ownership broken: duplicated ids "
                               f"{unique[counts > 1][:10].tolist()}, missing ids {missing[:10].tolist()}, "
                               f"{misplaced} particle(s) outside their rank's subdomain")  # fmt: skip

    def _inserted_ids(self) -> np.ndarray:
        """The ids that should exist: every id given out, less the lost ones."""
        return np.setdiff1d(np.arange(self.store.next_id), np.asarray(self.lost_ids, dtype=np.int64))

    def _update_volume_radii(self) -> None:
        """Volume-equivalent radii (m) of locals and ghosts; rows change only when the
        neighbour list is rebuilt (or restored)."""
        mass, density = self.store.array("mass", ghosts=True), self.store.array("density", ghosts=True)
        self._r_volume = np.cbrt(3.0 * mass / (4.0 * math.pi * density))

    #: from this many particles the store is sorted by cell at each re-neighbouring
    SORT_MIN_PARTICLES = 2048

    def _sort_by_cell(self, cell: float) -> None:
        """Reorder the local particles by cell (z, then y, then x; cells of ``cell`` m) so
        that neighbours lie close in memory: the pair loops then read mostly cached rows.
        Contact histories are keyed by particle id and follow."""
        x = self.store.array("x")
        lo = x.min(axis=0)
        idx = np.floor((x - lo) / cell).astype(np.int64)
        dims = idx.max(axis=0) + 1
        key = (idx[:, 2] * dims[1] + idx[:, 1]) * dims[0] + idx[:, 0]
        order = np.argsort(key, kind="stable")
        if np.any(order != np.arange(len(order))):
            self.store.permute(order)

    #: where every particle is a sphere, detect and compute the pair forces in one pass
    #: (contact.loops.sphere_pairs; the same results, bit for bit, as the two passes)
    FUSE_SPHERES = True

    def _compute_forces(self, spring_dt: float | None = None) -> None:
        clock, t = time.perf_counter, self.timing
        t0 = clock()
        self._spring_dt = self.dt if spring_dt is None else spring_dt
        forces.reset_with_gravity(self.store, self.gravity)
        for ext in self._external:
            ext.apply(self.store, self.time)
        t1 = clock()
        law, table = self._law_table()
        radius_mode = RADIUS_MODES[self.contact_radius]
        spheres = None  # every particle a sphere: detection and pair forces in one pass (timed as detection)
        if self.FUSE_SPHERES and self.shapes and all(shape.is_sphere for shape in self.shapes):
            spheres = SphereForces(law, table, self._r_volume, radius_mode, self._spring_dt)
        self.pipeline.detect(self.store, self.neighbor, self.step, self.stats, spheres)
        t2 = clock()
        self.pipeline.forces(self.store, self.neighbor, self.walls, law, table, self._r_volume, radius_mode,
                             self._spring_dt, self.step, self.time, self._largest_reach(), self.stats)  # fmt: skip
        t3 = clock()
        self.comm.reverse(self.store)
        t["communication"] += clock() - t3
        t["detection"] += t2 - t1
        t["forces"] += t3 - t2 + t1 - t0
        self._forces_current = True

    def _remove_lost(self) -> None:
        lost = self.domain.enforce(self.store)
        ids = self.store.remove(lost) if lost.size else np.empty(0, dtype=np.int64)
        ids = self.comm.gather_ids(ids)  # every rank counts every rank's losses
        if ids.size:
            self.lost_particles += len(ids)
            self.lost_ids.extend(int(i) for i in ids)
            first = self.lost_particles == len(ids)
            # the first loss is a warning; later ones (a hopper discharging) are counted in
            # lost_particles / lost_ids (and the thermo's "lost" column) and logged at info level
            log.log(logging.WARNING if first else logging.INFO,
                    "step %d: %d particle(s) left the box and were removed (ids %s); %d lost in total%s", self.step,
                    len(ids), ids[:10].tolist(), self.lost_particles,
                    " (later losses: info level)" if first else "")  # fmt: skip

    # -- checkpoints ---------------------------------------------------------------------------
    def config(self) -> dict:
        """The constructor's arguments (JSON-compatible), so that a checkpoint can rebuild
        the simulation it came from."""
        return {
            "box": [self.domain.lo.tolist(), self.domain.hi.tolist()],
            "periodic": [bool(p) for p in self.domain.periodic],
            "dt": self.dt,
            "gravity": self.gravity.tolist(),
            "rotation_integrator": self.rotation_integrator,
            "neighbor_skin": self._skin,
            "contact_radius": self.contact_radius,
            "damping": self.damping,
            "normal_model": self.normal_model,
            "hooke_velocity": self.hooke_velocity,
            "contact_model": self.contact_model,
            "limit_normal_force": self.limit_normal_force,
            "rolling_model": self.rolling_model,
            "allow_large_dt": self.allow_large_dt,
            "on_failure": self.on_failure,
            "max_overlap_fraction": self.max_overlap_fraction,
            "max_lost": self.max_lost,
        }

    # -- observables -----------------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        """The number of particles (all ranks'; collective under MPI)."""
        return int(self.comm.sum(self.store.n_local))

    @property
    def n_local(self) -> int:
        """The number of particles this process owns."""
        return self.store.n_local

    def state(self) -> State:
        """Per-particle state (see State) of all particles (every rank's, on every rank:
        collective under MPI): copies, all at the same whole step."""
        fields = self._local_rows(("ids", "id"), ("positions", "x"), ("orientations", "q"), ("velocities", "v"),
                                  ("angular_velocities", "omega"), ("angular_momenta", "angmom"))  # fmt: skip
        return State(time=self.time, step=self.step, **self.comm.gather_by_id(fields))

    def _local_rows(self, *fields: tuple[str, str]) -> dict[str, np.ndarray]:
        """Copies of this process's particles' store ``fields`` (output name, store name),
        rows ordered by id, positions wrapped into periodic boxes."""
        s = self.store
        order = np.argsort(s.array("id"), kind="stable")
        out = {name: s.array(field)[order].copy() for name, field in fields}
        if "positions" in out:
            x, dom = out["positions"], self.domain
            for d in np.flatnonzero(dom.periodic):  # between re-neighbourings x may be past a face
                x[:, d] = dom.lo[d] + np.mod(x[:, d] - dom.lo[d], dom.length[d])
        return out

    def frame(self, local: bool = False) -> dict[str, np.ndarray]:
        """Per-particle data for output, rows ordered by id: ids, types (shape index),
        positions (m), orientations, velocities (m/s), angular_velocities (rad/s, world),
        forces (N, of the last step), semi_axes (m), blockiness, masses (kg). All particles
        (collective under MPI), or this process's only with ``local`` (each rank writes its
        own piece)."""
        out = self._local_rows(("ids", "id"), ("positions", "x"), ("orientations", "q"), ("velocities", "v"),
                               ("angular_velocities", "omega"), ("types", "type"), ("forces", "f"),
                               ("semi_axes", "semi_axes"), ("blockiness", "blockiness"),
                               ("masses", "mass"))  # fmt: skip
        return out if local else self.comm.gather_by_id(out)

    def global_stats(self) -> dict[str, int]:
        """``stats`` of the whole run (collective under MPI): counts summed over ranks, the
        steps and re-neighbourings as every rank counts them."""
        local = np.array([self.stats[k] for k in STAT_NAMES], dtype=np.int64)
        total, most = self.comm.sum(local), self.comm.max(local)
        return {k: int(most[i] if k in EVENT_STATS else total[i]) for i, k in enumerate(STAT_NAMES)}

    def totals(self) -> dict[str, int]:
        """Global counts (collective under MPI): particles, this step's contacts and wall
        contacts, the run's fallbacks and unconverged contacts (summed over ranks), lost
        particles, and the fewest and most particles on one rank."""
        local = np.array([self.store.n_local, len(self.contacts["overlap"]), len(self.wall_contacts["overlap"]),
                          self.stats["fallbacks"], self.stats["unconverged"]], dtype=np.int64)  # fmt: skip
        total = self.comm.sum(local)
        per_rank = self.comm.counts(self.store.n_local)
        return {"particles": int(total[0]), "contacts": int(total[1]), "wall_contacts": int(total[2]),
                "fallbacks": int(total[3]), "unconverged": int(total[4]), "lost": self.lost_particles,
                "rank_min": int(per_rank.min()), "rank_max": int(per_rank.max())}  # fmt: skip

    def max_overlap_ratio(self) -> float:
        """The largest overlap of this step's contacts relative to the smaller of the two
        particles' smallest semi-axes (walls: the particle's); 0 without contacts."""
        return float(self.comm.max(self._deepest_here()[0]))

    def kinetic_energy(self) -> tuple[float, float]:
        """(translational, rotational) kinetic energy, J. Rotational = 1/2 L_b . I^-1 L_b."""
        s = self.store
        trans = 0.5 * float(np.sum(s.array("mass") * np.sum(s.array("v") ** 2, axis=1)))
        l_body = np.einsum("nji,nj->ni", rotation_matrix(s.array("q")), s.array("angmom"))
        rot = 0.5 * float(np.sum(l_body**2 / s.array("inertia")))
        trans, rot = self.comm.sum(np.array([trans, rot]))
        return float(trans), float(rot)
