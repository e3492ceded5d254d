"""VTK output for ParaView: particle surfaces (.vtp), particle centres (.vtu), .pvd time series.

Output folder layout (``DIR`` is the run's output folder)::

    DIR/particles.pvd          time series of the surfaces
    DIR/vtk/particles_{step:08d}.vtp
    DIR/centres.pvd            time series of the centres
    DIR/vtk/centres_{step:08d}.vtu
    DIR/thermo.csv             written elsewhere; see sqdem.io.plot

A *frame* is a dict of NumPy arrays with one row per particle (n rows each): ``ids`` (int64),
``types`` (int32 shape index), ``positions`` (n, 3; m, world frame), ``orientations`` (n, 4;
unit quaternions w, x, y, z, body -> world), ``velocities`` (n, 3; m/s, world),
``angular_velocities`` (n, 3; rad/s, world), ``forces`` (n, 3; N, world), ``semi_axes`` (n, 3; m)
and ``blockiness`` (n, 2). Any further key holding a numeric (n,) or (n, k) array is written
as an extra point field under its own name.

Files are written by VTK's XML writers (binary, appended, zlib) to a temporary name and then
renamed, so a reader never sees a half-written file. VTK is imported only when writing: the
``viz`` extra (``pip install 'sqdem[viz]'``) provides it.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..rotation import rotation_matrix
from ..shape import Superquadric
from .atomic import atomic_file, atomic_path

__all__ = [
    "CENTRES_PVD",
    "PARTICLES_PVD",
    "PvdSeries",
    "add_pieces",
    "VTK_SUBDIR",
    "centres_path",
    "open_series",
    "read_centres_vtu",
    "read_pvd",
    "surface_mesh",
    "surfaces_path",
    "write_centres_vtu",
    "write_frame",
    "write_surfaces_vtp",
]

VTK_SUBDIR = "vtk"
PARTICLES_PVD = "particles.pvd"
CENTRES_PVD = "centres.pvd"

_VIZ_HINT = "writing VTK output needs the viz extra: pip install 'sqdem[viz]'"

#: frame key -> (VTK field name, expected trailing shape)
_FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "ids": ("id", ()),
    "types": ("type", ()),
    "velocities": ("velocity", (3,)),
    "angular_velocities": ("angular_velocity", (3,)),
    "forces": ("force", (3,)),
    "semi_axes": ("shape", (3,)),
    "blockiness": ("blockiness", (2,)),
}
_GEOMETRY: dict[str, tuple[int, ...]] = {"positions": (3,), "orientations": (4,)}
_REQUIRED = (*_GEOMETRY, *_FIELDS)


def _piece(piece: int | None) -> str:
    return "" if piece is None else f"_p{int(piece):04d}"


def surfaces_path(out_dir: str | os.PathLike, step: int, piece: int | None = None) -> Path:
    """``DIR/vtk/particles_{step:08d}.vtp`` (``..._p{piece:04d}.vtp``: one MPI rank's piece)."""
    return Path(out_dir) / VTK_SUBDIR / f"particles_{int(step):08d}{_piece(piece)}.vtp"


def centres_path(out_dir: str | os.PathLike, step: int, piece: int | None = None) -> Path:
    """``DIR/vtk/centres_{step:08d}.vtu`` (``..._p{piece:04d}.vtu``: one MPI rank's piece)."""
    return Path(out_dir) / VTK_SUBDIR / f"centres_{int(step):08d}{_piece(piece)}.vtu"


# ---------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------
def _vtk():
    """The VTK modules used here, imported on first use."""
    try:
        from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkIOXML
        from vtkmodules.util import numpy_support
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_VIZ_HINT) from exc
    return vtkCommonCore, vtkCommonDataModel, vtkIOXML, numpy_support


def _check_frame(frame: Mapping[str, np.ndarray]) -> int:
    """Number of particles n; ValueError for a missing key or a wrongly shaped array."""
    missing = [k for k in _REQUIRED if k not in frame]
    if missing:
        raise ValueError(f"frame is missing {missing}; it needs {list(_REQUIRED)}")
    n = len(np.asarray(frame["positions"]))
    for key in _REQUIRED:
        tail = _GEOMETRY.get(key) or _FIELDS[key][1]
        shape = np.shape(frame[key])
        if shape != (n, *tail):
            raise ValueError(f"frame[{key!r}] has shape {shape}; expected {(n, *tail)}")
    return n


def _extra_fields(frame: Mapping[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """Numeric (n,) or (n, k) arrays under keys this module does not know."""
    extra = {}
    for key, value in frame.items():
        if key in _REQUIRED:
            continue
        arr = np.asarray(value)
        if arr.ndim in (1, 2) and len(arr) == n and (arr.dtype.kind in "iufb"):
            extra[key] = arr
    return extra


def _to_vtk_array(numpy_support, name: str, values: np.ndarray):
    arr = np.asarray(values)
    if arr.dtype.kind == "b":
        arr = arr.astype(np.uint8)
    elif arr.dtype.kind == "f":
        arr = arr.astype(np.float64, copy=False)
    arr = np.ascontiguousarray(arr)
    out = numpy_support.numpy_to_vtk(arr, deep=True)
    out.SetName(name)
    return out


def _set_point_fields(numpy_support, point_data, fields: dict[str, np.ndarray]) -> None:
    for name, values in fields.items():
        point_data.AddArray(_to_vtk_array(numpy_support, name, values))


def _set_field_data(numpy_support, dataset, time: float | None, step: int | None) -> None:
    fd = dataset.GetFieldData()
    if time is not None:
        fd.AddArray(_to_vtk_array(numpy_support, "TimeValue", np.array([float(time)])))
    if step is not None:
        fd.AddArray(_to_vtk_array(numpy_support, "step", np.array([int(step)], dtype=np.int64)))


def _points(vtkCommonCore, numpy_support, xyz: np.ndarray):
    pts = vtkCommonCore.vtkPoints()
    pts.SetData(numpy_support.numpy_to_vtk(np.ascontiguousarray(xyz, dtype=np.float64), deep=True))
    return pts


def _cell_array(vtkCommonDataModel, numpy_support, connectivity: np.ndarray, size: int):
    """A vtkCellArray of equally sized cells from flat connectivity (int64)."""
    n_cells = len(connectivity) // size if size else 0
    offsets = np.arange(0, (n_cells + 1) * size, size, dtype=np.int64)
    cells = vtkCommonDataModel.vtkCellArray()
    cells.SetData(
        numpy_support.numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_support.numpy_to_vtkIdTypeArray(np.ascontiguousarray(connectivity, dtype=np.int64), deep=True),
    )
    return cells


def _tmp_name(path: Path) -> Path:
    """``name.tmp.ext`` beside ``name.ext`` (VTK writers keep working with a valid extension)."""
    return path.with_name(f"{path.stem}.tmp{path.suffix}")


def _write_atomic(writer, dataset, path: str | os.PathLike) -> Path:
    path = Path(path)
    writer.SetInputData(dataset)
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()  # raw binary, not base64
    writer.SetCompressorTypeToZLib()
    writer.SetCompressionLevel(1)  # measured: 1.7x faster than the default 5, files 3% larger
    writer.SetHeaderTypeToUInt64()
    if dataset.GetNumberOfPoints() < 2**31 - 1:
        writer.SetIdTypeToInt32()  # connectivity as Int32: a third smaller files
    with atomic_path(path, _tmp_name(path)) as tmp:
        writer.SetFileName(str(tmp))
        if writer.Write() != 1:
            raise OSError(f"VTK could not write {tmp}")
    return path


@lru_cache(maxsize=256)
def _mesh(shape: Superquadric, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    verts, tris = shape.mesh(resolution)
    verts.setflags(write=False)
    tris = tris.astype(np.int64)
    tris.setflags(write=False)
    return verts, tris


def _common_fields(frame: Mapping[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    fields = {name: np.asarray(frame[key]) for key, (name, _) in _FIELDS.items()}
    fields["id"] = fields["id"].astype(np.int64, copy=False)
    fields["type"] = fields["type"].astype(np.int32, copy=False)
    fields["speed"] = np.linalg.norm(np.asarray(frame["velocities"], dtype=float), axis=1)
    fields.update(_extra_fields(frame, n))
    return fields


# ---------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------
def surface_mesh(frame: Mapping[str, np.ndarray], resolution: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame triangulation of every particle's surface.

    Returns (points (P, 3) m, triangles (T, 3) int64, counts (n,) vertices per particle). The
    points of particle i are the ``counts[i]`` rows after those of particles 0..i-1 (frame
    order); each distinct (semi_axes, blockiness) is meshed once.
    """
    n = _check_frame(frame)
    pos = np.asarray(frame["positions"], dtype=float)
    quat = np.asarray(frame["orientations"], dtype=float)
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    keys = np.concatenate([np.asarray(frame["semi_axes"], float), np.asarray(frame["blockiness"], float)], axis=1)
    unique, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.reshape(-1)
    meshes = [_mesh(Superquadric(tuple(k[:3]), tuple(k[3:])), int(resolution)) for k in unique]
    nv = np.array([len(m[0]) for m in meshes], dtype=np.int64)[group]
    nt = np.array([len(m[1]) for m in meshes], dtype=np.int64)[group]
    v_start = np.concatenate([[0], np.cumsum(nv)[:-1]])
    t_start = np.concatenate([[0], np.cumsum(nt)[:-1]])
    points = np.empty((int(nv.sum()), 3))
    triangles = np.empty((int(nt.sum()), 3), dtype=np.int64)
    rot = rotation_matrix(quat)
    for g, (verts, tris) in enumerate(meshes):
        idx = np.flatnonzero(group == g)
        world = np.einsum("mij,vj->mvi", rot[idx], verts) + pos[idx, None, :]  # (m, V, 3)
        rows = v_start[idx, None] + np.arange(len(verts))  # (m, V)
        points[rows.ravel()] = world.reshape(-1, 3)
        trows = t_start[idx, None] + np.arange(len(tris))  # (m, T)
        triangles[trows.ravel()] = (tris[None, :, :] + v_start[idx, None, None]).reshape(-1, 3)
    return points, triangles, nv


def write_surfaces_vtp(
    path: str | os.PathLike,
    frame: Mapping[str, np.ndarray],
    resolution: int = 6,
    *,
    time: float | None = None,
    step: int | None = None,
) -> Path:
    """Write the particles' superquadric surfaces as one triangulated polydata (.vtp).

    ``resolution`` is ``Superquadric.mesh``'s (6 r^2 + 2 vertices per particle). Point data,
    each particle's value repeated on its vertices: id, type, velocity (m/s), angular_velocity
    (rad/s), force (N), shape (semi-axes, m), blockiness, speed (|velocity|, m/s), plus any
    extra frame fields. ``time`` (s) and ``step`` go into the field data. Written atomically.
    """
    vtkCommonCore, vtkCommonDataModel, vtkIOXML, numpy_support = _vtk()
    n = _check_frame(frame)
    points, triangles, counts = surface_mesh(frame, resolution)
    poly = vtkCommonDataModel.vtkPolyData()
    poly.SetPoints(_points(vtkCommonCore, numpy_support, points))
    poly.SetPolys(_cell_array(vtkCommonDataModel, numpy_support, triangles.ravel(), 3))
    fields = {name: np.repeat(values, counts, axis=0) for name, values in _common_fields(frame, n).items()}
    _set_point_fields(numpy_support, poly.GetPointData(), fields)
    poly.GetPointData().SetActiveScalars("speed")
    _set_field_data(numpy_support, poly, time, step)
    return _write_atomic(vtkIOXML.vtkXMLPolyDataWriter(), poly, path)


def write_walls_vtp(
    path: str | os.PathLike,
    surfaces: list[tuple[int, np.ndarray, np.ndarray]],
    *,
    time: float | None = None,
    step: int | None = None,
) -> Path:
    """Write the mesh walls where they are now as one triangulated polydata (.vtp):
    ``surfaces`` = [(wall index, vertices (m, world), faces)]; cell data ``wall``, the
    wall's index. Written atomically."""
    vtkCommonCore, vtkCommonDataModel, vtkIOXML, numpy_support = _vtk()
    points = np.concatenate([v for _, v, _ in surfaces]).reshape(-1, 3)
    starts = np.cumsum([0] + [len(v) for _, v, _ in surfaces[:-1]])
    triangles = np.concatenate([f + s for (_, _, f), s in zip(surfaces, starts, strict=True)]).reshape(-1, 3)
    poly = vtkCommonDataModel.vtkPolyData()
    poly.SetPoints(_points(vtkCommonCore, numpy_support, points))
    poly.SetPolys(_cell_array(vtkCommonDataModel, numpy_support, triangles.ravel().astype(np.int64), 3))
    wall = np.concatenate([np.full(len(f), k, dtype=np.int32) for k, _, f in surfaces])
    poly.GetCellData().AddArray(_to_vtk_array(numpy_support, "wall", wall))
    _set_field_data(numpy_support, poly, time, step)
    return _write_atomic(vtkIOXML.vtkXMLPolyDataWriter(), poly, path)


def write_centres_vtu(
    path: str | os.PathLike,
    frame: Mapping[str, np.ndarray],
    *,
    time: float | None = None,
    step: int | None = None,
) -> Path:
    """Write the particle centres (m, world) as an unstructured grid of VTK_VERTEX cells (.vtu).

    Point data as in ``write_surfaces_vtp`` plus ``orientation`` (w, x, y, z quaternion, body ->
    world); one point and one cell per particle, in frame order. Written atomically.
    """
    vtkCommonCore, vtkCommonDataModel, vtkIOXML, numpy_support = _vtk()
    n = _check_frame(frame)
    grid = vtkCommonDataModel.vtkUnstructuredGrid()
    grid.SetPoints(_points(vtkCommonCore, numpy_support, np.asarray(frame["positions"], dtype=float).reshape(n, 3)))
    cells = _cell_array(vtkCommonDataModel, numpy_support, np.arange(n, dtype=np.int64), 1)
    types = numpy_support.numpy_to_vtk(np.full(n, vtkCommonDataModel.VTK_VERTEX, dtype=np.uint8), deep=True)
    grid.SetCells(types, cells)
    fields = _common_fields(frame, n)
    fields["orientation"] = np.asarray(frame["orientations"], dtype=float)
    _set_point_fields(numpy_support, grid.GetPointData(), fields)
    grid.GetPointData().SetActiveScalars("speed")
    _set_field_data(numpy_support, grid, time, step)
    return _write_atomic(vtkIOXML.vtkXMLUnstructuredGridWriter(), grid, path)


# ---------------------------------------------------------------------------------------
# .pvd time series
# ---------------------------------------------------------------------------------------
class PvdSeries:
    """A ParaView .pvd collection: a list of (time s, file) with files relative to its folder.

    ``existing=True`` reads the .pvd at ``path`` if there is one (a resumed run appends to it);
    otherwise the series starts empty and the first ``add`` replaces any old file. The series is
    kept ordered in time: adding a dataset at time t drops the entries at times >= t (they are
    superseded, e.g. by a run restarted from an earlier checkpoint). Every change rewrites the
    .pvd atomically (temporary file, then rename).
    """

    def __init__(self, path: str | os.PathLike, existing: bool = False) -> None:
        self.path = Path(path)
        self.entries: list[tuple[float, str]] = []
        if existing and self.path.exists():
            self.entries = read_pvd(self.path)

    def __len__(self) -> int:
        return len(self.entries)

    def __repr__(self) -> str:
        return f"PvdSeries({str(self.path)!r}, {len(self)} datasets)"

    def _relative(self, file: str | os.PathLike) -> str:
        file = Path(file)
        if file.is_absolute():
            file = Path(os.path.relpath(file, self.path.parent.resolve()))
        return file.as_posix()

    def add(self, time: float, relative_file) -> None:
        """Append the dataset ``relative_file`` (relative to the .pvd's folder; an absolute path is
        made relative), or a list of them (the pieces of one time: parts 0, 1, ...), at ``time``
        (s), dropping entries at times >= ``time``, and rewrite."""
        time = float(time)
        files = [relative_file] if isinstance(relative_file, (str, os.PathLike)) else list(relative_file)
        self.entries = [(t, f) for t, f in self.entries if t < time]
        self.entries.extend((time, self._relative(f)) for f in files)
        self.write()

    def truncate_after(self, time: float) -> None:
        """Drop the entries later than ``time`` (s), e.g. when resuming from a checkpoint, and
        rewrite. The data files themselves are left on disk."""
        self.entries = [(t, f) for t, f in self.entries if t <= float(time)]
        self.write()

    def write(self) -> Path:
        """Rewrite the .pvd from ``entries`` atomically."""
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        part, last = 0, None
        for t, f in self.entries:  # entries of one time are its pieces: parts 0, 1, ...
            part = part + 1 if t == last else 0
            last = t
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part=str(part), file=f)
        ET.indent(root)
        with atomic_file(self.path, "wb") as fh:
            ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=True)
        return self.path


def read_pvd(path: str | os.PathLike) -> list[tuple[float, str]]:
    """The (time s, file relative to the .pvd's folder) entries of a .pvd, in file order."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{path} is not a valid .pvd file: {exc}") from exc
    return [(float(ds.get("timestep", "0")), ds.get("file", "")) for ds in root.iter("DataSet")]


def read_centres_vtu(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, float | int | None]]:
    """A centres file's frame back (write_centres_vtu's): ids, types, positions,
    orientations, velocities, angular_velocities, forces, semi_axes, blockiness, and its
    extra fields under their names (e.g. masses); float64 as written. Also its field data:
    {"time": s, "step"} (None where not written). Needs the viz extra."""
    _, _, vtkIOXML, numpy_support = _vtk()
    reader = vtkIOXML.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    if grid is None or grid.GetPoints() is None and grid.GetNumberOfPoints():
        raise ValueError(f"{path}: not a readable centres file")
    n = grid.GetNumberOfPoints()
    out = {"positions": numpy_support.vtk_to_numpy(grid.GetPoints().GetData()).reshape(n, 3).astype(float)
           if n else np.empty((0, 3))}  # fmt: skip
    names = {name: key for key, (name, _) in _FIELDS.items()} | {"orientation": "orientations"}
    data = grid.GetPointData()
    for k in range(data.GetNumberOfArrays()):
        name = data.GetArrayName(k)
        values = numpy_support.vtk_to_numpy(data.GetArray(k)).copy()
        out[names.get(name, name)] = values
    fields = grid.GetFieldData()
    meta: dict[str, float | int | None] = {}
    for key, name, kind in (("time", "TimeValue", float), ("step", "step", int)):
        array = fields.GetArray(name)
        meta[key] = kind(numpy_support.vtk_to_numpy(array)[0]) if array is not None else None
    return out, meta


def open_series(out_dir: str | os.PathLike, existing: bool = True) -> dict[str, PvdSeries]:
    """The two series of an output folder: ``{"particles": ..., "centres": ...}``."""
    out = Path(out_dir)
    return {
        "particles": PvdSeries(out / PARTICLES_PVD, existing=existing),
        "centres": PvdSeries(out / CENTRES_PVD, existing=existing),
    }


def write_frame(
    out_dir: str | os.PathLike,
    step: int,
    time: float,
    frame: Mapping[str, np.ndarray],
    series: dict[str, PvdSeries] | None = None,
    resolution: int = 6,
    surfaces: bool = True,
    piece: int | None = None,
) -> dict[str, PvdSeries]:
    """Write one output step (time in s) into ``out_dir`` and update the .pvd series.

    Writes ``vtk/centres_{step:08d}.vtu`` and, if ``surfaces``, ``vtk/particles_{step:08d}.vtp``,
    and adds them to ``centres.pvd`` / ``particles.pvd``. ``series`` is the dict this function
    returned last time (pass it back to avoid re-reading); ``None`` reads the .pvd files on disk
    (``open_series(out_dir, existing=True)``). With ``piece`` (an MPI rank's particles) only
    that piece's files are written; add_pieces lists all pieces in the series.
    """
    out = Path(out_dir)
    write_centres_vtu(centres_path(out, step, piece), frame, time=time, step=step)
    if surfaces:
        write_surfaces_vtp(surfaces_path(out, step, piece), frame, resolution, time=time, step=step)
    if piece is None:
        series = add_pieces(out, step, time, series, surfaces)
    return series


def add_pieces(
    out_dir: str | os.PathLike,
    step: int,
    time: float,
    series: dict[str, PvdSeries] | None,
    surfaces: bool = True,
    pieces: int | None = None,
) -> dict[str, PvdSeries]:
    """Add step's files (``pieces`` MPI pieces, or the one file) to the .pvd series."""
    out = Path(out_dir)
    if series is None:
        series = open_series(out, existing=True)
    parts = [None] if pieces is None else range(pieces)
    series["centres"].add(time, [centres_path(out, step, p).relative_to(out) for p in parts])
    if surfaces:
        series["particles"].add(time, [surfaces_path(out, step, p).relative_to(out) for p in parts])
    return series
