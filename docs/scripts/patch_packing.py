"""Issue 18, test 7: poured e = 8 cubes (a = 5 mm) in a box periodic in x and y, on a floor,
frictionless and frictional, the point model against the patch model: the solid fraction
of the bed's core and its mean coordination number, and a picture of each bed.

    python docs/scripts/patch_packing.py [--particles 300] [--out docs/img]

The solid fraction is measured by Monte Carlo over the core slab (2 a above the floor to
2 a below the bed's top) with the exact inside-outside function (its standard error is
printed); the coordination number is 2 (pair contacts) / N over the particles whose
centres lie in the slab (the floor's contacts not counted). The same packing, seed and
time steps go to both models; the pictures of their beds go side by side into
docs/img/patch_packing_muMU.png. Takes about 20 minutes on 2 cores."""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import sqdem
from sqdem.insert import Box, insertion_rng, pack
from sqdem.rotation import rotation_matrix

A, E_BLOCK = 5e-3, 8.0
SIDE = 0.06  # m, the periodic box's side: 6 cubes across
HEIGHT = 0.45
DT = 5e-6
SETTLE_S, STEP_CHUNK = 1.5, 20000


def _bed(model: str, friction: float, n: int, seed: int = 7):
    cube = sqdem.Superquadric((A, A, A), (E_BLOCK, E_BLOCK))
    material = sqdem.Material(2500.0, 1e7, 0.3, 0.3, friction)
    sim = sqdem.Simulation(box=((0, 0, 0), (SIDE, SIDE, HEIGHT)), periodic=(True, True, False), dt=DT,
                           gravity=(0.0, 0.0, -9.81), contact_model=model)  # fmt: skip
    placed = pack(Box((0.0, 0.0, 0.02), (SIDE, SIDE, HEIGHT - 0.01)), [cube], n, insertion_rng(seed))
    sim.add_particles(cube, material, placed.positions, orientations=placed.orientations)
    sim.add_wall((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material)
    return sim, cube


def _solid_fraction(x, q, cube, z0, z1, samples=400_000, seed=3):
    """Monte Carlo solid fraction of the slab z0 < z < z1 (periodic in x, y) and its standard error."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform((0.0, 0.0, z0), (SIDE, SIDE, z1), (samples, 3))
    # periodic images of the centres in x and y
    shifts = np.array([(i * SIDE, j * SIDE, 0.0) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    centres = (x[None, :, :] + shifts[:, None, :]).reshape(-1, 3)
    rot = np.tile(np.array([rotation_matrix(qq) for qq in q]), (len(shifts), 1, 1))
    tree = cKDTree(centres)
    inside = np.zeros(samples, dtype=bool)
    for k, near in enumerate(tree.query_ball_point(pts, cube.bounding_radius)):
        for m in near:
            body = rot[m].T @ (pts[k] - centres[m])
            if cube.inside_outside(body[None, :])[0] <= 1.0:
                inside[k] = True
                break
    phi = inside.mean()
    return float(phi), float(np.sqrt(phi * (1.0 - phi) / samples))


def run(model: str, friction: float, n: int, out: Path) -> dict:
    sim, cube = _bed(model, friction, n)
    start = time.perf_counter()
    steps = int(round(SETTLE_S / DT))
    for _ in range(steps // STEP_CHUNK):
        sim.run(STEP_CHUNK)
    wall_s = time.perf_counter() - start
    s = sim.state()
    x, q, v = s["positions"], s["orientations"], s["velocities"]
    top = np.sort(x[:, 2])[-2 * int(SIDE / (2 * A)) ** 2 :].mean()  # the mean height of the top two layers' centres
    z0, z1 = 2 * A, top - 2 * A
    phi, error = _solid_fraction(x, q, cube, z0, z1)
    c = sim.contacts
    core = (x[:, 2] > z0) & (x[:, 2] < z1)
    ids = np.concatenate([c["ids_i"], c["ids_j"]]) if len(c["pairs"]) else np.empty(0, int)
    counts = np.bincount(np.searchsorted(s["ids"], ids), minlength=len(x))
    result = {
        "model": model, "friction": friction, "particles": len(x), "simulated_s": SETTLE_S, "wall_s": round(wall_s, 1),
        "slab_m": [z0, z1], "solid_fraction": round(phi, 4), "solid_fraction_error": round(error, 4),
        "coordination": round(float(counts[core].mean()), 3), "core_particles": int(core.sum()),
        "max_speed_m_s": float(np.linalg.norm(v, axis=1).max()),
        "max_spin_rad_s": float(np.linalg.norm(s["angular_velocities"], axis=1).max()),
    }  # fmt: skip
    try:
        _picture(sim, out / f"patch_packing_{model}_mu{friction:g}.png", f"{model}, mu = {friction:g}")
    except Exception as err:  # (a picture needs PyVista and a renderer; the figures do not)
        result["picture"] = f"not written: {err}"
    return result


def _picture(sim, path: Path, title: str) -> None:
    import pyvista as pv

    from sqdem.io.vtk import surface_mesh

    points, triangles, _ = surface_mesh(sim.frame(), resolution=8)
    faces = np.column_stack([np.full(len(triangles), 3), triangles]).ravel()
    plotter = pv.Plotter(off_screen=True, window_size=(600, 600))
    plotter.add_mesh(pv.PolyData(points, faces), color="tan", smooth_shading=True)
    plotter.add_text(title, font_size=12)
    plotter.camera_position = [(0.34, -0.27, 0.25), (SIDE / 2, SIDE / 2, 0.055), (0, 0, 1)]
    plotter.screenshot(str(path))
    plotter.close()


def _side_by_side(pictures: list[Path], titles: list[str], path: Path) -> None:
    """The beds' pictures next to each other, each cropped to the bed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(pictures), figsize=(3.5 * len(pictures), 5.2))
    for ax, picture, title in zip(np.atleast_1d(axes), pictures, titles, strict=True):
        image = mpimg.imread(picture)[:, :, :3]
        body = np.argwhere(image.mean(axis=2) < 0.95)
        body = body[body[:, 0] > 40]  # (below the plotter's title)
        (r0, c0), (r1, c1) = body.min(axis=0), body.max(axis=0)
        ax.imshow(image[max(r0 - 10, 0) : r1 + 10, max(c0 - 10, 0) : c1 + 10])
        ax.set_title(title)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "img")
    parser.add_argument("--friction", type=float, nargs="*", default=[0.0, 0.5])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        for friction in args.friction:
            for model in ("point", "patch"):
                print(json.dumps(run(model, friction, args.particles, Path(scratch))), flush=True)
            pictures = [Path(scratch) / f"patch_packing_{m}_mu{friction:g}.png" for m in ("point", "patch")]
            if all(p.exists() for p in pictures):
                _side_by_side(pictures, [f"{m} model, mu = {friction:g}" for m in ("point", "patch")],
                              args.out / f"patch_packing_mu{friction:g}.png")  # fmt: skip


if __name__ == "__main__":
    main()
