"""WallSet: the walls of a simulation, their per-step contact detection, the contacts'
state carried between steps and the loads on each wall (see sqdem.walls)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..contact.history import match_keys, match_wall_contacts, widened
from ..contact.laws.records import STATE_WIDTH
from ..contact.loops import (
    MOTION_ANGULAR_VELOCITY,
    MOTION_AXIS,
    MOTION_CENTRE,
    MOTION_CURVATURE,
    MOTION_TORQUE_POINT,
    MOTION_VELOCITY,
    MOTION_WIDTH,
    StepContext,
    WallContacts,
    wall_forces,
)
from .common import WALL_RECORD_SURFACE, WALL_RECORD_WIDTH
from .cylinder import CylinderWall, detect_cylinders
from .mesh import MeshWall
from .plane import PlaneWall, detect_planes
from .triangle import detect_mesh

_NO_WALL_CONTACTS: dict[str, np.ndarray] = {
    "ids": np.empty(0, dtype=np.int64), "rows": np.empty(0, dtype=np.int64), "walls": np.empty(0, dtype=np.int64),
    "overlap": np.empty(0), "normal": np.empty((0, 3)), "point": np.empty((0, 3)), "force": np.empty(0),
}  # fmt: skip


@njit(cache=True, error_model="numpy")
def _behind_planes(x, points, normals, margin):
    """The first row of x more than margin[row] behind one of the planes (point, unit normal
    per plane) and that plane, or (-1, -1)."""
    for i in range(x.shape[0]):
        for p in range(points.shape[0]):
            d = ((x[i, 0] - points[p, 0]) * normals[p, 0] + (x[i, 1] - points[p, 1]) * normals[p, 1]
                 + (x[i, 2] - points[p, 2]) * normals[p, 2])  # fmt: skip
            if d < -margin[i]:
                return i, p
    return -1, -1


def _wall_keys(ids: np.ndarray, walls) -> np.ndarray:
    """The keys of wall contacts: (particle id << 32) | wall index."""
    return (ids.astype(np.int64) << 32) | walls


class WallSet:
    """The walls of a simulation (planes, cylinders, meshes) and their contacts' state
    between steps."""

    def __init__(self) -> None:
        self.walls: list[PlaneWall | CylinderWall | MeshWall] = []
        self._plane_cache: tuple | None = None  # (plane indices, (points, normals)) of static planes
        self._keys = np.empty(0, dtype=np.int64)  # (particle id << 32) | wall, of last step's contacts
        self._state = np.empty((0, STATE_WIDTH))  # per contact: the law's state (contact.laws.STATE_*)
        self._normals = np.empty((0, 3))  # per contact: its normal (to tell a mesh's contacts of one particle apart)
        self.contacts: dict[str, np.ndarray] = _NO_WALL_CONTACTS
        #: this step's loads on each wall: force (N, on the wall) and torque about its
        #: reference point (N m), (n_walls, 6); this process's particles' share under MPI
        self.loads = np.zeros((0, 6))
        # detection output, reused from step to step: particle rows, walls, records
        self._buffers = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, WALL_RECORD_WIDTH)))

    def __len__(self) -> int:
        return len(self.walls)

    def wrong_side(self, points: np.ndarray, time: float, walls=None, margin=0.0) -> tuple[int, int]:
        """The first of ``points`` (m, (n, 3)) whose centre is on a wall's solid side at
        ``time`` (s) by more than ``margin`` (m, scalar or per point), and that wall's index,
        or (-1, -1): behind an unbounded plane, outside a drum or inside a post (within its
        axial range). Of ``walls`` (indices; default all). Meshes and bounded planes are not
        checked (a ball may pass beside a bounded floor)."""
        margin = np.ascontiguousarray(np.broadcast_to(np.asarray(margin, dtype=float), (len(points),)))
        chosen = range(len(self.walls)) if walls is None else walls
        planes = [w for w in chosen if isinstance(self.walls[w], PlaneWall) and not self.walls[w].limited]
        if planes and len(points):
            k, p = _behind_planes(np.ascontiguousarray(points, dtype=float), *self._placed_planes(planes, time), margin)
            if k >= 0:
                return k, planes[p]
        for w in chosen:
            wall = self.walls[w]
            if isinstance(wall, CylinderWall):
                rel = points - wall.point
                along = rel @ wall.axis
                rho = np.linalg.norm(rel - along[:, None] * wall.axis, axis=1)
                bad = rho > wall.radius + margin if wall.inside else rho < wall.radius - margin
                if wall.axial is not None:
                    bad &= (along >= wall.axial[0]) & (along <= wall.axial[1])
            else:
                continue
            if bad.any():
                return int(np.argmax(bad)), w
        return -1, -1

    def through_mesh(self, start: np.ndarray, end: np.ndarray, time_start: float, time_end: float,
                     reach: float, shortest: np.ndarray) -> tuple[int, int, int]:  # fmt: skip
        """The first row whose centre went through a mesh wall's face on the straight way from
        ``start`` (m, (n, 3), at ``time_start``) to ``end`` (at ``time_end``), relative to the
        mesh, and the wall's index and the face's, or (-1, -1, -1) (MeshWall.first_crossing;
        ``reach``: the particles' largest bounding-box corner radius, m; ways shorter than
        ``shortest`` (m, per row) not followed)."""
        for w, wall in enumerate(self.walls):
            if isinstance(wall, MeshWall):
                k, face = wall.first_crossing(start, end, time_start, time_end, reach, shortest)
                if k >= 0:
                    return k, w, face
        return -1, -1, -1

    @property
    def has_meshes(self) -> bool:
        return any(isinstance(w, MeshWall) for w in self.walls)

    def _placed_planes(self, planes: list[int], time: float) -> tuple[np.ndarray, np.ndarray]:
        """(points (m), unit normals) of the plane walls ``planes`` at ``time``; kept while
        none of them moves (the health checks ask every few steps)."""
        key = tuple(planes)
        if self._plane_cache is not None and self._plane_cache[0] == key:
            return self._plane_cache[1]
        placed = [self.walls[w].at(time) for w in planes]
        arrays = (np.array([q[0] for q in placed]), np.array([q[1] for q in placed]))
        static = all(not self.walls[w].velocity.any() and not self.walls[w].angular_velocity.any() for w in planes)
        self._plane_cache = (key, arrays) if static else None
        return arrays

    def fastest_surface(self, reach: float) -> float:
        """The fastest a wall's surface moves (m/s): its speed plus its angular speed times
        ``reach`` (m; a cylinder's: its radius)."""
        fastest = 0.0
        for wall in self.walls:
            if isinstance(wall, CylinderWall):
                fastest = max(fastest, abs(wall.angular_velocity) * wall.radius)
            else:
                fastest = max(fastest, float(np.linalg.norm(wall.velocity))
                              + float(np.linalg.norm(wall.angular_velocity)) * reach)  # fmt: skip
        return fastest

    def add(self, wall: PlaneWall | CylinderWall | MeshWall) -> int:
        self.walls.append(wall)
        self._plane_cache = None
        return len(self.walls) - 1

    def discard_last(self) -> None:
        """Take back the wall added last (one that was refused)."""
        self.walls.pop()
        self._plane_cache = None

    def apply(self, store, time: float, bodies, law, table, spring_dt: float, step: int, radius_mode: int,
              reach: float) -> tuple[int, int, int]:  # fmt: skip
        """Detect the wall contacts of the local particles at ``time`` (s) and add their
        forces and torques to the store; sum each wall's loads. ``bodies`` are the
        per-particle arrays (contact.loops.Bodies), ``law`` and ``table`` the contact law
        and its material table, ``spring_dt`` (s) the springs' time step, ``step`` staggers
        the radius checks (contact.radius.radius_due), ``radius_mode`` the contact radius's
        (contact.radius); ``reach`` (m) is the largest particle kind's bounding-box corner
        radius (the meshes' bins). Returns (contacts, held radii refreshed, model switches:
        contact.loops.REPORT_*)."""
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

        ids_now = store.array("id")
        faces_as_patches = law.model == "patch"  # (the meshes' flat face contacts: walls.triangle.flat_under_face)
        last_normals = self._last_normals(ids_now, cylinder_ids) if len(cylinders) else None

        def detect() -> int:
            count = detect_planes(n, *rows, planes, *self._buffers) if len(planes) else 0
            if len(cylinders):
                count = detect_cylinders(n, *rows, cylinders, len(plane_ids), *self._buffers, count, last_normals,
                                         ids_now, step)  # fmt: skip
            for j, arguments in enumerate(meshes):
                count = detect_mesh(n, *rows, *arguments, faces_as_patches, len(plane_ids) + len(cylinder_ids) + j,
                                    *self._buffers, count)  # fmt: skip
            return count

        count = detect()
        if count > len(self._buffers[0]):  # more contacts than ever: grow the buffers, detect again
            m_new = int(1.25 * count) + 64
            self._buffers = (np.empty(m_new, dtype=np.int64), np.empty(m_new, dtype=np.int64),
                             np.empty((m_new, WALL_RECORD_WIDTH)))  # fmt: skip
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
        ids = ids_now[particle]
        keys = _wall_keys(ids, wall)
        normal = record[:, 1:4]
        if np.array_equal(keys, self._keys) and (len(keys) < 2 or (keys[1:] != keys[:-1]).all()):
            state = self._state  # the same contacts as last step (a resting bed), one per key: no matching
        else:
            state = np.zeros((len(particle), STATE_WIDTH))
            src = match_wall_contacts(self._keys, self._normals, keys, normal, self._min_cos())
            hit = src >= 0
            state[hit] = self._state[src[hit]]
        force = np.empty(len(particle))
        overlap, point = record[:, 0], record[:, 4:7]
        wall_material = np.array([w.material for w in self.walls], dtype=np.int32)
        surface = record[:, WALL_RECORD_SURFACE].astype(np.int64)
        contacts = WallContacts(particle, wall, overlap, normal, point, surface, self._motion(time, placed),
                                wall_material)  # fmt: skip
        loads = np.zeros((m, 6))
        refreshes, switches = wall_forces(law)(len(particle), contacts, bodies, table,
                                     StepContext(spring_dt, step, keys, radius_mode), state, store.full("f"),
                                     store.full("torque"), force, loads, np.empty((len(particle), 6)))  # fmt: skip
        self._keys, self._state, self._normals = keys, state, normal
        self.contacts = {"ids": ids, "rows": particle, "walls": wall, "overlap": overlap, "normal": normal,
                         "point": point, "force": force}  # fmt: skip
        self.loads = loads
        return len(particle), refreshes, switches

    def _last_normals(self, ids: np.ndarray, walls: list[int]) -> np.ndarray:
        """(n, len(walls), 3): last step's contact normal of each particle (``ids``) with each
        of ``walls`` (NaN where it had none), the cylinders' warm starts."""
        out = np.full((len(ids), len(walls), 3), np.nan)
        for k, w in enumerate(walls):
            hit, src = match_keys(self._keys, _wall_keys(ids, w))
            out[hit, k] = self._normals[src]
        return out

    def _mesh_arguments(self, k: int, time: float, reach: float) -> tuple:
        """The arguments of walls.triangle.detect_mesh for mesh wall k at ``time``, its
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
        """Per wall at ``time``: its motion record (contact.loops.MOTION_*): velocity, angular
        velocity, the point it turns about, its curvature (1/m) and its torque's reference point."""
        motion = np.zeros((len(self.walls), MOTION_WIDTH))
        u, w_, c, k, t = MOTION_VELOCITY, MOTION_ANGULAR_VELOCITY, MOTION_CENTRE, MOTION_CURVATURE, MOTION_TORQUE_POINT
        for w, wl in enumerate(self.walls):
            row = motion[w]
            if isinstance(wl, PlaneWall):
                row[u : u + 3], row[w_ : w_ + 3] = wl.velocity, wl.angular_velocity
                row[c : c + 3], row[t : t + 3] = wl.origin + wl.velocity * time, placed[w][0]
            elif isinstance(wl, MeshWall):
                row[u : u + 3], row[w_ : w_ + 3] = wl.velocity, wl.angular_velocity
                row[c : c + 3] = row[t : t + 3] = wl.centre(time)
            else:
                row[w_ : w_ + 3], row[c : c + 3], row[t : t + 3] = wl.angular_velocity * wl.axis, wl.point, wl.point
                row[k] = -1.0 / wl.radius if wl.inside else 1.0 / wl.radius
                row[MOTION_AXIS : MOTION_AXIS + 3] = wl.axis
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
        return self._keys, np.column_stack([self._state, self._normals]).reshape(-1, STATE_WIDTH + 3)

    def set_table(self, keys: np.ndarray, rows: np.ndarray) -> None:
        rows = np.asarray(rows).reshape(-1, STATE_WIDTH + 3)
        self._keys = keys.astype(np.int64)
        self._state = np.ascontiguousarray(rows[:, :STATE_WIDTH])
        self._normals = np.ascontiguousarray(rows[:, STATE_WIDTH:])

    def snapshot(self) -> dict[str, np.ndarray]:
        """The per-contact state carried between steps (for checkpoints)."""
        return {"keys": self._keys.copy(), "state": self._state.copy(), "normals": self._normals.copy()}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self._keys = snap["keys"].astype(np.int64)
        self._state = widened(snap["state"], STATE_WIDTH, "wall contact state")
        # (checkpoints before meshes kept no normals: NaN matches any)
        self._normals = snap["normals"].copy() if "normals" in snap else np.full((len(self._keys), 3), np.nan)
