"""Offscreen pictures of the particle surfaces written by ``sqdem.io.vtk``.

Two renderers, chosen by ``backend``:

* ``"pyvista"``: VTK's OpenGL renderer, offscreen. VTK's PyPI wheels (>= 9.4) bring no OpenGL
  library of their own: without a display they load the system's EGL or OSMesa (Debian:
  ``libegl1`` + ``libegl-mesa0``, or ``libosmesa6``), and with none of them VTK *crashes the
  process* when it renders. So ``"auto"`` first renders a tiny scene in a subprocess.
* ``"matplotlib"``: the same triangles drawn with mplot3d (orthographic, back faces culled,
  painter's algorithm, Lambert shading). Slower and without depth buffer, but needs nothing
  beyond the Python packages; ``"auto"`` uses it when the probe fails.

``"auto"`` (the default; the environment variable ``SQDEM_RENDER_BACKEND`` overrides it) uses
PyVista when the probe succeeds, else matplotlib; ``offscreen_backend()`` tells which.
"""

from __future__ import annotations

import functools
import logging
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Literal

import numpy as np

from .vtk import PARTICLES_PVD, VTK_SUBDIR, read_pvd, surfaces_path

__all__ = ["find_surfaces", "offscreen_backend", "read_surfaces", "render_frame"]

log = logging.getLogger(__name__)

_VIZ_HINT = "rendering needs the viz extra: pip install 'sqdem[viz]'"
_WINDOW_ENV = "VTK_DEFAULT_OPENGL_WINDOW"

Backend = Literal["auto", "pyvista", "matplotlib"]


# ---------------------------------------------------------------------------------------
# Finding and reading the surfaces
# ---------------------------------------------------------------------------------------
def _available_steps(out_dir: Path) -> list[int]:
    pattern = re.compile(r"particles_(\d+)\.vtp")
    steps = []
    for f in (out_dir / VTK_SUBDIR).glob("particles_*.vtp"):
        m = pattern.fullmatch(f.name)
        if m:
            steps.append(int(m.group(1)))
    return sorted(steps)


def _describe_steps(steps: list[int]) -> str:
    if not steps:
        return "none"
    if len(steps) <= 12:
        return ", ".join(map(str, steps))
    return ", ".join(map(str, steps[:5])) + f", ... ({len(steps) - 10} more) ..., " + ", ".join(map(str, steps[-5:]))


def find_surfaces(out_dir: str | os.PathLike, step: int | None = None) -> tuple[Path, float | None]:
    """The surfaces .vtp of ``step`` (default: the latest entry of ``particles.pvd``) and its
    time (s) from the .pvd, or None when not listed there. ValueError when there is none."""
    out = Path(out_dir)
    pvd = out / PARTICLES_PVD
    entries = read_pvd(pvd) if pvd.exists() else []
    if step is None:
        if not entries:
            reason = "has no datasets" if pvd.exists() else "does not exist"
            raise ValueError(
                f"no surface output to render in {out}: {pvd} {reason} "
                f"(steps with a .vtp: {_describe_steps(_available_steps(out))})"
            )
        time = max(t for t, _ in entries)
        parts = [out / rel for t, rel in entries if t == time]
        for path in parts:
            if not path.exists():
                raise ValueError(f"{pvd} lists {path.relative_to(out)} at t = {time:g} s, but {path} does not exist")
        return (parts[0] if len(parts) == 1 else _merge_pieces(parts)), time
    path = surfaces_path(out, step)
    pieces = sorted(path.parent.glob(f"{path.stem}_p[0-9][0-9][0-9][0-9].vtp"))
    if not path.exists() and pieces:  # an MPI run's frame: one piece per rank
        times = [t for t, f in entries if f == pieces[0].relative_to(out).as_posix()]
        return _merge_pieces(pieces), (times[-1] if times else None)
    if not path.exists():
        raise ValueError(
            f"no surfaces for step {step}: {path} does not exist; "
            f"available steps: {_describe_steps(_available_steps(out))}"
        )
    rel = path.relative_to(out).as_posix()
    times = [t for t, f in entries if f == rel]
    return path, (times[-1] if times else None)


def _merge_pieces(pieces: list[Path]) -> Path:
    """The MPI pieces of one frame appended into one .vtp in a temporary folder (named as
    the frame's whole-domain file would be)."""
    import tempfile

    from vtkmodules.vtkFiltersCore import vtkAppendPolyData
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter

    append = vtkAppendPolyData()
    readers = []
    for piece in pieces:
        reader = vtkXMLPolyDataReader()
        reader.SetFileName(str(piece))
        reader.Update()
        readers.append(reader)
        append.AddInputData(reader.GetOutput())
    append.Update()
    merged = append.GetOutput()
    merged.GetFieldData().ShallowCopy(readers[0].GetOutput().GetFieldData())  # the time
    path = Path(tempfile.mkdtemp(prefix="sqdem-render-")) / re.sub(r"_p\d{4}\.vtp$", ".vtp", pieces[0].name)
    writer = vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(merged)
    writer.Write()
    return path


def read_surfaces(path: str | os.PathLike) -> dict[str, np.ndarray | float | None]:
    """A surfaces .vtp as arrays: ``points`` (P, 3) m, ``triangles`` (T, 3), ``speed`` (P,) m/s,
    ``time`` (s, from the field data, or None)."""
    try:
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_VIZ_HINT) from exc
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    poly = reader.GetOutput()
    n = poly.GetNumberOfPoints()
    points = vtk_to_numpy(poly.GetPoints().GetData()).reshape(-1, 3) if n else np.zeros((0, 3))
    conn = vtk_to_numpy(poly.GetPolys().GetConnectivityArray()) if poly.GetNumberOfPolys() else np.zeros(0, int)
    speed_arr = poly.GetPointData().GetArray("speed")
    speed = vtk_to_numpy(speed_arr).astype(float) if speed_arr is not None else np.zeros(n)
    time_arr = poly.GetFieldData().GetArray("TimeValue")
    time = float(time_arr.GetValue(0)) if time_arr is not None else None
    return {"points": points, "triangles": conn.reshape(-1, 3), "speed": speed, "time": time}


# ---------------------------------------------------------------------------------------
# Is offscreen VTK rendering possible here?
# ---------------------------------------------------------------------------------------
_PROBE = """
import sys
import pyvista as pv
p = pv.Plotter(off_screen=True, window_size=(64, 48))
p.add_mesh(pv.Sphere(), color="red")
img = p.screenshot(return_img=True)
p.close()
sys.exit(0 if img is not None and img.shape[:2] == (48, 64) and float(img.std()) > 1.0 else 3)
"""


@functools.cache
def _pyvista_window() -> tuple[bool, str | None]:
    """(works, VTK window class to ask for or None for VTK's default), probed in subprocesses."""
    try:
        import pyvista  # noqa: F401
    except ImportError:
        return False, None
    if os.environ.get(_WINDOW_ENV):
        candidates: list[str | None] = [None]
    else:
        candidates = ["vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow"]
        if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
            candidates.insert(0, None)
    for window in candidates:
        env = dict(os.environ)
        if window is not None:
            env[_WINDOW_ENV] = window
        try:
            proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
        except (OSError, subprocess.TimeoutExpired) as exc:
            log.info("offscreen VTK probe (%s) failed: %s", window or "default window", exc)
            continue
        if proc.returncode == 0:
            return True, window
        log.info(
            "offscreen VTK probe (%s) failed with exit status %s: %s",
            window or "default window",
            proc.returncode,
            proc.stderr.strip()[-500:],
        )
    return False, None


def offscreen_backend() -> Literal["pyvista", "matplotlib"]:
    """The renderer ``backend="auto"`` uses on this machine (probed once per process)."""
    return "pyvista" if _pyvista_window()[0] else "matplotlib"


# ---------------------------------------------------------------------------------------
# Renderers
# ---------------------------------------------------------------------------------------
def _clim(speed: np.ndarray) -> tuple[float, float]:
    lo, hi = (float(speed.min()), float(speed.max())) if len(speed) else (0.0, 1.0)
    if not hi > lo:
        hi = lo + max(abs(lo), 1.0) * 1e-3
    return lo, hi


def _time_text(time: float | None, step: int | None) -> str:
    parts = []
    if time is not None:
        parts.append(f"t = {time:.6g} s")
    if step is not None:
        parts.append(f"step {step}")
    return "   ".join(parts)


def _render_pyvista(vtp: Path, png: Path, size: tuple[int, int], text: str, walls: Path | None = None) -> None:
    try:
        import pyvista as pv
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_VIZ_HINT) from exc
    works, window = _pyvista_window()
    if window is not None and not os.environ.get(_WINDOW_ENV):
        os.environ[_WINDOW_ENV] = window  # read by VTK when it creates the render window
    mesh = pv.read(str(vtp))
    plotter = pv.Plotter(off_screen=True, window_size=[int(size[0]), int(size[1])])
    try:
        plotter.set_background("white")
        if mesh.n_points:
            plotter.add_mesh(
                mesh,
                scalars="speed",
                cmap="viridis",
                clim=_clim(np.asarray(mesh.point_data["speed"])),
                smooth_shading=True,
                split_sharp_edges=True,
                scalar_bar_args={
                    "title": "speed (m/s)",
                    "color": "black",
                    "vertical": False,
                    "position_x": 0.25,
                    "position_y": 0.03,
                    "width": 0.5,
                    "height": 0.08,
                    "fmt": "%.3g",
                    "n_labels": 5 if size[0] >= 600 else 3,
                },
            )
            plotter.add_mesh(mesh.outline(), color="grey")
        else:
            text = f"{text}   (no particles)"
        if walls is not None:  # the mesh walls at this step, translucent
            plotter.add_mesh(pv.read(str(walls)), color="lightgrey", opacity=0.35, show_edges=False)
        plotter.add_text(text, position="upper_left", color="black", font_size=12)
        plotter.show_axes()
        plotter.view_isometric()
        plotter.reset_camera()
        plotter.screenshot(str(png))
    finally:
        plotter.close()


def _render_matplotlib(surf: dict, png: Path, size: tuple[int, int], text: str) -> None:
    try:
        from matplotlib import colormaps
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize
        from matplotlib.figure import Figure
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(_VIZ_HINT) from exc
    points, tris, speed = surf["points"], surf["triangles"], surf["speed"]
    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 0.85, 0.94), projection="3d")
    elev, azim = np.degrees(np.arctan(1.0 / np.sqrt(2.0))), 45.0  # isometric: view along (1, 1, 1)
    ax.view_init(elev=elev, azim=azim)
    ax.set_proj_type("ortho")
    norm = Normalize(*_clim(speed))
    cmap = colormaps["viridis"]
    if len(tris):
        e, a = np.radians(elev), np.radians(azim)
        to_viewer = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        light = to_viewer + np.array([-0.3, 0.2, 0.5])
        light /= np.linalg.norm(light)
        corners = points[tris]  # (T, 3, 3)
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
        front = normals @ to_viewer > 0.0  # outward-oriented closed surfaces: cull back faces
        shade = 0.35 + 0.65 * np.clip(normals[front] @ light, 0.0, 1.0)
        rgba = cmap(norm(speed[tris[front]].mean(axis=1)))
        rgba[:, :3] *= shade[:, None]
        ax.add_collection3d(
            Poly3DCollection(corners[front], facecolors=rgba, edgecolors="none", linewidths=0, antialiased=False)
        )
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre, half = 0.5 * (lo + hi), 0.5 * max(float((hi - lo).max()), 1e-12)
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half, c + half)
        ax.set_box_aspect((1.0, 1.0, 1.0))
    else:
        text = f"{text}   (no particles)"
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    cax = fig.add_axes((0.87, 0.15, 0.025, 0.7))
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax, label="speed (m/s)")
    fig.text(0.02, 0.97, text, va="top", fontsize=12)
    fig.savefig(png, dpi=dpi)


def render_frame(
    out_dir: str | os.PathLike,
    png_path: str | os.PathLike,
    step: int | None = None,
    resolution: tuple[int, int] = (1200, 900),
    backend: Backend | None = None,
) -> Path:
    """Render the particle surfaces of one output step of ``out_dir`` to a PNG, offscreen.

    ``step`` picks ``vtk/particles_{step:08d}.vtp`` (default: the latest in ``particles.pvd``;
    ValueError naming the available steps when missing). Coloured by speed (m/s), isometric
    view of the whole scene, a scalar bar and the time; the mesh walls of that step
    (``vtk/walls_STEP.vtp``), translucent, with the PyVista renderer. ``resolution`` is (width, height) in
    pixels; ``backend`` as in the module docstring. Returns the PNG's path.
    """
    width, height = (int(v) for v in resolution)
    if width < 16 or height < 16:
        raise ValueError(f"resolution = {resolution!r} is too small: at least 16 x 16 pixels")
    backend = backend or os.environ.get("SQDEM_RENDER_BACKEND") or "auto"
    if backend not in ("auto", "pyvista", "matplotlib"):
        raise ValueError(f"backend = {backend!r} is not one of 'auto', 'pyvista', 'matplotlib'")
    vtp, pvd_time = find_surfaces(out_dir, step)
    png = Path(png_path)
    png.parent.mkdir(parents=True, exist_ok=True)
    surf = read_surfaces(vtp)
    time = surf["time"] if surf["time"] is not None else pvd_time
    shown = step if step is not None else _step_of(vtp)
    text = _time_text(time, shown)
    walls = Path(out_dir) / "vtk" / f"walls_{shown:08d}.vtp" if shown is not None else None
    walls = walls if walls is not None and walls.exists() else None
    if backend == "auto":
        backend = offscreen_backend()
        if backend == "pyvista":
            try:
                _render_pyvista(vtp, png, (width, height), text, walls)
                return png
            except Exception as exc:  # any VTK failure: draw with matplotlib instead
                log.warning("PyVista rendering failed (%s); using the matplotlib renderer", exc)
                backend = "matplotlib"
    if backend == "pyvista":
        _render_pyvista(vtp, png, (width, height), text, walls)
    else:
        _render_matplotlib(surf, png, (width, height), text)
    return png


def _step_of(vtp: Path) -> int | None:
    m = re.fullmatch(r"particles_(\d+)\.vtp", vtp.name)
    return int(m.group(1)) if m else None
