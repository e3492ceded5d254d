"""Triangle-mesh walls: reading (STL, ASCII or binary, through trimesh; or arrays),
validation, topology and the binning of the features for the wall neighbour search.

A mesh wall is rigid: its vertices V0 (m at t = 0: the file's coordinates times
``scale``, then moved by ``offset``) move at a constant velocity u and turn at a constant
angular velocity w about an origin o (m at t = 0, moving with the mesh), like a plane
wall: at time t a vertex is at o + u t + R(t) (V0 - o). Its faces are two-sided, so the
winding of an open sheet (a hopper, a chute) does not matter. Contact:
sqdem.contact.triangle.

Validation, on reading: vertices closer than 1e-9 of the mesh's size are merged (STL
stores each triangle's corners); degenerate triangles (repeated corners, or an area below
1e-12 of the size squared) and duplicates are dropped, with a warning naming them; open
meshes (rim edges), inconsistent winding and non-manifold edges (more than two faces;
each face then has its own rim there) are reported in :attr:`MeshWall.report` and logged.

Neighbour search: the faces, the active edges and the corner vertices are binned once,
in the mesh's frame at t = 0, on a sparse grid of cells one particle reach wide (only the
cells near the mesh are stored, in a hash table: a particle finds its cell in O(1)). A
feature goes into every cell whose centre lies within reach + the cell's half-diagonal of
it, so a particle needs only its centre's cell, and the cost per step scales with the
particles near the mesh, not with the mesh's size.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from ..rotation import turned
from .common import vector3

__all__ = ["MeshWall", "read_mesh"]

log = logging.getLogger("sqdem")

#: an edge whose faces' normals differ by less than this (sine of the angle) is flat: not a feature
FLAT_SINE = 1e-7
#: the most (cell, feature) entries of a mesh's bins (16 bytes each while binning, 8 after); cells
#: grow beyond one particle reach to stay below it (a floor of many square metres under small particles)
MAX_ENTRIES = 20_000_000
#: vertices closer than this fraction of the mesh's size are one (STL repeats the corners of every triangle)
MERGE_TOL = 1e-9
#: a triangle of area below this times the size squared is degenerate (dropped)
DEGENERATE_AREA = 1e-12
#: the least reach (m) the bins are built for (a mesh binned before any particle exists)
MIN_BIN_REACH = 1e-300


def read_mesh(source, scale: float = 1.0, offset=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices (m), faces, name) of an STL file (path) or of a (vertices, faces) pair:
    vertices (n, 3) times ``scale``, plus ``offset`` (m); faces (m, 3) vertex indices."""
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"mesh scale = {scale!r} is out of range: it must be finite and > 0")
    shift = vector3("mesh", "offset", offset)
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        name = path.name
        if not path.is_file():
            raise ValueError(f"mesh file = '{path}' does not exist")
        if path.suffix.lower() != ".stl":
            raise ValueError(f"mesh file = '{path}' must be an STL file (.stl, ASCII or binary)")
        import trimesh

        try:
            loaded = trimesh.load_mesh(str(path), file_type="stl", process=False)
        except Exception as exc:  # trimesh raises many kinds on a malformed file
            raise ValueError(f"mesh file = '{path}' could not be read as STL: {exc}") from None
        if isinstance(loaded, trimesh.Scene):  # an ASCII STL of several solids
            loaded = loaded.to_mesh()
        vertices, faces = np.asarray(loaded.vertices, dtype=float), np.asarray(loaded.faces)
        if not len(faces):
            raise ValueError(f"mesh file = '{path}' holds no triangles")
    else:
        name = "arrays"
        try:
            vertices, faces = source
        except (TypeError, ValueError):
            raise ValueError("mesh = must be an STL file's path or a (vertices, faces) pair") from None
        vertices, faces = np.asarray(vertices, dtype=float), np.asarray(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or not len(vertices):
            raise ValueError(f"mesh vertices of shape {vertices.shape} must be (n, 3) with n >= 1")
        if faces.ndim != 2 or faces.shape[1] != 3 or not len(faces):
            raise ValueError(f"mesh faces of shape {faces.shape} must be (m, 3) with m >= 1")
        if not np.issubdtype(faces.dtype, np.integer):
            raise ValueError(f"mesh faces must be integer vertex indices, not {faces.dtype}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(f"mesh faces index vertices {faces.min()}..{faces.max()}: they must lie in "
                             f"0..{len(vertices) - 1}")  # fmt: skip
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"mesh '{name}' has non-finite vertex coordinates")
    return vertices * scale + shift, faces.astype(np.int64), name


def _merge_vertices(vertices: np.ndarray, faces: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    keys = np.round((vertices - vertices.min(axis=0)) / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return vertices[first], inverse.reshape(-1)[faces]


def _listed(indices: np.ndarray) -> str:
    shown = ", ".join(str(int(i)) for i in indices[:8])
    return shown + (f", ... ({len(indices)} in all)" if len(indices) > 8 else "")


@dataclass(eq=False)
class MeshWall:
    """A triangle-mesh wall; see the module docstring. Build it with :meth:`make`."""

    vertices: np.ndarray  # (n, 3) m at t = 0
    faces: np.ndarray  # (m, 3) vertex indices
    material: int
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    merge_angle: float = 20.0  # degrees
    name: str = "arrays"
    report: dict = field(default_factory=dict)

    limited = False

    @classmethod
    def make(cls, source, material: int, scale: float = 1.0, offset=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
             angular_velocity=(0.0, 0.0, 0.0), origin=(0.0, 0.0, 0.0),
             merge_angle: float = 20.0) -> MeshWall:  # fmt: skip
        """Read, validate and clean a mesh (see the module docstring); ``merge_angle``
        (degrees, in [0, 90)): contacts of one particle whose normals are closer than this
        are one contact (a flat or gently curved surface)."""
        vertices, faces, name = read_mesh(source, scale, offset)
        merge_angle = float(merge_angle)
        if not 0.0 <= merge_angle < 90.0:
            raise ValueError(f"mesh merge_angle = {merge_angle!r} is out of range: it must be in [0, 90) degrees")
        size = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
        if size == 0.0:
            raise ValueError(f"mesh '{name}' has all its vertices at one point")
        vertices, faces = _merge_vertices(vertices, faces, MERGE_TOL * size)
        a, b, c = (vertices[faces[:, k]] for k in range(3))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
        degenerate = np.flatnonzero(repeated | (area <= DEGENERATE_AREA * size * size))
        _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
        duplicate = np.setdiff1d(np.arange(len(faces)), np.union1d(first, degenerate))
        if len(degenerate):
            log.warning("mesh '%s': dropped %d degenerate triangles (repeated corners or zero area): faces %s", name,
                        len(degenerate), _listed(degenerate))  # fmt: skip
        if len(duplicate):
            log.warning("mesh '%s': dropped %d duplicate triangles: faces %s", name, len(duplicate), _listed(duplicate))
        good = np.setdiff1d(np.arange(len(faces)), np.union1d(degenerate, duplicate))
        if not len(good):
            raise ValueError(f"mesh '{name}' has no non-degenerate triangles")
        report = {"degenerate_dropped": len(degenerate), "duplicates_dropped": len(duplicate)}
        wall = cls(vertices, faces[good], int(material), vector3("mesh", "velocity", velocity),
                   vector3("mesh", "angular_velocity", angular_velocity), vector3("mesh", "origin", origin),
                   merge_angle, name,
                   report)  # fmt: skip
        return wall

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=float)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self._topology()
        self._bins: tuple | None = None
        self._bins_reach = 0.0
        self._placed: tuple | None = None
        self._rotations: list[tuple[float, np.ndarray]] = []

    # --- topology -------------------------------------------------------------------------
    def _topology(self) -> None:
        """Face normals; edges with their faces and far vertices (a rim edge: second face
        -1); the active edges (not flat) and the corner vertices; vertex neighbours."""
        v, f = self.vertices, self.faces
        nf = len(f)
        normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        self.normals = normal / np.linalg.norm(normal, axis=1)[:, None]
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        face_of = np.tile(np.arange(nf), 3)
        far = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
        key = np.sort(directed, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        order = np.argsort(inverse, kind="stable")
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        pair = counts == 2
        a, b = order[starts[pair]], order[starts[pair] + 1]
        single = order[starts[counts == 1]]
        multi = np.flatnonzero(counts[inverse] > 2)  # non-manifold: each face gets its own rim there
        rims = np.concatenate([single, multi])
        edges = np.concatenate([key[a], key[rims]])
        edge_faces = np.concatenate([np.column_stack([face_of[a], face_of[b]]),
                                     np.column_stack([face_of[rims], np.full(len(rims), -1)])])  # fmt: skip
        edge_far = np.concatenate([np.column_stack([far[a], far[b]]), np.column_stack([far[rims], far[rims]])])
        n1, n2 = self.normals[face_of[a]], self.normals[face_of[b]]
        sine = np.linalg.norm(np.cross(n1, n2), axis=1)
        fold = np.flatnonzero((sine < FLAT_SINE) & (np.einsum("ij,ij->i", n1, n2) < 0.0))
        active = np.ones(len(edges), dtype=bool)
        active[: len(a)] = sine >= FLAT_SINE  # flat edges are no features
        if len(fold):  # a sheet folded back onto itself: a rim for each face
            active[fold] = True
            edge_faces[fold, 1] = -1
            edges = np.concatenate([edges, key[a[fold]]])
            edge_faces = np.concatenate([edge_faces, np.column_stack([face_of[b[fold]], np.full(len(fold), -1)])])
            edge_far = np.concatenate([edge_far, np.column_stack([far[b[fold]], far[b[fold]]])])
            active = np.concatenate([active, np.ones(len(fold), dtype=bool)])
        self.edges = np.ascontiguousarray(edges[active])
        self.edge_faces = np.ascontiguousarray(edge_faces[active])
        self.edge_opposite = np.ascontiguousarray(edge_far[active])
        self.corners = np.unique(self.edges).astype(np.int64)
        # every vertex's neighbours (all edges, flat ones too), as a CSR list
        both = np.unique(key, axis=0)
        src = np.concatenate([both[:, 0], both[:, 1]])
        dst = np.concatenate([both[:, 1], both[:, 0]])
        order = np.argsort(src, kind="stable")
        self.neighbour_list = dst[order].astype(np.int64)
        self.neighbour_start = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=len(v)))]).astype(np.int64)
        consistent = (directed[a, 0] == directed[b, 1]) & (directed[a, 1] == directed[b, 0])
        self.report.update({
            "vertices": len(v), "faces": nf, "rim_edges": len(single), "non_manifold_edges": int((counts > 2).sum()),
            "inconsistent_edges": int((~consistent).sum()), "feature_edges": len(self.edges),
            "corner_vertices": len(self.corners),
        })  # fmt: skip
        if len(single):
            log.info("mesh '%s': open, with %d rim edges (particles touch its rims as edges)", self.name, len(single))
        if (counts > 2).any():
            log.warning("mesh '%s': %d non-manifold edges (shared by more than two triangles; each triangle has its "
                        "own rim there)", self.name, int((counts > 2).sum()))  # fmt: skip
        if (~consistent).any():
            log.info("mesh '%s': the winding of %d edges' triangles is inconsistent (harmless: faces are two-sided)",
                     self.name, int((~consistent).sum()))  # fmt: skip

    # --- motion ---------------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        return bool(self.velocity.any() or self.angular_velocity.any())

    def rotation(self, time: float) -> np.ndarray:
        """R(t); the last two times' kept (each step's contacts and each health check ask)."""
        if not self.angular_velocity.any():
            return np.eye(3)
        for kept_time, rot in self._rotations:
            if kept_time == time:
                return rot
        rot = turned(self.angular_velocity, time)
        self._rotations = [(time, rot), *self._rotations[:1]]
        return rot

    def centre(self, time: float) -> np.ndarray:
        """Where the origin is at ``time`` (m)."""
        return self.origin + self.velocity * time

    def placed(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (m), unit face normals) at ``time`` (s), world frame."""
        if not self.moving:
            return self.vertices, self.normals
        if self._placed is not None and self._placed[0] == time:
            return self._placed[1], self._placed[2]
        rot = self.rotation(time)
        vertices = np.ascontiguousarray(self.centre(time) + (self.vertices - self.origin) @ rot.T)
        normals = np.ascontiguousarray(self.normals @ rot.T)
        self._placed = (time, vertices, normals)
        return vertices, normals

    # --- neighbour search -----------------------------------------------------------------
    def bins(self, reach: float) -> tuple:
        """The features binned for particles of bounding radius up to ``reach`` (m): (grid
        lower corner (m, frame at t = 0), cell size (m), dims, the hash table of the
        occupied cells (their indices, -1 empty) and of their numbers k, the cells' first
        entries (k: start[k]..start[k + 1]), the entries' feature codes); rebuilt when a
        larger reach is asked for."""
        if self._bins is None or reach > self._bins_reach:
            self._bins_reach = max(reach, MIN_BIN_REACH)
            self._bins = _bin_features(self.vertices, self.faces, self.edges, self.corners, self._bins_reach)
        return self._bins

    def surface(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (m), faces) at ``time``, for output."""
        return self.placed(time)[0], self.faces

    # --- tunnelling -----------------------------------------------------------------------
    def first_crossing(self, start: np.ndarray, end: np.ndarray, time_start: float, time_end: float,
                       reach: float, shortest: np.ndarray) -> tuple[int, int]:  # fmt: skip
        """The first row whose centre went through a face on the straight way from
        ``start`` (m, (n, 3), world, at ``time_start``) to ``end`` (at ``time_end``),
        relative to the mesh (a chord of the path: the health checks' interval is short),
        and that face, or (-1, -1); rows whose way is shorter than ``shortest`` (m, per row)
        are not followed. Faces are found through the bins for particles of bounding-box
        corner radius ``reach`` (m): O(path length / reach) cells per row."""
        if not len(start):
            return -1, -1
        lo, cell, dims, table, slots, first, items = self.bins(reach)
        frames = np.empty((2, 4, 3))
        for k, t in enumerate((time_start, time_end)):
            frames[k, :3], frames[k, 3] = self.rotation(t), self.centre(t)
        row, face = _first_crossing(np.ascontiguousarray(start, dtype=float), np.ascontiguousarray(end, dtype=float),
                                    frames, self.origin, self.vertices, self.faces, self.normals, lo, cell, dims,
                                    table, slots, first, items, max(reach, MIN_BIN_REACH),
                                    np.ascontiguousarray(shortest, dtype=float))  # fmt: skip
        return int(row), int(face)


def _bin_features(vertices, faces, edges, corners, reach: float) -> tuple:
    """See MeshWall.bins."""
    lo_v, hi_v = vertices.min(axis=0), vertices.max(axis=0)
    # every feature's box of corners (m), to bound the cells the passes visit
    boxes = [vertices[faces], vertices[edges], vertices[corners][:, None, :]]
    box_lo = np.concatenate([b.min(axis=1) for b in boxes])
    box_hi = np.concatenate([b.max(axis=1) for b in boxes])
    cell = reach
    none = np.empty(0, dtype=np.int64)
    while True:  # cells twice as large while the entries would pass MAX_ENTRIES (a floor of many m^2)
        lo = lo_v - reach - cell
        dims = np.maximum(np.ceil((hi_v + reach + cell - lo) / cell).astype(np.int64), 1)
        margin = reach + 0.5 * math.sqrt(3.0) * cell
        visited = np.prod(np.floor((box_hi - box_lo + 2.0 * margin) / cell) + 1.0, axis=1).sum()
        if float(np.prod(dims.astype(float))) >= 2.0**62 or visited > 8.0 * MAX_ENTRIES:
            cell *= 2.0
            continue
        total = _bin_pass(vertices, faces, edges, corners, lo, cell, dims, margin, none, none, False)
        if total <= MAX_ENTRIES:
            break
        cell *= 2.0
    keys, items = np.empty(total, dtype=np.int64), np.empty(total, dtype=np.int64)
    _bin_pass(vertices, faces, edges, corners, lo, cell, dims, margin, keys, items, True)
    order = np.argsort(keys, kind="stable")
    keys, items = keys[order], items[order]
    cells, first = np.unique(keys, return_index=True)
    table = np.full(max(4, 1 << int(2 * len(cells)).bit_length()), -1, dtype=np.int64)  # load factor <= 1/2
    slots = np.empty(len(table), dtype=np.int64)
    _fill_table(cells, table, slots)
    return lo, cell, dims, table, slots, np.append(first, total).astype(np.int64), items


@njit(cache=True, error_model="numpy")
def _first_crossing(start_world, end_world, frames, origin, vertices, faces, normals, lo, cell, dims, table,
                    table_cells, cell_start, cell_items, spacing, shortest):  # fmt: skip
    """See MeshWall.first_crossing. The paths' ends are taken to the mesh's frame at t = 0,
    origin + R^T (x - c), with frames[0] = (R, c) at the start's time (rows 0-2: R, row 3:
    c) and frames[1] at the end's; the features are there. Each path, clipped to
    the grid, is sampled every ``spacing`` (m) at most; the faces of the samples' cells are
    tested. A face is binned into every cell whose centre lies within reach + the cell's
    half-diagonal of it (_bin_features), so the cell of a sample within spacing/2 <= reach
    of the crossing point lists the face crossed. Paths shorter than shortest[row] are
    skipped."""
    n_faces = faces.shape[0]
    d = np.empty(3)
    p = np.empty(3)
    start, end = np.empty((1, 3)), np.empty((1, 3))
    for row in range(start_world.shape[0]):
        for ax in range(3):
            start[0, ax], end[0, ax] = origin[ax], origin[ax]
            for k in range(3):
                start[0, ax] += frames[0, k, ax] * (start_world[row, k] - frames[0, 3, k])
                end[0, ax] += frames[1, k, ax] * (end_world[row, k] - frames[1, 3, k])
        i = 0
        for ax in range(3):
            d[ax] = end[i, ax] - start[i, ax]
        if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < shortest[row] * shortest[row]:
            continue
        t0, t1 = 0.0, 1.0
        for ax in range(3):  # clip to the grid's box (Liang-Barsky)
            hi = lo[ax] + dims[ax] * cell
            if d[ax] == 0.0:
                if start[i, ax] < lo[ax] or start[i, ax] > hi:
                    t0 = 2.0
            else:
                ta, tb = (lo[ax] - start[i, ax]) / d[ax], (hi - start[i, ax]) / d[ax]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
        if not t0 <= t1:  # (outside the grid, or a non-finite path: the non-finite check's)
            continue
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * (t1 - t0)
        samples = int(length / spacing) + 1
        last_key = -1
        for k in range(samples + 1):
            t = t0 + (t1 - t0) * k / samples
            key = 0
            for ax in range(3):
                p[ax] = start[i, ax] + t * d[ax]
                key = key * dims[ax] + min(max(int(math.floor((p[ax] - lo[ax]) / cell)), 0), dims[ax] - 1)
            if key == last_key:  # (a short path: its samples share a cell)
                continue
            last_key = key
            probe = table_slot(key, table.shape[0])
            while table[probe] != key and table[probe] != -1:
                probe = (probe + 1) & (table.shape[0] - 1)
            if table[probe] == -1:
                continue
            c = table_cells[probe]
            for slot in range(cell_start[c], cell_start[c + 1]):
                f = cell_items[slot]
                if f < n_faces and _segment_crosses(start, end, i, vertices, faces, normals, f):
                    return row, f
    return -1, -1


@njit(cache=True, error_model="numpy", inline="always")
def _segment_crosses(start, end, i, vertices, faces, normals, f):
    """Whether the segment start[i]-end[i] passes through face f (its ends strictly on
    opposite sides of the face's plane, the crossing point inside it or on its rim)."""
    v = faces[f, 0]
    nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
    da = (start[i, 0] - vertices[v, 0]) * nx + (start[i, 1] - vertices[v, 1]) * ny + (start[i, 2] - vertices[v, 2]) * nz
    db = (end[i, 0] - vertices[v, 0]) * nx + (end[i, 1] - vertices[v, 1]) * ny + (end[i, 2] - vertices[v, 2]) * nz
    if not da * db < 0.0:
        return False
    s = da / (da - db)
    x = start[i, 0] + s * (end[i, 0] - start[i, 0])
    y = start[i, 1] + s * (end[i, 1] - start[i, 1])
    z = start[i, 2] + s * (end[i, 2] - start[i, 2])
    for k in range(3):  # on the inner side of each edge (the normal's sense)
        p, q = faces[f, k], faces[f, (k + 1) % 3]
        ex, ey, ez = vertices[q, 0] - vertices[p, 0], vertices[q, 1] - vertices[p, 1], vertices[q, 2] - vertices[p, 2]
        rx, ry, rz = x - vertices[p, 0], y - vertices[p, 1], z - vertices[p, 2]
        if (ey * rz - ez * ry) * nx + (ez * rx - ex * rz) * ny + (ex * ry - ey * rx) * nz < 0.0:
            return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def table_slot(key, size):
    """The first slot of ``key`` in an open-addressing table of ``size`` (a power of 2)
    slots (Fibonacci hashing: the high bits of key times 2^64 / golden ratio)."""
    mixed = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    return np.int64((mixed >> np.uint64(20)) & np.uint64(size - 1))


@njit(cache=True, error_model="numpy")
def _fill_table(cells, table, slots):
    """Store cell k (index cells[k]) in the table with linear probing: table[s] = the
    cell's index, slots[s] = k."""
    size = table.shape[0]
    for k in range(cells.shape[0]):
        s = table_slot(cells[k], size)
        while table[s] != -1:
            s = (s + 1) & (size - 1)
        table[s] = cells[k]
        slots[s] = k


@njit(cache=True, error_model="numpy", inline="always")
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@njit(cache=True, error_model="numpy", inline="always")
def point_triangle_sq(px, py, pz, ax, ay, az, bx, by, bz, cx_, cy_, cz_):
    """Squared distance (m^2) from the point p to the triangle abc, all as scalars
    (Ericson, Real-Time Collision Detection, 2005, 5.1.5: the closest point by Voronoi
    regions)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx_ - ax, cy_ - ay, cz_ - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1, d2 = _dot(abx, aby, abz, apx, apy, apz), _dot(acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:
        return _dot(apx, apy, apz, apx, apy, apz)
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3, d4 = _dot(abx, aby, abz, bpx, bpy, bpz), _dot(acx, acy, acz, bpx, bpy, bpz)
    if d3 >= 0.0 and d4 <= d3:
        return _dot(bpx, bpy, bpz, bpx, bpy, bpz)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        rx, ry, rz = apx - t * abx, apy - t * aby, apz - t * abz
        return _dot(rx, ry, rz, rx, ry, rz)
    cpx, cpy, cpz = px - cx_, py - cy_, pz - cz_
    d5, d6 = _dot(abx, aby, abz, cpx, cpy, cpz), _dot(acx, acy, acz, cpx, cpy, cpz)
    if d6 >= 0.0 and d5 <= d6:
        return _dot(cpx, cpy, cpz, cpx, cpy, cpz)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        rx, ry, rz = apx - t * acx, apy - t * acy, apz - t * acz
        return _dot(rx, ry, rz, rx, ry, rz)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        rx, ry, rz = bpx - t * (cx_ - bx), bpy - t * (cy_ - by), bpz - t * (cz_ - bz)
        return _dot(rx, ry, rz, rx, ry, rz)
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    rx, ry, rz = apx - v * abx - w * acx, apy - v * aby - w * acy, apz - v * abz - w * acz
    return _dot(rx, ry, rz, rx, ry, rz)


@njit(cache=True, error_model="numpy")
def _point_segment_sq(p, a, b):
    ab, ap = b - a, p - a
    t = min(max((ab @ ap) / (ab @ ab), 0.0), 1.0)
    r = ap - t * ab
    return r @ r


@njit(cache=True, error_model="numpy")
def _bin_pass(vertices, faces, edges, corners, lo, cell, dims, margin, keys, items, fill):
    """Count (fill False) or write (keys[c], items[c] = cell index, feature code) the
    (cell, feature) pairs of every feature and the cells whose centre lies within
    ``margin`` of it; returns their number."""
    nf, ne = faces.shape[0], edges.shape[0]
    count = 0
    centre = np.empty(3)
    for code in range(nf + ne + corners.shape[0]):
        if code < nf:
            pts = vertices[faces[code]]
        elif code < nf + ne:
            pts = vertices[edges[code - nf]]
        else:
            pts = vertices[corners[code - nf - ne] : corners[code - nf - ne] + 1]
        k_lo = np.empty(3, dtype=np.int64)
        k_hi = np.empty(3, dtype=np.int64)
        for ax in range(3):
            lo_f, hi_f = pts[:, ax].min() - margin, pts[:, ax].max() + margin
            k_lo[ax] = max(int(math.floor((lo_f - lo[ax]) / cell)), 0)
            k_hi[ax] = min(int(math.floor((hi_f - lo[ax]) / cell)), dims[ax] - 1)
        for i in range(k_lo[0], k_hi[0] + 1):
            centre[0] = lo[0] + (i + 0.5) * cell
            for j in range(k_lo[1], k_hi[1] + 1):
                centre[1] = lo[1] + (j + 0.5) * cell
                for k in range(k_lo[2], k_hi[2] + 1):
                    centre[2] = lo[2] + (k + 0.5) * cell
                    if code < nf:
                        d2 = point_triangle_sq(centre[0], centre[1], centre[2], pts[0, 0], pts[0, 1], pts[0, 2],
                                               pts[1, 0], pts[1, 1], pts[1, 2], pts[2, 0], pts[2, 1], pts[2, 2])
                    elif code < nf + ne:
                        d2 = _point_segment_sq(centre, pts[0], pts[1])
                    else:
                        r = centre - pts[0]
                        d2 = r @ r
                    if d2 <= margin * margin:
                        if fill:
                            keys[count] = (i * dims[1] + j) * dims[2] + k
                            items[count] = code
                        count += 1
    return count
