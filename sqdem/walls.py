"""Walls: rigid plane walls, infinite or bounded, moving at constant velocity; cylinders
(drums and posts), optionally rotating about their axis; triangle meshes (sqdem.mesh,
contact: sqdem.contact.triangle), translating and turning.

A plane wall is a point p (m, at t = 0), a unit normal n pointing into the particles'
side, a material, a velocity u (m/s) and an angular velocity w (rad/s) about an origin o
(m, at t = 0; it moves with the wall): at time t it is the plane through
o + u t + R(t) (p - o) with normal R(t) n, R(t) the rotation by |w| t about w, and its
surface moves at u + w x (x - o - u t). A
particle touches it where its support point in -n lies behind the plane (sqdem.contact.
detect.plane_contact); the overlap is that depth. A *bounded* wall acts only where the
contact point lies inside an axis-aligned world box (m, at t = 0, moving with the wall),
for example the four pieces of a floor around a hopper's outlet. Its rim is not a contact
of its own: a particle whose contact point passes the bound stops feeling the wall (use a
triangle mesh, where the rim is made of edges, when that matters).

A cylinder wall is an axis (a point a and a unit direction d), a radius R and a side:
particles inside it (a drum) or outside (a post), optionally only where the contact
point's axial coordinate (x - a).d lies in a range; it may turn about its axis at an
angular velocity (rad/s; right-handed about d: counter-clockwise seen from its tip), which moves its
surface at omega d x (x - a) (sqdem.contact.detect.cylinder_contact).

Contact state (tangential spring, held radius) is carried from step to step by the key
(particle id, wall index); a particle touching a mesh at several places has several
contacts of one key, told apart by their normals (contact.history.match_wall_contacts).
The loads on each wall (force, and torque about its reference point: a plane's point, a
cylinder's axis point, a mesh's origin) are summed every step (:attr:`WallSet.loads`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .contact import models
from .contact.detect import detect_cylinders, detect_planes
from .contact.history import match_wall_contacts
from .contact.triangle import detect_mesh
from .mesh import MeshWall
from .rotation import turned

__all__ = ["PlaneWall", "CylinderWall", "MeshWall", "WallSet"]

_NO_WALL_CONTACTS: dict[str, np.ndarray] = {
    "ids": np.empty(0, dtype=np.int64), "rows": np.empty(0, dtype=np.int64), "walls": np.empty(0, dtype=np.int64),
    "overlap": np.empty(0), "normal": np.empty((0, 3)), "point": np.empty((0, 3)), "force": np.empty(0),
}  # fmt: skip


def _vector(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"wall {name} = {np.asarray(value).tolist()!r} must be a finite 3-vector")
    return arr


_IDENTITY = np.eye(3)


@dataclass(frozen=True)
class PlaneWall:
    """A plane wall; see the module docstring. ``bounds`` = (lo, hi) world box (m) at
    t = 0, or None for an infinite plane."""

    point: np.ndarray
    normal: np.ndarray
    material: int
    velocity: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray] | None = None
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def limited(self) -> bool:
        """Whether the wall acts only within bounds."""
        return self.bounds is not None

    def acts_at(self, points: np.ndarray, time: float) -> np.ndarray:
        """Whether the wall acts at each contact point (m) at ``time``: inside its bounds,
        tested in its frame at t = 0."""
        rot, centre = self.at(time)[2], self.origin + self.velocity * time
        p0 = self.origin + (points - centre) @ rot
        return np.all((p0 >= self.bounds[0]) & (p0 <= self.bounds[1]), axis=1)

    def rotation(self, time: float) -> np.ndarray:
        """R(t): the rotation (3 x 3) by |w| t about w (Rodrigues)."""
        return turned(self.angular_velocity, time)

    def at(self, time: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(point (m), unit normal, rotation R(t)) of the plane at ``time`` (s)."""
        if not self.angular_velocity.any():  # (most walls: no matrix work)
            return self.point + self.velocity * time, self.normal, _IDENTITY
        rot = self.rotation(time)
        centre = self.origin + self.velocity * time
        return centre + rot @ (self.point - self.origin), rot @ self.normal, rot

    @classmethod
    def make(cls, point, normal, material: int, velocity=(0.0, 0.0, 0.0), bounds=None, angular_velocity=(0.0, 0.0, 0.0),
             origin=None) -> PlaneWall:  # fmt: skip
        """Validated wall: finite 3-vectors, a non-zero normal (normalised), bounds a pair
        of 3-vectors with lo <= hi (an axis may be unbounded: -inf/inf); origin defaults to
        the point."""
        p, n, u = _vector("point", point), _vector("normal", normal), _vector("velocity", velocity)
        w = _vector("angular_velocity", angular_velocity)
        o = p.copy() if origin is None else _vector("origin", origin)
        if not np.linalg.norm(n) > 0.0:
            raise ValueError("wall normal = [0.0, 0.0, 0.0] must be non-zero")
        box = None
        if bounds is not None:
            try:
                lo, hi = (np.asarray(b, dtype=float) for b in bounds)
            except (TypeError, ValueError):
                raise ValueError(f"wall bounds = {bounds!r} must be ((x0, y0, z0), (x1, y1, z1))") from None
            if lo.shape != (3,) or hi.shape != (3,) or np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
                raise ValueError(f"wall bounds = {bounds!r} must be ((x0, y0, z0), (x1, y1, z1)) with x0 <= x1, ...")
            box = (lo, hi)
        return cls(p, n / np.linalg.norm(n), int(material), u, box, w, o)


@dataclass(frozen=True)
class CylinderWall:
    """A cylinder wall; see the module docstring. ``axial`` = (t0, t1) m along the axis
    from ``point`` where it acts, or None (infinite)."""

    point: np.ndarray
    axis: np.ndarray
    radius: float
    inside: bool
    material: int
    angular_velocity: float = 0.0
    axial: tuple[float, float] | None = None

    @classmethod
    def make(cls, point, axis, radius: float, inside: bool, material: int, angular_velocity: float = 0.0,
             axial=None) -> CylinderWall:  # fmt: skip
        """Validated cylinder: finite vectors, a non-zero axis (normalised), radius > 0,
        axial = (t0, t1) with t0 < t1 (or None)."""
        p, d = _vector("point", point), _vector("axis", axis)
        if not np.linalg.norm(d) > 0.0:
            raise ValueError("cylinder axis = [0.0, 0.0, 0.0] must be non-zero")
        radius, omega = float(radius), float(angular_velocity)
        if not (np.isfinite(radius) and radius > 0.0):
            raise ValueError(f"cylinder radius = {radius!r} is out of range: it must be finite and > 0 (m)")
        if not np.isfinite(omega):
            raise ValueError(f"cylinder angular_velocity = {omega!r} must be finite (rad/s)")
        span = None
        if axial is not None:
            t0, t1 = (float(v) for v in axial)
            if not t0 < t1:
                raise ValueError(f"cylinder axial = {tuple(axial)!r} must be (t0, t1) with t0 < t1 (m along the axis)")
            span = (t0, t1)
        return cls(p, d / np.linalg.norm(d), radius, bool(inside), int(material), omega, span)

    @property
    def limited(self) -> bool:
        """Whether the cylinder acts only over an axial range."""
        return self.axial is not None

    def acts_at(self, points: np.ndarray, time: float) -> np.ndarray:
        """Whether the cylinder acts at each contact point (m): within its axial range."""
        t = (points - self.point) @ self.axis
        return (t >= self.axial[0]) & (t <= self.axial[1])


class WallSet:
    """The walls of a simulation (planes, cylinders, meshes) and their contacts' state
    between steps."""

    def __init__(self) -> None:
        self.walls: list[PlaneWall | CylinderWall | MeshWall] = []
        self._keys = np.empty(0, dtype=np.int64)  # (particle id << 32) | wall, of last step's contacts
        self._state = np.empty((0, 4))  # per contact: tangential spring (m), held radius (m)
        self._normals = np.empty((0, 3))  # per contact: its normal (to tell a mesh's contacts of one particle apart)
        self.contacts: dict[str, np.ndarray] = _NO_WALL_CONTACTS
        #: this step's loads on each wall: force (N, on the wall) and torque about its
        #: reference point (N m), (n_walls, 6); this process's particles' share under MPI
        self.loads = np.zeros((0, 6))
        # detection output, reused from step to step: particle rows, walls, records
        self._buffers = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 7)))

    def __len__(self) -> int:
        return len(self.walls)

    def add(self, wall: PlaneWall | CylinderWall | MeshWall) -> int:
        self.walls.append(wall)
        return len(self.walls) - 1

    def apply(self, store, time: float, common: tuple, law: tuple, spring_dt: float, step: int,
              reach: float) -> tuple[int, int]:  # fmt: skip
        """Detect the wall contacts of the local particles at ``time`` (s) and add their
        forces and torques to the store; sum each wall's loads. ``common`` and ``law`` are
        the per-particle arrays and the contact law's tables of models.apply_wall_forces;
        ``step`` staggers the radius checks (models._radius_due); ``reach`` (m) is the
        largest particle kind's bounding-box corner radius (the meshes' bins).
        Returns (contacts, held radii refreshed)."""
        n, m = store.n_local, len(self.walls)
        plane_ids = [k for k, w in enumerate(self.walls) if isinstance(w, PlaneWall)]
        cylinder_ids = [k for k, w in enumerate(self.walls) if isinstance(w, CylinderWall)]
        mesh_ids = [k for k, w in enumerate(self.walls) if isinstance(w, MeshWall)]
        placed = {k: self.walls[k].at(time) for k in plane_ids}  # (point, normal, rotation) now
        planes = np.array([np.concatenate(placed[k][:2]) for k in plane_ids]).reshape(-1, 6)
        cylinders = np.array([[*self.walls[k].point, *self.walls[k].axis, self.walls[k].radius,
                               float(self.walls[k].inside)] for k in cylinder_ids]).reshape(-1, 8)  # fmt: skip
        rows = (store.full("x"), store.full("q"), store.full("semi_axes"), store.full("blockiness"))
        meshes = [self._mesh_arguments(k, time, reach) for k in mesh_ids] if n else []

        def detect() -> int:
            count = detect_planes(n, *rows, planes, *self._buffers) if len(planes) else 0
            if len(cylinders):
                count = detect_cylinders(n, *rows, cylinders, len(plane_ids), *self._buffers, count)
            for j, arguments in enumerate(meshes):
                count = detect_mesh(n, *rows, *arguments, len(plane_ids) + len(cylinder_ids) + j, *self._buffers, count)
            return count

        count = detect()
        if count > len(self._buffers[0]):  # more contacts than ever: grow the buffers, detect again
            m_new = int(1.25 * count) + 64
            self._buffers = (np.empty(m_new, dtype=np.int64), np.empty(m_new, dtype=np.int64), np.empty((m_new, 7)))
            detect()
        particle, local, record = (b[:count].copy() for b in self._buffers)
        wall = np.array(plane_ids + cylinder_ids + mesh_ids, dtype=np.int64)[local] if count else local
        point = record[:, 4:7]
        keep = np.ones(len(particle), dtype=bool)
        for w, wl in enumerate(self.walls):  # bounded planes and cylinders: where the contact point lies
            mine = wall == w
            if wl.limited and mine.any():
                keep[mine] &= wl.acts_at(point[mine], time)
        if not keep.all():
            particle, wall, record = particle[keep], wall[keep], record[keep]
        ids = store.array("id")[particle]
        keys = (ids.astype(np.int64) << 32) | wall
        normal = record[:, 1:4]
        if np.array_equal(keys, self._keys) and (len(keys) < 2 or (keys[1:] != keys[:-1]).all()):
            state = self._state  # the same contacts as last step (a resting bed), one per key: no matching
        else:
            state = np.zeros((len(particle), 4))
            src = match_wall_contacts(self._keys, self._normals, keys, normal, self._min_cos())
            hit = src >= 0
            state[hit] = self._state[src[hit]]
        force = np.empty(len(particle))
        overlap, point = record[:, 0], record[:, 4:7]
        motion = self._motion(time, placed)
        wall_material = np.array([w.material for w in self.walls], dtype=np.int32)
        loads = np.zeros((m, 6))
        refreshes = models.apply_wall_forces(
            particle, wall, overlap, normal, point, *common, motion, wall_material, *law, state, spring_dt, step,
            keys, store.full("f"), store.full("torque"), force, loads,
        )  # fmt: skip
        self._keys, self._state, self._normals = keys, state, normal
        self.contacts = {"ids": ids, "rows": particle, "walls": wall, "overlap": overlap, "normal": normal,
                         "point": point, "force": force}  # fmt: skip
        self.loads = loads
        return len(particle), refreshes

    def _mesh_arguments(self, k: int, time: float, reach: float) -> tuple:
        """The arguments of contact.triangle.detect_mesh for mesh wall k at ``time``, its
        features binned for particles of bounding-box corner radius up to ``reach`` (m)."""
        mesh = self.walls[k]
        vertices, normals = mesh.placed(time)
        return (vertices, normals, mesh.faces, mesh.edges, mesh.edge_faces, mesh.edge_opposite, mesh.corners,
                mesh.neighbour_start, mesh.neighbour_list, *mesh.bins(reach), mesh.rotation(time),
                mesh.centre(time), mesh.origin, math.cos(math.radians(mesh.merge_angle)))  # fmt: skip

    def _min_cos(self) -> np.ndarray:
        """Per wall: the least cosine between a contact's normal and last step's for the
        contact to continue it (match_wall_contacts)."""
        return np.array([math.cos(math.radians(w.merge_angle)) if isinstance(w, MeshWall) else -2.0
                         for w in self.walls])  # fmt: skip

    def _motion(self, time: float, placed: dict) -> np.ndarray:
        """Per wall at ``time``: velocity, angular velocity, the point it turns about, its
        curvature (1/m) and its torque's reference point, as models.apply_wall_forces takes them."""
        motion = np.zeros((len(self.walls), 13))
        for w, wl in enumerate(self.walls):
            if isinstance(wl, PlaneWall):
                motion[w] = [*wl.velocity, *wl.angular_velocity, *(wl.origin + wl.velocity * time), 0.0,
                             *placed[w][0]]  # fmt: skip
            elif isinstance(wl, MeshWall):
                centre = wl.centre(time)
                motion[w] = [*wl.velocity, *wl.angular_velocity, *centre, 0.0, *centre]
            else:
                curvature = -1.0 / wl.radius if wl.inside else 1.0 / wl.radius
                motion[w] = [0.0, 0.0, 0.0, *(wl.angular_velocity * wl.axis), *wl.point, curvature, *wl.point]
        return motion

    def definitions(self) -> np.ndarray:
        """The walls as rows of 23 numbers (for checkpoints): kind (0 plane, 1 cylinder),
        then a plane's point, normal, material, velocity, bounds (NaN: none), angular
        velocity, origin, or a cylinder's point, axis, radius, inside, material, angular
        velocity, axial range (NaN: none), or a mesh's material, velocity, angular velocity,
        origin, merge angle (its vertices and faces: :meth:`geometry`)."""
        rows = []
        for w in self.walls:
            if isinstance(w, PlaneWall):
                lo, hi = w.bounds if w.bounds is not None else ([np.nan] * 3, [np.nan] * 3)
                rows.append([0.0, *w.point, *w.normal, w.material, *w.velocity, *lo, *hi, *w.angular_velocity,
                             *w.origin])  # fmt: skip
            elif isinstance(w, MeshWall):
                rows.append([2.0, w.material, *w.velocity, *w.angular_velocity, *w.origin, w.merge_angle,
                             *[0.0] * 11])  # fmt: skip
            else:
                t0, t1 = w.axial if w.axial is not None else (np.nan, np.nan)
                rows.append([1.0, *w.point, *w.axis, w.radius, float(w.inside), w.material, w.angular_velocity, t0, t1,
                             *[0.0] * 10])  # fmt: skip
        return np.array(rows, dtype=float).reshape(-1, 23)

    def geometry(self) -> dict[str, np.ndarray]:
        """The meshes' vertices (m, at t = 0) and faces, by wall index (for checkpoints)."""
        out = {}
        for k, w in enumerate(self.walls):
            if isinstance(w, MeshWall):
                out[f"mesh{k}.vertices"], out[f"mesh{k}.faces"] = w.vertices, w.faces
        return out

    @classmethod
    def from_definitions(cls, rows: np.ndarray, geometry: dict[str, np.ndarray] | None = None) -> WallSet:
        """The walls of :meth:`definitions` and :meth:`geometry` (rows of 16: fixed-
        orientation planes, as checkpoints before cylinders and rotating planes)."""
        out = cls()
        for k, r in enumerate(np.asarray(rows, dtype=float)):
            if len(r) == 23 and r[0] == 2.0:
                out.add(MeshWall(geometry[f"mesh{k}.vertices"], geometry[f"mesh{k}.faces"], int(r[1]), r[2:5],
                                 r[5:8], r[8:11], float(r[11]), "checkpoint"))  # fmt: skip
                continue
            if len(r) == 16:
                r = np.concatenate([[0.0], r, [0.0] * 3, r[0:3]])
            if r[0] == 0.0:
                bounds = None if np.isnan(r[11]) else (r[11:14], r[14:17])
                out.add(PlaneWall.make(r[1:4], r[4:7], int(r[7]), r[8:11], bounds, r[17:20], r[20:23]))
            else:
                axial = None if np.isnan(r[11]) else (r[11], r[12])
                out.add(CylinderWall.make(r[1:4], r[4:7], r[7], r[8] > 0.5, int(r[9]), r[10], axial))
        return out

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys, rows: state and normal) of last step's contacts, for migration with their particles."""
        return self._keys, np.column_stack([self._state, self._normals]).reshape(-1, 7)

    def set_table(self, keys: np.ndarray, rows: np.ndarray) -> None:
        rows = np.asarray(rows).reshape(-1, 7)
        self._keys = keys.astype(np.int64)
        self._state, self._normals = np.ascontiguousarray(rows[:, :4]), np.ascontiguousarray(rows[:, 4:])

    def snapshot(self) -> dict[str, np.ndarray]:
        """The per-contact state carried between steps (for checkpoints)."""
        return {"keys": self._keys.copy(), "state": self._state.copy(), "normals": self._normals.copy()}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self._keys, self._state = snap["keys"].astype(np.int64), snap["state"].copy()
        # (checkpoints before meshes kept no normals: NaN matches any)
        self._normals = snap["normals"].copy() if "normals" in snap else np.full((len(self._keys), 3), np.nan)
