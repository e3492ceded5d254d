"""Triangle-mesh walls against independent references: a plane made of many triangles
against the plane wall (contact by contact, and whole runs of a block sliding across
triangle edges); a closed box mesh against a brute-force penetration depth (a fine
surface mesh of the particle and a search over directions); a ball on a convex edge and
a vertex against closed forms; moving meshes against moving plane walls; STL reading and
validation; checkpoints and output."""

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from sqdem import Material, Simulation, Superquadric
from sqdem.contact.narrow import TOUCHING
from sqdem.contact.support import support_world
from sqdem.rotation import axis_angle_to_quat, random_quaternions, rotation_matrix
from sqdem.walls import triangle
from sqdem.walls.common import WALL_RECORD_SURFACE, WALL_RECORD_WIDTH
from sqdem.walls.mesh import MeshWall
from sqdem.walls.plane import plane_contact

EXAMPLES_DIR = Path(__file__).parents[1] / "examples"
SHAPES = [((0.003, 0.002, 0.0015), (2.0, 2.0)), ((0.002, 0.002, 0.002), (6.0, 6.0)),
          ((0.003, 0.0015, 0.0015), (8.0, 3.0)), ((0.002, 0.002, 0.002), (2.0, 2.0))]  # fmt: skip


def _rot_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def tilted_grid(n, half, tilt, jitter=0.3, seed=0):
    """A square of side 2 half (m) made of 2 n^2 triangles with in-plane jittered interior
    vertices, tilted by ``tilt`` (rad) about y; returns (vertices, faces, unit normal)."""
    rng = np.random.default_rng(seed)
    u = np.linspace(-half, half, n + 1)
    uu, vv = np.meshgrid(u, u, indexing="ij")
    step = 2 * half / n
    uu[1:-1, 1:-1] += jitter * step * rng.uniform(-1, 1, (n - 1, n - 1))
    vv[1:-1, 1:-1] += jitter * step * rng.uniform(-1, 1, (n - 1, n - 1))
    rot = _rot_y(tilt)
    vertices = np.column_stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)]) @ rot.T
    faces = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            b = a + n + 1
            faces += [[a, b, b + 1], [a, b + 1, a + 1]] if (i + j) % 2 else [[a, b, a + 1], [b, b + 1, a + 1]]
    return vertices, np.array(faces), rot @ np.array([0.0, 0.0, 1.0])


def box_mesh(half, rot, centre):
    """A closed box (12 triangles) of half-sides ``half``, turned by ``rot``, at ``centre``."""
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * half
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6],
             [0, 6, 4], [1, 5, 7], [1, 7, 3]]  # fmt: skip
    return corners @ rot.T + centre, np.array(faces)


def detect(mesh, x, q, shape, merge_angle=20.0):
    """The contacts of particles (x (n, 3), q (n, 4), one shape) with a static mesh."""
    n = len(x)
    semi = np.tile(shape[0], (n, 1))
    blk = np.tile(shape[1], (n, 1))
    bins = mesh.bins(float(np.linalg.norm(shape[0])))
    cap = 8 * n + 8
    rows, walls = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64)
    records = np.empty((cap, WALL_RECORD_WIDTH))
    count = triangle.detect_mesh(n, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(q, dtype=float), semi,
                                 blk, mesh.vertices, mesh.normals, mesh.faces, mesh.edges, mesh.edge_faces,
                                 mesh.edge_opposite, mesh.corners, mesh.neighbour_start, mesh.neighbour_list, *bins,
                                 np.eye(3), mesh.origin, mesh.origin,
                                 math.cos(math.radians(merge_angle)), False, 0, rows, walls, records, 0)  # fmt: skip
    return rows[:count], records[:count, :WALL_RECORD_SURFACE]  # (the contact: overlap, normal, point)


def support_h(q, shape, m):
    """h(-m) of the particle (about its centre) from the kernel's support function."""
    return support_world(tuple(q), (*shape[0], *shape[1]), -m[0], -m[1], -m[2])[3]


@pytest.mark.parametrize("shape", SHAPES, ids=[f"{s[0][0]}-{s[1][0]}-{s[1][1]}" for s in SHAPES])
def test_flat_triangulated_plane_gives_the_plane_walls_contact(shape):
    """Every particle near a tilted plane made of 200 jittered triangles gets exactly the
    plane wall's contact (overlap, normal, point), one contact each, wherever it lies
    relative to the triangle edges."""
    vertices, faces, normal = tilted_grid(10, 0.02, 0.3)
    mesh = MeshWall.make((vertices, faces), 0)
    assert mesh.report["feature_edges"] == mesh.report["rim_edges"] == 40  # interior edges are flat: no features
    rng = np.random.default_rng(1)
    n = 600
    q = random_quaternions(n, rng)
    x = np.column_stack([rng.uniform(-0.015, 0.015, (n, 2)), np.zeros(n)]) @ _rot_y(0.3).T
    heights = np.array([support_h(q[i], shape, normal) for i in range(n)])
    x += normal * (heights * rng.uniform(0.7, 1.05, n))[:, None]
    rows, records = detect(mesh, x, q, shape)
    assert len(set(rows.tolist())) == len(rows)  # no double counting
    out = np.empty(13)
    expected = {}
    for i in range(n):
        if plane_contact(tuple(x[i]), tuple(q[i]), (*shape[0], *shape[1]), 0.0, 0.0, 0.0, *normal, out) == TOUCHING:
            expected[i] = out[:7].copy()
    assert set(rows.tolist()) == set(expected)
    assert len(expected) > 0.5 * n
    for i, rec in zip(rows, records, strict=True):
        np.testing.assert_allclose(rec, expected[i], rtol=0, atol=1e-12 * max(shape[0]))


def _fibonacci(n):
    k = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * k / n), math.pi * (1 + 5**0.5) * k
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])


def brute_force_depth(shape, q, x, corners):
    """Penetration depth of the particle into the convex box (min over directions m of the
    overlap of their extents along m), from a fine surface mesh of the particle and a
    search over directions: 4000 spread directions, then shrinking local grids from five
    of the best."""
    vertices, _ = Superquadric(*shape).mesh(48)
    points = x + vertices @ rotation_matrix(q[None])[0].T

    def depth(m):
        return (corners @ m.T).max(axis=0) - (points @ m.T).min(axis=0)

    directions = _fibonacci(4000)
    values = depth(directions)
    result, result_at = np.inf, None
    for seed in np.argsort(values)[:40:8]:  # refine from several of the best directions
        best, value = directions[seed], values[seed]
        step = 0.08
        for _ in range(30):
            t1 = np.cross(best, [1.0, 0.0, 0.0] if abs(best[0]) < 0.9 else [0.0, 1.0, 0.0])
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(best, t1)
            a, b = np.meshgrid(np.linspace(-step, step, 7), np.linspace(-step, step, 7))
            trial = best + a.ravel()[:, None] * t1 + b.ravel()[:, None] * t2
            trial /= np.linalg.norm(trial, axis=1)[:, None]
            d = depth(trial)
            if d.min() < value:
                value, best = d.min(), trial[np.argmin(d)]
            else:
                step *= 0.6
        if value < result:
            result, result_at = value, best
    return result, result_at


@pytest.mark.parametrize(
    "shape",
    # the brute force costs 10-20 s a shape: the e = 8 x 3 shape in the default suite, the others with
    # -m long (outside CI's budget since the patch model's and the protocols' tests came in)
    [s if s[1] == (8.0, 3.0) else pytest.param(s, marks=pytest.mark.long) for s in SHAPES],
    ids=[f"{s[0][0]}-{s[1][0]}-{s[1][1]}" for s in SHAPES],
)
def test_closed_box_gives_the_brute_force_penetration_depth(shape):
    """Particles touching a closed, turned box mesh at its faces, edges and corners: one
    contact each (no double counting at the edges and corners), whose overlap is the
    brute-force penetration depth of the particle into the box and whose normal is its
    direction."""
    rot = rotation_matrix(axis_angle_to_quat([1.0, 2.0, 3.0], 0.7)[None])[0]
    half, centre = np.array([0.006, 0.004, 0.005]), np.array([0.001, -0.002, 0.003])
    vertices, faces = box_mesh(half, rot, centre)
    mesh = MeshWall.make((vertices, faces), 0)
    assert mesh.report["feature_edges"] == 12 and mesh.report["corner_vertices"] == 8
    rng = np.random.default_rng(3)
    size = max(shape[0])
    checked, at_features = 0, 0
    for _ in range(30):
        q = random_quaternions(1, rng)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        on_surface = np.clip(d * 0.02, -half, half)  # face, edge or corner regions, by chance
        out = rot @ d  # (placed about a small overlap along d)
        x = centre + rot @ on_surface + out * (support_h(q[0], shape, out) - rng.uniform(0.0, 0.3) * min(shape[0]))
        reference, direction = brute_force_depth(shape, q[0], x, vertices)
        if not 0.01 * size < reference < 0.5 * min(shape[0]):
            continue
        rows, records = detect(mesh, x[None], q, shape)
        assert len(rows) == 1, (len(rows), records[:, 0], reference)
        assert records[0, 0] == pytest.approx(reference, abs=3e-3 * size)
        assert -records[0, 1:4] @ direction > 0.99
        checked += 1
        face_normal = np.abs(mesh.normals @ records[0, 1:4]).max() > 1 - 1e-9
        at_features += not face_normal
    assert checked >= 8 and at_features >= 2, (checked, at_features)


def test_ball_on_a_convex_edge_and_a_corner():
    """A ball over the ridge of two faces meeting at 120 degrees, and over a box's corner:
    overlap r - (distance to the edge line, or to the vertex), normal along that distance."""
    r = 0.002
    drop = -0.01 * math.tan(math.radians(30))
    ridge = np.array([[0.0, -0.01, 0.0], [0.0, 0.01, 0.0], [-0.01, -0.01, drop], [-0.01, 0.01, drop],
                      [0.01, -0.01, drop], [0.01, 0.01, drop]])  # fmt: skip
    faces = np.array([[0, 2, 1], [1, 2, 3], [0, 1, 4], [1, 5, 4]])
    mesh = MeshWall.make((ridge, faces), 0)
    shape = ((r, r, r), (2.0, 2.0))
    one = np.array([[1.0, 0.0, 0.0, 0.0]])
    for angle in np.radians([-25.0, -10.0, 0.0, 7.0, 25.0]):  # within the ridge's normal cone (+-30 degrees)
        c = (r - 2e-4) * np.array([math.sin(angle), 0.0, math.cos(angle)]) + [0.0, 0.003, 0.0]
        rows, records = detect(mesh, c[None], one, shape)
        assert len(rows) == 1
        assert records[0, 0] == pytest.approx(2e-4, abs=1e-12)
        # (the golden-section search finds the angle to ~sqrt(machine epsilon), the overlap to its square)
        np.testing.assert_allclose(-records[0, 1:4], [math.sin(angle), 0.0, math.cos(angle)], atol=1e-7)
    vertices, faces = box_mesh(np.array([0.01, 0.01, 0.01]), np.eye(3), np.zeros(3))
    box = MeshWall.make((vertices, faces), 0)
    direction = np.array([1.0, 1.2, 0.9]) / np.linalg.norm([1.0, 1.2, 0.9])
    c = np.array([0.01, 0.01, 0.01]) + (r - 3e-4) * direction
    rows, records = detect(box, c[None], one, shape)
    assert len(rows) == 1
    assert records[0, 0] == pytest.approx(3e-4, abs=1e-10)
    np.testing.assert_allclose(-records[0, 1:4], direction, atol=1e-7)


GLASS = Material(2500.0, 5e7, 0.3, 0.5, 0.25)


def _incline_run(use_mesh, steps=6000, tilt_error=0.0):
    """A rounded cube (e = 6) sliding down a 25 degree incline with friction 0.25 (tan 25 =
    0.47: it accelerates), over a plane wall or an 800-triangle jittered mesh of the same
    plane (triangles about 4 mm wide); returns the positions, velocities and normal wall forces every 200 steps."""
    tilt = math.radians(25.0)
    sim = Simulation(((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)), gravity=(0.0, 0.0, -9.81), dt=5e-6)
    vertices, faces, normal = tilted_grid(20, 0.04, tilt, jitter=0.35, seed=2)
    if use_mesh:
        sim.add_mesh((vertices, faces), GLASS)
    else:
        sim.add_wall((0.0, 0.0, 0.0), _rot_y(tilt_error) @ normal, GLASS)
    shape = Superquadric((0.002, 0.0015, 0.0012), (6.0, 6.0))
    q = axis_angle_to_quat([0.0, 1.0, 0.0], tilt)
    start = _rot_y(tilt) @ np.array([-0.025, 0.003, 0.0]) + normal * (0.0012 - 2e-6)
    downhill = _rot_y(tilt) @ np.array([1.0, 0.0, 0.0])
    sim.add_particles(shape, GLASS, [start], orientations=[q], velocities=[0.6 * downhill + [0.0, 0.15, 0.0]])
    out = []
    for _ in range(steps // 200):
        sim.run(200)
        st = sim.state()
        out.append(np.concatenate([st.positions[0], st.velocities[0], [sim.wall_contacts["force"].sum()]]))
    return np.array(out), sim


def test_block_sliding_across_triangle_edges_moves_as_on_the_plane_wall():
    """The sliding block crosses many triangle edges (the same force, no jumps, the
    tangential spring carried from triangle to triangle): its trajectory over a mesh
    equals its trajectory over the plane wall, within what a plane tilted by 1e-15 rad
    gives (the triangles' normals, from cross products, differ from the plane's by that
    much, and a blocky particle's support point on its flat face amplifies it)."""
    plane, _ = _incline_run(False)
    tilted, _ = _incline_run(False, tilt_error=1e-15)
    mesh, sim = _incline_run(True)
    travelled = np.linalg.norm(mesh[-1, :3] - mesh[0, :3])
    assert travelled > 0.015  # across 4 or more triangles (about 4 mm wide)
    scale = np.array([1e-3] * 3 + [1.0] * 3 + [1e-3])  # mm, m/s, mN
    envelope = np.abs(tilted - plane) / scale
    deviation = np.abs(mesh - plane) / scale
    assert deviation.max() <= max(10 * envelope.max(), 1e-9), (deviation.max(), envelope.max())
    assert sim.totals()["wall_contacts"] == 1


def _rolling_run(kind, steps=5000):
    """A ball rolling without slipping down a 20 degree incline (friction 0.8: static, the
    tangential spring holds it at every step), over a plane wall, a 800-triangle jittered
    mesh of it, or that mesh cut in two walls of alternate strips of triangles (its contact
    moves to another wall at every strip: a new contact, the spring lost); returns the
    velocity and angular velocity every 250 steps."""
    tilt = math.radians(20.0)
    rough = Material(2500.0, 5e7, 0.3, 0.5, 0.8)
    sim = Simulation(((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)), gravity=(0.0, 0.0, -9.81), dt=5e-6)
    vertices, faces, normal = tilted_grid(20, 0.04, tilt, jitter=0.35, seed=2)
    if kind == "plane":
        sim.add_wall((0.0, 0.0, 0.0), normal, rough)
    elif kind == "mesh":
        sim.add_mesh((vertices, faces), rough)
    else:
        strip = (np.arange(len(faces)) // 40) % 2 == 0  # 40 triangles per strip across the slope
        sim.add_mesh((vertices, faces[strip]), rough, merge_angle=5.0)
        sim.add_mesh((vertices, faces[~strip]), rough, merge_angle=5.0)
    start = _rot_y(tilt) @ np.array([-0.03, 0.002, 0.0]) + normal * (0.002 - 1e-6)
    v0 = 0.4 * (_rot_y(tilt) @ np.array([1.0, 0.0, 0.0]))  # rolling downhill from the start: w = n x v / r
    sim.add_particles(Superquadric.sphere(0.002), rough, [start], velocities=[v0],
                      angular_velocities=[np.cross(normal, v0) / 0.002])  # fmt: skip
    out = []
    for _ in range(steps // 250):
        sim.run(250)
        st = sim.state()
        out.append(np.concatenate([st.velocities[0], st.angular_velocities[0]]))
    return np.array(out), sim


def test_ball_rolls_across_triangles_as_on_the_plane_wall():
    """Rolling without slipping holds the contact's tangential spring all along: across
    the triangles of a mesh the ball rolls as on the plane wall (its history follows it
    from triangle to triangle), at the rolling acceleration 5/7 g sin(20 deg); where each
    strip of triangles is another wall (the history lost at every crossing) it does not."""
    plane, _ = _rolling_run("plane")
    mesh, sim = _rolling_run("mesh")
    split, _ = _rolling_run("split")
    t = 250 * 5e-6 * np.arange(1, len(plane) + 1)
    speed = np.linalg.norm(plane[:, :3], axis=1)
    slope = np.polyfit(t[4:], speed[4:], 1)[0]
    assert slope == pytest.approx(5 / 7 * 9.81 * math.sin(math.radians(20.0)), rel=0.02)
    assert np.linalg.norm(sim.state().positions[0] - plane_start_offset()) > 0.008  # across 2 triangles or more
    np.testing.assert_allclose(mesh, plane, rtol=0, atol=1e-9)
    assert np.abs(split - plane).max() > 1e-4


def plane_start_offset():
    return _rot_y(math.radians(20.0)) @ np.array([-0.03, 0.002, 0.0])


def test_moving_mesh_piston_pushes_as_a_moving_plane_wall():
    """A mesh plate translating at 0.2 m/s (and a mesh turning about an axis) push a ball
    exactly as the equivalent plane walls do: the wall velocity enters the contact."""
    results = []
    for use_mesh in (False, True):
        sim = Simulation(((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05)), gravity=(0.0, 0.0, 0.0), dt=5e-6)
        square = np.array([[-0.02, -0.02, 0.0], [0.02, -0.02, 0.0], [0.02, 0.02, 0.0], [-0.02, 0.02, 0.0]])
        faces = np.array([[0, 1, 2], [0, 2, 3]])
        if use_mesh:
            sim.add_mesh((square, faces), GLASS, offset=(0.0, 0.0, -0.005), velocity=(0.0, 0.0, 0.2))
            sim.add_mesh((square @ _rot_y(math.pi / 2).T, faces), GLASS, offset=(0.01, 0.0, 0.0),
                         angular_velocity=(0.0, 0.0, 3.0), origin=(0.01, -0.015, 0.0))  # fmt: skip
        else:
            sim.add_wall((0.0, 0.0, -0.005), (0.0, 0.0, 1.0), GLASS, velocity=(0.0, 0.0, 0.2))
            sim.add_wall((0.01, 0.0, 0.0), (-1.0, 0.0, 0.0), GLASS, angular_velocity=(0.0, 0.0, 3.0),
                         origin=(0.01, -0.015, 0.0))  # fmt: skip
        sim.add_particles(Superquadric((0.002, 0.0015, 0.001), (4.0, 3.0)), GLASS, [[0.007, 0.0, -0.003]])
        sim.run(3000)
        st = sim.state()
        results.append(np.concatenate([st.positions[0], st.velocities[0], st.angular_velocities[0]]))
    assert np.abs(results[0][3:6]).max() > 0.05  # it was pushed
    np.testing.assert_allclose(results[1], results[0], rtol=1e-9, atol=1e-12)


def test_stl_files_ascii_and_binary(tmp_path):
    """An STL written as ASCII and as binary (by trimesh) reads back as the same mesh, with
    scale and offset applied; a closed mesh has no rims."""
    import trimesh

    vertices, faces = box_mesh(np.array([1.0, 2.0, 3.0]), np.eye(3), np.zeros(3))
    tm = trimesh.Trimesh(vertices, faces, process=False)
    for encoding in ("ascii", "binary"):
        path = tmp_path / f"box_{encoding}.stl"
        path.write_bytes(trimesh.exchange.stl.export_stl_ascii(tm).encode() if encoding == "ascii"
                         else trimesh.exchange.stl.export_stl(tm))  # fmt: skip
        mesh = MeshWall.make(path, 0, scale=0.001, offset=(0.1, 0.0, 0.0))
        assert mesh.report["faces"] == 12 and mesh.report["vertices"] == 8 and mesh.report["rim_edges"] == 0
        np.testing.assert_allclose(mesh.vertices.min(axis=0), [0.099, -0.002, -0.003], atol=1e-12)
        np.testing.assert_allclose(mesh.vertices.max(axis=0), [0.101, 0.002, 0.003], atol=1e-12)


def test_bad_meshes_are_reported(tmp_path, caplog):
    with pytest.raises(ValueError, match="does not exist"):
        MeshWall.make(tmp_path / "missing.stl", 0)
    other = tmp_path / "box.obj"
    other.write_text("v 0 0 0\n")
    with pytest.raises(ValueError, match=r"must be an STL file"):
        MeshWall.make(other, 0)
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 this is not an stl file")
    with pytest.raises(ValueError, match="could not be read as STL|holds no triangles"):
        MeshWall.make(garbage, 0)
    with pytest.raises(ValueError, match="must lie in 0..2"):
        MeshWall.make((np.zeros((3, 3)), [[0, 1, 3]]), 0)
    with pytest.raises(ValueError, match=r"must be \(n, 3\)"):
        MeshWall.make((np.zeros((3, 2)), [[0, 1, 2]]), 0)
    with pytest.raises(ValueError, match="non-finite"):
        MeshWall.make(([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]]), 0)
    with pytest.raises(ValueError, match="scale = -1.0 is out of range"):
        MeshWall.make(([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), 0, scale=-1.0)
    with pytest.raises(ValueError, match="merge_angle = 95.0 is out of range"):
        MeshWall.make(([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]), 0, merge_angle=95.0)
    with pytest.raises(ValueError, match="no non-degenerate triangles"):
        MeshWall.make(([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]]), 0)
    # a degenerate (collinear) triangle and a duplicate are dropped, by name; an open mesh and a
    # non-manifold edge are reported
    square = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [0.5, 0.5, 1.0]]
    with caplog.at_level(logging.INFO, logger="sqdem"):
        mesh = MeshWall.make((square, [[0, 1, 2], [0, 2, 3], [0, 1, 4], [2, 0, 1], [0, 2, 5]]), 0)
    assert mesh.report["degenerate_dropped"] == 1 and mesh.report["duplicates_dropped"] == 1
    assert mesh.report["faces"] == 3 and mesh.report["non_manifold_edges"] == 1
    assert mesh.report["rim_edges"] == 6  # (the non-manifold edge, shared by 3, is a rim of each of its faces)
    text = caplog.text
    assert "dropped 1 degenerate triangles" in text and "faces 2" in text
    assert "dropped 1 duplicate triangles" in text and "non-manifold" in text and "open" in text


def test_bins_hold_only_the_features_near_each_cell():
    """The binned features of a cell lie within reach + half a cell diagonal of it, so a
    particle far from most of a large mesh tests only the few triangles near it; only the
    cells near the mesh are stored; and a floor 2 km wide under 2 mm particles (10^15
    cells of its bounding box) is binned within MAX_ENTRIES and still gives the plane's
    contacts."""
    vertices, faces, _ = tilted_grid(40, 0.2, 0.0, jitter=0.0)
    mesh = MeshWall.make((vertices, faces), 0)
    reach = 0.002
    lo, cell, dims, table, _, start, items = mesh.bins(reach)
    assert cell == reach and np.diff(start).max() <= 20  # of 3200 triangles (each 10 mm wide, cells 2 mm)
    assert mesh.report["faces"] == 3200
    box = MeshWall.make(box_mesh(np.array([0.1, 0.1, 0.1]), np.eye(3), np.zeros(3)), 0)
    _, _, dims, table, _, start, _ = box.bins(reach)
    occupied = np.count_nonzero(table >= 0)
    assert occupied == len(start) - 1 and occupied < 0.25 * np.prod(dims)  # hollow: 4-5 layers of cells at its faces
    vast, faces, normal = tilted_grid(4, 1000.0, 0.2, jitter=0.0)
    floor = MeshWall.make((vast, faces), 0)
    from sqdem.walls import mesh as mesh_module

    assert len(floor.bins(reach)[-1]) <= mesh_module.MAX_ENTRIES
    shape = ((0.002, 0.0015, 0.001), (4.0, 4.0))
    rng = np.random.default_rng(5)
    q = random_quaternions(50, rng)
    x = np.column_stack([rng.uniform(-900.0, 900.0, (50, 2)), np.zeros(50)]) @ _rot_y(0.2).T
    x += normal * np.array([0.9 * support_h(qi, shape, normal) for qi in q])[:, None]
    rows, records = detect(floor, x, q, shape)
    assert sorted(rows.tolist()) == list(range(50))
    out = np.empty(13)
    for i, rec in zip(rows, records, strict=True):
        assert plane_contact(tuple(x[i]), tuple(q[i]), (*shape[0], *shape[1]), 0.0, 0.0, 0.0, *normal, out) == TOUCHING
        np.testing.assert_allclose(rec, out[:7], rtol=0, atol=1e-9)


def test_mesh_checkpoint_and_output(tmp_path):
    """A case with an STL mesh runs, writes the mesh in walls.pvd and its loads in
    walls.csv, and continues from its checkpoint as the uninterrupted run does."""
    import trimesh

    from sqdem.io.case import load_case
    from sqdem.io.runner import Runner

    vertices, faces, _ = tilted_grid(4, 0.02, 0.0, jitter=0.0)
    (tmp_path / "floor.stl").write_bytes(trimesh.exchange.stl.export_stl(trimesh.Trimesh(vertices, faces)))
    case = tmp_path / "case.toml"
    case.write_text("""
[simulation]
dt = 1e-5
duration = 0.03
[domain]
box = [[-0.03, -0.03, -0.01], [0.03, 0.03, 0.03]]
[materials.glass]
density = 2500.0
youngs_modulus = 5e6
poisson_ratio = 0.3
restitution = 0.5
friction = 0.3
[templates.cube]
semi_axes = [0.001, 0.001, 0.001]
blockiness = [4.0, 4.0]
material = "glass"
[[insert]]
kind = "lattice"
templates = ["cube"]
spacing = 0.003
region = { shape = "box", lo = [-0.006, -0.006, 0.0011], hi = [0.006, 0.006, 0.004] }
[[meshes]]
file = "floor.stl"
material = "glass"
[output]
frame_every = 1000
thermo_every = 500
checkpoint_every = 1000
""")
    Runner(load_case(case), tmp_path / "out").run()
    walls_csv = (tmp_path / "out" / "walls.csv").read_text().splitlines()
    assert walls_csv[0].startswith("time,step,wall0_fx")
    assert float(walls_csv[-1].split(",")[4]) < 0  # the cubes press the floor down (fz on the wall)
    assert (tmp_path / "out" / "walls.pvd").exists()
    final = Simulation.from_checkpoint(sorted((tmp_path / "out" / "checkpoints").glob("checkpoint_*.npz"))[-1])
    assert isinstance(final.walls.walls[0], MeshWall) and final.walls.walls[0].report["faces"] == 32
    sim = Simulation.from_checkpoint(tmp_path / "out" / "checkpoints" / "checkpoint_000002000.npz")
    sim.run(1000)
    np.testing.assert_array_equal(sim.state().positions, final.state().positions)
    with pytest.raises(Exception, match=r"meshes\[0\]"):
        bad = case.read_text().replace('file = "floor.stl"', 'file = "nothing.stl"')
        (tmp_path / "bad.toml").write_text(bad)
        Simulation.from_case(tmp_path / "bad.toml")


def _drum_run(case, seed):
    """The drum example (cylinder wall or 96-facet mesh) with ``seed``: the free surface's
    slope (degrees: the highest particle in each of 8 bins across the middle 4 cm, a line
    fit) every 0.05 s from 0.65 s to 1 s, and the torque on the drum (N m) every 250
    steps; their means."""
    from sqdem.io.case import build, load_case

    loaded = load_case(case)
    loaded.data["simulation"]["seed"] = seed
    sim = build(loaded)
    slopes, torques = [], []
    sim.run(32500)
    for _ in range(8):
        for _ in range(10):  # (the torque fluctuates from step to step: its mean over the window)
            sim.run(250)
            torques.append(sim.wall_loads()[2, 5])
        x = sim.state().positions
        xs, ys = [], []
        for a in np.linspace(-0.02, 0.02, 9)[:-1]:
            inside = (x[:, 0] >= a) & (x[:, 0] < a + 0.005)
            if inside.any():
                top = np.argmax(np.where(inside, x[:, 1], -np.inf))
                xs.append(x[top, 0])
                ys.append(x[top, 1])
        slopes.append(math.degrees(math.atan(np.polyfit(xs, ys, 1)[0])))
    return np.mean(slopes), np.mean(torques)


@pytest.mark.long  # (4 drums of 1 s, 210 000 steps: 7 minutes alone on 2 cores; run by hand, outside CI)
def test_drum_with_a_mesh_repeats_the_cylinder_drum():
    """examples/drum_mesh.toml (a 96-facet STL drum turning at 2 rad/s) against
    examples/drum.toml (the cylinder wall), two seeds each, 1 s: the dynamic angle of
    repose of the two differs by no more than it differs between seeds of one (plus 1
    degree), and the torque on the drum agrees within 15%."""
    examples = EXAMPLES_DIR
    cylinder = [_drum_run(examples / "drum.toml", seed) for seed in (11, 12)]
    mesh = [_drum_run(examples / "drum_mesh.toml", seed) for seed in (11, 12)]
    spread = max(abs(cylinder[0][0] - cylinder[1][0]), abs(mesh[0][0] - mesh[1][0]))
    slope_cylinder, slope_mesh = np.mean([c[0] for c in cylinder]), np.mean([m[0] for m in mesh])
    assert 10.0 < slope_cylinder < 30.0
    assert abs(slope_mesh - slope_cylinder) <= spread + 1.0, (cylinder, mesh)
    torque_cylinder, torque_mesh = np.mean([c[1] for c in cylinder]), np.mean([m[1] for m in mesh])
    assert torque_cylinder < 0 and torque_mesh == pytest.approx(torque_cylinder, rel=0.15), (cylinder, mesh)
