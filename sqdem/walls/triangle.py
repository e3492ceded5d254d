"""Superquadric-triangle-mesh contact (walls made of triangles: sqdem.walls.mesh).

The mesh is the surface of a rigid solid, seen from either side: each face is two-sided
(the particle's centre picks the side). Its features are the faces, the *active* edges
(an edge between two faces that are not coplanar, or an edge of one face only: the rim
of an open mesh) and the vertices at active edges. Every contact is a penetration depth
(the smallest translation that separates the particle from the locally convex solid the
feature bounds), found with the particle's support function h(m) (the support point P
along -m is the particle's deepest point against a surface of outward normal m):

* **face** f (unit normal n, on the particle's side): overlap h(-n) - (c - V0).n, the
  plane's; a contact where P, moved onto the plane, lies inside the triangle.
* **convex edge** A-B between faces of normals n1, n2 (seen from the particle; an edge is
  convex when each face's far vertex lies behind the other face's plane; a rim edge is
  convex, its second normal being the face's outward in-plane direction): the wedge
  (the two faces' half-spaces) has outward normals on the arc from n1 to n2 only, and its
  penetration depth is the least over that arc of g(m) = h(-m) - (c - A).m (a 1-D search:
  EDGE_SAMPLES samples, then golden-section search around the best two local minima).
  A contact where the least lies inside the arc (then P lies over the edge line:
  (P - A).m' = 0) and P lies over the segment. At the arc's ends the faces answer.
* **convex vertex** V: the depth of V inside the particle (the superquadric-superquadric
  solver against a point), a contact where its normal m lies in V's normal cone
  ((W - V).m <= 0 for every neighbour W: V is the solid's highest point along m).

Concave edges and vertices need no test: there the faces on either side answer.

**No double counting.** A face whose convex edge (or vertex) is in contact is dropped:
for the same locally convex solid the edge's wedge depth is the smaller, right one (the
face's plane depth counts the wedge as if the face went on); likewise an edge whose
convex vertex is in contact. The remaining contacts of one particle with one mesh whose
normals are within ``merge_angle`` of each other (a flat or gently curved surface made
of several triangles) are one contact: the deepest. On a flat triangulated surface
every particle's deepest point lies over some triangle, so the contact is exactly the
plane's, with no jump at triangle edges.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..contact.narrow import TOUCHING, WARM_NONE, fill_record, superquadric_pair
from ..contact.patch import FACE_COSINE_WIDEST, NO_SURFACE, PLANE_WALL, face_outline, facing_axis_within
from ..contact.support import support_world
from ..rotation import rotate_inverse_scalar, rotate_scalar
from ..shape import inside_outside_scalar
from .common import WALL_RECORD_SURFACE
from .mesh import point_triangle_sq, table_slot

#: barycentric tolerance of "inside the triangle", and of "over the segment" (fraction of the edge)
FACE_TOLERANCE = 1e-9
#: samples of the edge's arc of normals before the golden-section refinement
EDGE_SAMPLES = 9
#: the refinement stops when the bracket is this narrow (rad)
EDGE_ANGLE_TOL = 1e-10
#: P lies over the edge line when |(P - A).m'| is below this times the particle's reach (loose: the support point
#: of a blocky particle moves fast with m, and a P this near the edge line is the face's contact too)
EDGE_LEVEL_TOL = 1e-3
#: the vertex's cone test tolerance, relative to the neighbour's distance
CONE_TOLERANCE = 1e-9
#: a face's support point is reused from the last face when their normals differ by less than this (sum of
#: |component| differences: the same plane's triangles, up to round-off)
SAME_NORMAL_TOL = 1e-14
#: an edge is flat (no feature) when a face's far vertex lies within this fraction of the edge's length of the
#: other face's plane; an arc of normals shorter than this (rad) has no interior
FLAT_EDGE_TOL = 1e-12
#: candidate contacts of one particle with one mesh kept before merging
MAX_CANDIDATES = 64
#: the point's radius relative to the particle's least semi-axis in the vertex test
POINT_RADIUS = 1e-7
#: two faces are coplanar (one flat surface, for the patch model) when their normals are
#: parallel to within this (1 - |cosine|: 1.4e-6 rad, round-off of a mesh written in single
#: precision) and their planes' offsets differ by less than COPLANAR_OFFSET x the particle's
#: reach (9 nm for a 10 mm cube, the same round-off: far below the micrometres of overlap a
#: patch's depths measure; a face across such a step sees the depths of the triangle it touches)
COPLANAR_COSINE_TOL = 1e-12
COPLANAR_OFFSET = 1e-6
#: the points of a face's footprint (patch.face_outline) that must lie over the flat surface:
#: a FOOTPRINT_POINTS x FOOTPRINT_POINTS grid over it (corners, edges' midpoints, centre)
FOOTPRINT_POINTS = 3

KIND_FACE, KIND_EDGE, KIND_VERTEX = 0, 1, 2


@njit(cache=True, error_model="numpy")
def flat_under_face(c, q, s, reach, nx, ny, nz, f, vertices, normals, faces, n_faces, cell_items, first, last):
    """Whether face f's contact with a particle (centre c, orientation q, shape s, reach (m);
    the contact normal n, particle -> wall) is a face on a plane for the patch model: the
    particle touches with a face (contact.patch.facing_axis_within FACE_COSINE_WIDEST: a
    held patch stays one to FACE_ANGLE_HELD, a new contact is one within FACE_ANGLE, which
    wall_patch decides), and its footprint's points
    (FOOTPRINT_POINTS^2 of the rectangle bounding it, contact.patch.face_outline), taken
    along f's normal onto f's plane, each lie on a face coplanar with f (among the faces of
    cell_items[first:last], the particle's cell). Then the plane's patch is the mesh's: the
    samples lie on the flat surface. A face over the mesh's rim or an edge is not (the
    point model's contact)."""
    k, side = facing_axis_within(q, s, nx, ny, nz, FACE_COSINE_WIDEST)
    if k < 0:
        return False
    m0, m1, m2 = normals[f, 0], normals[f, 1], normals[f, 2]
    ax, ay, az = vertices[faces[f, 0], 0], vertices[faces[f, 0], 1], vertices[faces[f, 0], 2]
    span = FOOTPRINT_POINTS - 1
    for iu in range(FOOTPRINT_POINTS):
        for iv in range(FOOTPRINT_POINTS):
            bx, by, bz = face_outline(s, k, side, 2.0 * iu / span - 1.0, 2.0 * iv / span - 1.0)
            wx, wy, wz = rotate_scalar(q[0], q[1], q[2], q[3], bx, by, bz)
            wx, wy, wz = wx + c[0] - ax, wy + c[1] - ay, wz + c[2] - az  # from f's first corner
            height = wx * m0 + wy * m1 + wz * m2
            wx, wy, wz = wx - height * m0, wy - height * m1, wz - height * m2  # onto f's plane
            covered = False
            for slot in range(first, last):
                g = cell_items[slot]
                if g >= n_faces:
                    continue
                if 1.0 - abs(normals[g, 0] * m0 + normals[g, 1] * m1 + normals[g, 2] * m2) > COPLANAR_COSINE_TOL:
                    continue
                i0, i1, i2 = faces[g, 0], faces[g, 1], faces[g, 2]
                ox, oy, oz = vertices[i0, 0] - ax, vertices[i0, 1] - ay, vertices[i0, 2] - az
                if abs(ox * m0 + oy * m1 + oz * m2) > COPLANAR_OFFSET * reach:
                    continue
                if _in_triangle(wx - ox, wy - oy, wz - oz, vertices[i1, 0] - vertices[i0, 0],
                                vertices[i1, 1] - vertices[i0, 1], vertices[i1, 2] - vertices[i0, 2],
                                vertices[i2, 0] - vertices[i0, 0], vertices[i2, 1] - vertices[i0, 1],
                                vertices[i2, 2] - vertices[i0, 2]):  # fmt: skip
                    covered = True
                    break
            if not covered:
                return False
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _in_triangle(wx, wy, wz, e0x, e0y, e0z, e1x, e1y, e1z):
    """Whether the point w (in the triangle's plane, from its first corner) lies in the
    triangle of edges e0, e1 from that corner (barycentric, within FACE_TOLERANCE)."""
    d00 = e0x * e0x + e0y * e0y + e0z * e0z
    d01 = e0x * e1x + e0y * e1y + e0z * e1z
    d11 = e1x * e1x + e1y * e1y + e1z * e1z
    d20 = wx * e0x + wy * e0y + wz * e0z
    d21 = wx * e1x + wy * e1y + wz * e1z
    denom = d00 * d11 - d01 * d01
    beta = (d11 * d20 - d01 * d21) / denom
    gamma = (d00 * d21 - d01 * d20) / denom
    return beta >= -FACE_TOLERANCE and gamma >= -FACE_TOLERANCE and beta + gamma <= 1.0 + FACE_TOLERANCE


@njit(cache=True, error_model="numpy", inline="always")
def face_contact(c, q, s, reach, vertices, i0, i1, i2, normals, f, out, cache):
    """Face f, corners vertices[i0], [i1], [i2], unit normal normals[f] (either side).
    Fills out (13,) as detect.plane_contact (overlap, normal particle -> wall, contact
    point, deepest point, its projection on the wall) when touching; returns True then.
    ``cache`` (8,) holds the last support point computed for this particle (direction,
    offset, h, and cache[7] > 0 when set): the coplanar faces of a flat surface reuse it."""
    # (scalars, not array views: a view's reference counting costs more than the test)
    ax, ay, az = vertices[i0, 0], vertices[i0, 1], vertices[i0, 2]
    n0, n1, n2 = normals[f, 0], normals[f, 1], normals[f, 2]
    side = (c[0] - ax) * n0 + (c[1] - ay) * n1 + (c[2] - az) * n2
    sign = 1.0 if side >= 0.0 else -1.0
    dist = sign * side
    if dist > reach:
        return False
    bx, by, bz = vertices[i1, 0], vertices[i1, 1], vertices[i1, 2]
    dx, dy, dz = vertices[i2, 0], vertices[i2, 1], vertices[i2, 2]
    if point_triangle_sq(c[0], c[1], c[2], ax, ay, az, bx, by, bz, dx, dy, dz) > reach * reach:
        return False
    mx, my, mz = sign * n0, sign * n1, sign * n2
    if cache[7] > 0.0 and abs(mx - cache[0]) + abs(my - cache[1]) + abs(mz - cache[2]) < SAME_NORMAL_TOL:
        px, py, pz, h = cache[3], cache[4], cache[5], cache[6]
    else:
        px, py, pz, h = support_world(q, s, -mx, -my, -mz)
        cache[0], cache[1], cache[2], cache[3], cache[4], cache[5], cache[6], cache[7] = mx, my, mz, px, py, pz, h, 1.0
    overlap = h - dist
    if overlap <= 0.0 or dist < 0.5 * h:
        # (a centre this near the plane is beside the face, round its edge, not on it: the edges answer)
        return False
    # the deepest point moved onto the plane, in the triangle?
    wx, wy, wz = c[0] + px + overlap * mx - ax, c[1] + py + overlap * my - ay, c[2] + pz + overlap * mz - az
    if not _in_triangle(wx, wy, wz, bx - ax, by - ay, bz - az, dx - ax, dy - ay, dz - az):
        return False
    # the deepest point P = c + p, and P + overlap m on the wall
    fill_record(out, overlap, -mx, -my, -mz, c, px, py, pz, px + overlap * mx, py + overlap * my, pz + overlap * mz)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _arc_value(c, q, s, a, m0, t, phi):
    """g(m) = h(-m) - (c - A).m at m = cos(phi) m0 + sin(phi) t, with the support offset."""
    cp, sp = math.cos(phi), math.sin(phi)
    mx, my, mz = cp * m0[0] + sp * t[0], cp * m0[1] + sp * t[1], cp * m0[2] + sp * t[2]
    px, py, pz, h = support_world(q, s, -mx, -my, -mz)
    return h - (c[0] - a[0]) * mx - (c[1] - a[1]) * my - (c[2] - a[2]) * mz, px, py, pz, mx, my, mz


@njit(cache=True, error_model="numpy")
def _golden_min(c, q, s, a, m0, t, lo, hi):
    """Golden-section search for the least g on [lo, hi] (rad); returns (value, angle)."""
    golden = 0.5 * (math.sqrt(5.0) - 1.0)
    u, v = hi - golden * (hi - lo), lo + golden * (hi - lo)
    fu, fv = _arc_value(c, q, s, a, m0, t, u)[0], _arc_value(c, q, s, a, m0, t, v)[0]
    while hi - lo > EDGE_ANGLE_TOL:
        if fu <= fv:
            hi, v, fv = v, u, fu
            u = hi - golden * (hi - lo)
            fu = _arc_value(c, q, s, a, m0, t, u)[0]
        else:
            lo, u, fu = u, v, fv
            v = lo + golden * (hi - lo)
            fv = _arc_value(c, q, s, a, m0, t, v)[0]
    mid = 0.5 * (lo + hi)
    return _arc_value(c, q, s, a, m0, t, mid)[0], mid


@njit(cache=True, error_model="numpy", inline="always")
def _row(array, i):
    return array[i, 0], array[i, 1], array[i, 2]


@njit(cache=True, error_model="numpy")
def edge_contact(c, q, s, reach, vertices, normals, ia, ib, f1, io1, f2, io2, rim, out):
    """Edge a-b (vertices[ia], [ib]) of face f1 (far vertex vertices[io1]) and, unless
    ``rim``, of face f2 (far vertex vertices[io2]). Fills out as face_contact when the edge is convex
    seen from the particle and its wedge's least depth lies inside the arc, over the
    segment; returns True then."""
    a, b, o1, n1 = _row(vertices, ia), _row(vertices, ib), _row(vertices, io1), _row(normals, f1)
    o2, n2 = _row(vertices, io2), _row(normals, f2)
    ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(ex * ex + ey * ey + ez * ez)
    ex, ey, ez = ex / length, ey / length, ez / length
    cx, cy, cz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    along = min(max(cx * ex + cy * ey + cz * ez, 0.0), length)
    rx, ry, rz = cx - along * ex, cy - along * ey, cz - along * ez
    if rx * rx + ry * ry + rz * rz > reach * reach:
        return False
    if rim:  # convex from either side: the particle's side, and the face's outward direction in its plane
        s1 = 1.0 if cx * n1[0] + cy * n1[1] + cz * n1[2] >= 0.0 else -1.0
        m0 = (s1 * n1[0], s1 * n1[1], s1 * n1[2])
        ox, oy, oz = a[0] - o1[0], a[1] - o1[1], a[2] - o1[2]
        k = ox * ex + oy * ey + oz * ez
        ox, oy, oz = ox - k * ex, oy - k * ey, oz - k * ez
        norm = math.sqrt(ox * ox + oy * oy + oz * oz)
        m1 = (ox / norm, oy / norm, oz / norm)
    else:
        # the side from which the edge is convex: each face's far vertex behind the other face's plane
        k1 = (o2[0] - a[0]) * n1[0] + (o2[1] - a[1]) * n1[1] + (o2[2] - a[2]) * n1[2]
        k2 = (o1[0] - a[0]) * n2[0] + (o1[1] - a[1]) * n2[1] + (o1[2] - a[2]) * n2[2]
        if abs(k1) < FLAT_EDGE_TOL * length or abs(k2) < FLAT_EDGE_TOL * length:
            return False  # (flat)
        s1, s2 = (-1.0 if k1 > 0.0 else 1.0), (-1.0 if k2 > 0.0 else 1.0)
        m0 = (s1 * n1[0], s1 * n1[1], s1 * n1[2])
        m1 = (s2 * n2[0], s2 * n2[1], s2 * n2[2])
        if cx * m0[0] + cy * m0[1] + cz * m0[2] < 0.0 and cx * m1[0] + cy * m1[1] + cz * m1[2] < 0.0:
            return False  # the centre is behind both faces: on the concave side, where the faces answer
    cosine = m1[0] * m0[0] + m1[1] * m0[1] + m1[2] * m0[2]
    tx, ty, tz = m1[0] - cosine * m0[0], m1[1] - cosine * m0[1], m1[2] - cosine * m0[2]
    tn = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tn < FLAT_EDGE_TOL:
        return False
    t = (tx / tn, ty / tn, tz / tn)
    arc = math.atan2(tn, cosine)
    step = arc / (EDGE_SAMPLES - 1)
    values = np.empty(EDGE_SAMPLES)
    for k in range(EDGE_SAMPLES):
        values[k] = _arc_value(c, q, s, a, m0, t, k * step)[0]
    first, second = -1, -1  # the two least sampled local minima
    for k in range(EDGE_SAMPLES):
        left = values[k - 1] if k > 0 else 1e300
        right = values[k + 1] if k < EDGE_SAMPLES - 1 else 1e300
        if values[k] <= left and values[k] <= right:
            if first < 0 or values[k] < values[first]:
                first, second = k, first
            elif second < 0 or values[k] < values[second]:
                second = k
    best, phi = 1e300, 0.0
    for k in (first, second):
        if k < 0:
            continue
        value, at = _golden_min(c, q, s, a, m0, t, max(k - 1, 0) * step, min(k + 1, EDGE_SAMPLES - 1) * step)
        if value < best:
            best, phi = value, at
    overlap, px, py, pz, mx, my, mz = _arc_value(c, q, s, a, m0, t, phi)
    if overlap <= 0.0:
        return False
    # the least must lie inside the arc: the deepest point over the edge line, and over the segment
    dpx, dpy, dpz = cx + px, cy + py, cz + pz
    sp, cp = math.sin(phi), math.cos(phi)
    level = dpx * (cp * t[0] - sp * m0[0]) + dpy * (cp * t[1] - sp * m0[1]) + dpz * (cp * t[2] - sp * m0[2])
    if abs(level) > EDGE_LEVEL_TOL * reach:
        return False
    along = dpx * ex + dpy * ey + dpz * ez
    if along < -FACE_TOLERANCE * length or along > (1.0 + FACE_TOLERANCE) * length:
        return False
    # the deepest point P = c + p, and P + overlap m on the wall
    fill_record(out, overlap, -mx, -my, -mz, c, px, py, pz, px + overlap * mx, py + overlap * my, pz + overlap * mz)
    return True


@njit(cache=True, error_model="numpy")
def vertex_contact(c, q, s, reach, vertices, iv, neighbours, first, last, scratch, obb_axes, out):
    """Vertex v = vertices[iv] (its neighbours' rows: neighbours[first:last]). Fills
    out as face_contact when v lies inside the particle and the normal lies in v's
    normal cone; returns True then."""
    v = _row(vertices, iv)
    dx, dy, dz = v[0] - c[0], v[1] - c[1], v[2] - c[2]
    if dx * dx + dy * dy + dz * dz > reach * reach:
        return False
    bx, by, bz = rotate_inverse_scalar(q[0], q[1], q[2], q[3], dx, dy, dz)
    if inside_outside_scalar(bx, by, bz, s[0], s[1], s[2], s[3], s[4]) >= 1.0:
        return False
    eps = POINT_RADIUS * min(s[0], s[1], s[2])
    warm = np.zeros(3)
    status = superquadric_pair(c, q, s, reach, v, (1.0, 0.0, 0.0, 0.0), (eps, eps, eps, 2.0, 2.0),
                               eps, warm, WARM_NONE, obb_axes, scratch)[0]  # fmt: skip
    if status != TOUCHING:
        return False
    overlap = scratch[0] - eps
    nx, ny, nz = scratch[1], scratch[2], scratch[3]  # particle -> vertex; the wall's normal is -n
    if overlap <= 0.0:
        return False
    for k in range(first, last):
        w = neighbours[k]
        wx, wy, wz = vertices[w, 0] - v[0], vertices[w, 1] - v[1], vertices[w, 2] - v[2]
        if -(wx * nx + wy * ny + wz * nz) > CONE_TOLERANCE * math.sqrt(wx * wx + wy * wy + wz * wz):
            return False
    # the particle's deepest point is v + overlap n, the wall's v
    fill_record(out, overlap, nx, ny, nz, c, v[0] + overlap * nx - c[0], v[1] + overlap * ny - c[1],
          v[2] + overlap * nz - c[2], v[0] - c[0], v[1] - c[1], v[2] - c[2])  # fmt: skip
    return True


@njit(cache=True, error_model="numpy")
def _adjacent(kind_a, ids_a, kind_b, ids_b, faces):
    """Whether candidate b (an edge or a vertex) is a convex feature of candidate a's
    (a face, or an edge): its own edge or vertex. ids: a face's (face), an edge's (vertex,
    vertex, face, face), a vertex's (vertex)."""
    if kind_a == KIND_FACE:
        f = ids_a[0]
        if kind_b == KIND_EDGE:
            return ids_b[2] == f or ids_b[3] == f
        return faces[f, 0] == ids_b[0] or faces[f, 1] == ids_b[0] or faces[f, 2] == ids_b[0]
    return kind_a == KIND_EDGE and kind_b == KIND_VERTEX and (ids_a[0] == ids_b[0] or ids_a[1] == ids_b[0])


@njit(cache=True, error_model="numpy")
def merge_candidates(count, records, kinds, ids, faces, merge_cos, keep):
    """Mark in ``keep`` the candidate contacts (records[:count], 7 columns as face_contact's
    out) that remain after dropping the faces and edges whose convex edge or vertex is in
    contact and merging those of normals within acos(merge_cos) into the deepest."""
    for k in range(count):
        keep[k] = True
    for k in range(count):
        for j in range(count):
            if j != k and kinds[j] > kinds[k] and _adjacent(kinds[k], ids[k], kinds[j], ids[j], faces):
                keep[k] = False
                break
    for k in range(count):  # deepest first: a contact yields to a deeper one of a near normal
        if not keep[k]:
            continue
        for j in range(count):
            if j == k or not keep[j]:
                continue
            cosine = records[k, 1] * records[j, 1] + records[k, 2] * records[j, 2] + records[k, 3] * records[j, 3]
            if cosine >= merge_cos and (records[j, 0] > records[k, 0] or (records[j, 0] == records[k, 0] and j < k)):
                keep[k] = False
                break


@njit(cache=True, error_model="numpy")
def detect_mesh(n, x, q, semi_axes, blockiness, vertices, normals, faces, edges, edge_faces, edge_opposite,
                corner_ids, neighbour_start, neighbour_list, grid_lo, cell_size, dims, table, table_cells, cell_start,
                cell_items, rest_rotation, rest_centre, origin, merge_cos, faces_as_patches, wall, rows, walls,
                records, start):  # fmt: skip
    """Rows 0..n-1 against one mesh, appending contacts after the first ``start`` of
    rows/walls/records (as detect_planes; wall index ``wall``). ``vertices`` and
    ``normals`` are world-frame now; the features are binned in the mesh's frame at t = 0,
    where a particle's centre x is origin + R^T (x - rest_centre) (R = rest_rotation);
    ``table``/``table_cells`` the hash table of the occupied cells (sqdem.mesh.MeshWall.bins),
    cell_start[k]..cell_start[k + 1] the entries of cell number k, cell_items their
    feature codes: face f < n_faces, then active edges, then the corner
    vertices (corner_ids). A record's WALL_RECORD_SURFACE column: PLANE_WALL for a face
    contact the patch model takes as a plane's (faces_as_patches, flat_under_face), else
    NO_SURFACE. Returns the new total count."""
    cap = rows.shape[0]
    n_faces, n_edges = faces.shape[0], edges.shape[0]
    cand = np.empty((MAX_CANDIDATES, 7))
    kinds = np.empty(MAX_CANDIDATES, dtype=np.int64)
    ids = np.empty((MAX_CANDIDATES, 4), dtype=np.int64)
    keep = np.empty(MAX_CANDIDATES, dtype=np.bool_)
    out = np.empty(13)
    scratch = np.empty(13)
    obb_axes = np.empty((15, 4))
    cache = np.empty(8)
    total = start
    for i in range(n):
        wx, wy, wz = x[i, 0] - rest_centre[0], x[i, 1] - rest_centre[1], x[i, 2] - rest_centre[2]
        cell = 0
        inside = True
        for ax in range(3):
            x0 = origin[ax] + rest_rotation[0, ax] * wx + rest_rotation[1, ax] * wy + rest_rotation[2, ax] * wz
            k = int(math.floor((x0 - grid_lo[ax]) / cell_size))
            if k < 0 or k >= dims[ax]:
                inside = False
                break
            cell = cell * dims[ax] + k
        if not inside:
            continue
        probe = table_slot(cell, table.shape[0])  # (the occupied cells' hash table, linear probing)
        while table[probe] != cell and table[probe] != -1:
            probe = (probe + 1) & (table.shape[0] - 1)
        if table[probe] == -1:
            continue
        slot_of_cell = table_cells[probe]
        c = (x[i, 0], x[i, 1], x[i, 2])
        qi = (q[i, 0], q[i, 1], q[i, 2], q[i, 3])
        s = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
        reach = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
        count = 0
        cache[7] = 0.0
        for slot in range(cell_start[slot_of_cell], cell_start[slot_of_cell + 1]):
            code = cell_items[slot]
            hit = False
            if code < n_faces:
                hit = face_contact(c, qi, s, reach, vertices, faces[code, 0], faces[code, 1], faces[code, 2], normals,
                                   code, out, cache)  # fmt: skip
                kind = KIND_FACE
                id0, id1, id2, id3 = code, -1, -1, -1
            elif code < n_faces + n_edges:
                e = code - n_faces
                f1, f2 = edge_faces[e, 0], edge_faces[e, 1]
                rim = f2 < 0
                hit = edge_contact(c, qi, s, reach, vertices, normals, edges[e, 0], edges[e, 1], f1,
                                   edge_opposite[e, 0], f1 if rim else f2, edge_opposite[e, 0 if rim else 1], rim,
                                   out)  # fmt: skip
                kind = KIND_EDGE
                id0, id1, id2, id3 = edges[e, 0], edges[e, 1], f1, f2
            else:
                vtx = corner_ids[code - n_faces - n_edges]
                hit = vertex_contact(c, qi, s, reach, vertices, vtx, neighbour_list, neighbour_start[vtx],
                                     neighbour_start[vtx + 1], scratch, obb_axes, out)  # fmt: skip
                kind = KIND_VERTEX
                id0, id1, id2, id3 = vtx, -1, -1, -1
            if not hit:
                continue
            slot_k = count
            if count == MAX_CANDIDATES:  # full (never seen): replace the shallowest if this one is deeper
                slot_k = 0
                for j in range(1, MAX_CANDIDATES):
                    if cand[j, 0] < cand[slot_k, 0]:
                        slot_k = j
                if cand[slot_k, 0] >= out[0]:
                    continue
            else:
                count += 1
            for col in range(7):
                cand[slot_k, col] = out[col]
            kinds[slot_k] = kind
            ids[slot_k, 0], ids[slot_k, 1], ids[slot_k, 2], ids[slot_k, 3] = id0, id1, id2, id3
        if count == 0:
            continue
        merge_candidates(count, cand, kinds, ids, faces, merge_cos, keep)
        for k in range(count):
            if keep[k]:
                if total < cap:
                    rows[total], walls[total] = i, wall
                    for col in range(7):
                        records[total, col] = cand[k, col]
                    flat = faces_as_patches and kinds[k] == KIND_FACE and flat_under_face(
                        c, qi, s, reach, cand[k, 1], cand[k, 2], cand[k, 3], ids[k, 0], vertices, normals, faces,
                        n_faces, cell_items, cell_start[slot_of_cell], cell_start[slot_of_cell + 1])  # fmt: skip
                    records[total, WALL_RECORD_SURFACE] = PLANE_WALL if flat else NO_SURFACE
                total += 1
    return total
