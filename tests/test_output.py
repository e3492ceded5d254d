"""VTK output (read back with VTK's own readers), .pvd series, rendering and thermo plots."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import VTK_VERTEX
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLUnstructuredGridReader

from sqdem import Superquadric
from sqdem.io import plot, render
from sqdem.io.vtk import PvdSeries, centres_path, surfaces_path, write_frame

RES = 4
SPHERE = Superquadric.sphere(1.0e-3)
BLOCKY = Superquadric((1.5e-3, 1.0e-3, 0.7e-3), (4.0, 4.0))


def make_frame(rng, shapes=(SPHERE, BLOCKY, BLOCKY, SPHERE, BLOCKY)):
    n = len(shapes)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return {
        "ids": np.arange(n, dtype=np.int64) * 7 + 3,
        "types": np.array([0 if s is SPHERE else 1 for s in shapes], dtype=np.int32),
        "positions": rng.uniform(-0.01, 0.01, (n, 3)),
        "orientations": q,
        "velocities": rng.normal(size=(n, 3)),
        "angular_velocities": rng.normal(size=(n, 3)),
        "forces": rng.normal(size=(n, 3)),
        "semi_axes": np.array([s.semi_axes for s in shapes]),
        "blockiness": np.array([s.blockiness for s in shapes]),
    }, list(shapes)


def rotate(q, v):
    """v rotated by the unit quaternion q = (w, x, y, z): v + 2 u x (u x v + w v)."""
    w, u = q[0], q[1:]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def read_vtp(path):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def read_vtu(path):
    reader = vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def point_array(data, name):
    arr = data.GetPointData().GetArray(name)
    assert arr is not None, f"point field {name!r} missing"
    return vtk_to_numpy(arr)


def read_pvd_xml(path):
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


@pytest.fixture
def run_dir(tmp_path, rng):
    frame, shapes = make_frame(rng)
    series = write_frame(tmp_path, 0, 0.0, frame, resolution=RES)
    frame2 = dict(frame, positions=frame["positions"] + 1e-3, velocities=2.0 * frame["velocities"])
    write_frame(tmp_path, 10, 2.5e-4, frame2, series=series, resolution=RES)
    return tmp_path, frame2, shapes


def test_surfaces_vtp_geometry_and_fields(run_dir):
    out, frame, shapes = run_dir
    poly = read_vtp(surfaces_path(out, 10))
    meshes = [s.mesh(RES) for s in shapes]
    n_verts = [len(v) for v, _ in meshes]
    assert poly.GetNumberOfPoints() == sum(n_verts) == len(shapes) * (6 * RES**2 + 2)
    assert poly.GetNumberOfPolys() == sum(len(t) for _, t in meshes)
    conn = vtk_to_numpy(poly.GetPolys().GetConnectivityArray())
    offs = vtk_to_numpy(poly.GetPolys().GetOffsetsArray())
    assert np.all(np.diff(offs) == 3)  # all triangles
    assert conn.min() >= 0 and conn.max() == poly.GetNumberOfPoints() - 1

    expected_components = {
        "id": 1,
        "type": 1,
        "velocity": 3,
        "angular_velocity": 3,
        "force": 3,
        "shape": 3,
        "blockiness": 2,
        "speed": 1,
    }
    for name, comps in expected_components.items():
        arr = poly.GetPointData().GetArray(name)
        assert arr is not None, name
        assert arr.GetNumberOfComponents() == comps, name
        assert arr.GetNumberOfTuples() == poly.GetNumberOfPoints(), name
    assert vtk_to_numpy(poly.GetFieldData().GetArray("TimeValue"))[0] == 2.5e-4

    points = vtk_to_numpy(poly.GetPoints().GetData())
    ids = point_array(poly, "id")
    start = np.concatenate([[0], np.cumsum(n_verts)])
    for k, shape in enumerate(shapes):
        rows = slice(start[k], start[k + 1])
        assert np.all(ids[rows] == frame["ids"][k])
        assert np.all(point_array(poly, "type")[rows] == frame["types"][k])
        for name, key in (("velocity", "velocities"), ("force", "forces"), ("shape", "semi_axes")):
            np.testing.assert_array_equal(
                point_array(poly, name)[rows], np.broadcast_to(frame[key][k], (n_verts[k], 3))
            )
        np.testing.assert_allclose(point_array(poly, "speed")[rows], np.linalg.norm(frame["velocities"][k]), rtol=1e-12)
        # back to the body frame with the inverse rotation (conjugate quaternion): on the surface
        q_conj = frame["orientations"][k] * np.array([1.0, -1.0, -1.0, -1.0])
        body = rotate(q_conj, points[rows] - frame["positions"][k])
        np.testing.assert_allclose(shape.inside_outside(body), 1.0, atol=1e-6)
        # and it is the shape's own mesh, rotated and translated
        np.testing.assert_allclose(body, meshes[k][0], atol=1e-12)


def test_centres_vtu(run_dir):
    out, frame, _ = run_dir
    grid = read_vtu(centres_path(out, 10))
    n = len(frame["ids"])
    assert grid.GetNumberOfPoints() == n
    assert grid.GetNumberOfCells() == n
    assert all(grid.GetCellType(i) == VTK_VERTEX for i in range(n))
    np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()), frame["positions"])
    for name, key, comps in (
        ("id", "ids", 1),
        ("type", "types", 1),
        ("orientation", "orientations", 4),
        ("velocity", "velocities", 3),
        ("angular_velocity", "angular_velocities", 3),
        ("force", "forces", 3),
        ("shape", "semi_axes", 3),
        ("blockiness", "blockiness", 2),
    ):
        assert grid.GetPointData().GetArray(name).GetNumberOfComponents() == comps, name
        np.testing.assert_array_equal(point_array(grid, name), frame[key])


def test_pvd_series_and_atomic_writes(run_dir):
    out, _, _ = run_dir
    assert read_pvd_xml(out / "particles.pvd") == [
        (0.0, "vtk/particles_00000000.vtp"),
        (2.5e-4, "vtk/particles_00000010.vtp"),
    ]
    assert read_pvd_xml(out / "centres.pvd") == [
        (0.0, "vtk/centres_00000000.vtu"),
        (2.5e-4, "vtk/centres_00000010.vtu"),
    ]
    for _, f in read_pvd_xml(out / "particles.pvd") + read_pvd_xml(out / "centres.pvd"):
        assert (out / f).is_file()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_pvd_resume_truncation(run_dir, rng):
    out, frame, _ = run_dir
    series = PvdSeries(out / "particles.pvd", existing=True)
    assert len(series) == 2
    series.truncate_after(1e-4)
    assert read_pvd_xml(out / "particles.pvd") == [(0.0, "vtk/particles_00000000.vtp")]
    series.add(1.5e-4, out / "vtk" / "particles_00000006.vtp")  # absolute paths become relative
    assert read_pvd_xml(out / "particles.pvd")[-1] == (1.5e-4, "vtk/particles_00000006.vtp")
    # a resumed run without a series object re-reads the .pvd files and appends
    write_frame(out, 20, 5e-4, frame, resolution=RES)
    assert [t for t, _ in read_pvd_xml(out / "particles.pvd")] == [0.0, 1.5e-4, 5e-4]
    assert [t for t, _ in read_pvd_xml(out / "centres.pvd")] == [0.0, 2.5e-4, 5e-4]
    # writing at an earlier time supersedes the later entries
    write_frame(out, 5, 1e-4, frame, resolution=RES)
    assert read_pvd_xml(out / "centres.pvd") == [(0.0, "vtk/centres_00000000.vtu"), (1e-4, "vtk/centres_00000005.vtu")]
    # a fresh series replaces the old file on its first add
    fresh = PvdSeries(out / "centres.pvd")
    fresh.add(0.0, "vtk/centres_00000000.vtu")
    assert read_pvd_xml(out / "centres.pvd") == [(0.0, "vtk/centres_00000000.vtu")]
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_write_frame_checks_the_frame(tmp_path, rng):
    frame, _ = make_frame(rng)
    with pytest.raises(ValueError, match="forces"):
        write_frame(tmp_path, 0, 0.0, {k: v for k, v in frame.items() if k != "forces"})
    with pytest.raises(ValueError, match="velocities"):
        write_frame(tmp_path, 0, 0.0, dict(frame, velocities=frame["velocities"][:2]))


def test_empty_frame(tmp_path, rng):
    frame, _ = make_frame(rng)
    empty = {k: v[:0] for k, v in frame.items()}
    write_frame(tmp_path, 0, 0.0, empty)
    assert read_vtp(surfaces_path(tmp_path, 0)).GetNumberOfPoints() == 0
    assert read_vtu(centres_path(tmp_path, 0)).GetNumberOfCells() == 0


def check_png(path, size):
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB"), dtype=float)
    assert img.shape == (size[1], size[0], 3)
    assert img.std() > 10.0  # not a flat picture
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100  # shaded, coloured particles


def test_render_frame(run_dir, tmp_path):
    out, _, _ = run_dir
    png = render.render_frame(out, tmp_path / "latest.png", resolution=(320, 240))
    check_png(png, (320, 240))
    png = render.render_frame(out, tmp_path / "first.png", step=0, resolution=(300, 200))
    check_png(png, (300, 200))
    with pytest.raises(ValueError, match=r"step 7.*available steps: 0, 10"):
        render.render_frame(out, tmp_path / "x.png", step=7)
    with pytest.raises(ValueError, match="particles.pvd"):
        render.render_frame(tmp_path / "nowhere", tmp_path / "x.png")


def test_render_frame_falls_back_to_matplotlib(run_dir, tmp_path, monkeypatch):
    out, _, _ = run_dir
    monkeypatch.setattr(render, "_pyvista_window", lambda: (False, None))
    assert render.offscreen_backend() == "matplotlib"
    png = render.render_frame(out, tmp_path / "mpl.png", resolution=(320, 240))
    check_png(png, (320, 240))


THERMO = """time,step,particles,ke_translational,ke_rotational,contacts,max_overlap_ratio,fallbacks,lost,\
wall_s_per_step,rank_particles_min,rank_particles_max
0.0,0,100,1.0e-3,0.0,0,0.0,0,0,1.2e-3,100,100
1.0e-3,100,100,5.0e-4,1.0e-5,40,0.004,0,0,1.4e-3,100,100
2.0e-3,200,99,2.0e-4,2.0e-5,80,0.006,1,1,1.5e-3,99,99
"""


def test_plot_thermo(tmp_path):
    (tmp_path / "thermo.csv").write_text(THERMO)
    png = plot.plot_thermo(tmp_path, tmp_path / "thermo.png")
    check_png(png, (1000, 750))
    data = plot.read_thermo(tmp_path / "thermo.csv")
    assert set(data) == set(plot.THERMO_COLUMNS)
    np.testing.assert_array_equal(data["contacts"], [0, 40, 80])


def test_plot_thermo_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        plot.plot_thermo(tmp_path, tmp_path / "x.png")
    (tmp_path / "thermo.csv").write_text("")
    with pytest.raises(ValueError, match="empty"):
        plot.plot_thermo(tmp_path, tmp_path / "x.png")
    (tmp_path / "thermo.csv").write_text(THERMO.splitlines()[0] + "\n")
    with pytest.raises(ValueError, match="no data rows"):
        plot.plot_thermo(tmp_path, tmp_path / "x.png")
