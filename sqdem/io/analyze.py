"""``sqdem analyze RUN_DIR``: sqdem.analysis.summary of a run's checkpoint, written next to
the run (docs/analysis.md): ``RUN_DIR/analysis/step_N.json``, ``profile_step_N.csv`` (the
solid fraction along gravity) and, with matplotlib, ``profile_step_N.png``. The checkpoint
is the latest, or the one of ``step``."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..analysis import Packing, bed_height, discharge_rate, nematic_order, summary
from ..shape import Superquadric
from . import checkpoint
from .atomic import atomic_file

#: the measurements ``--what`` may name (summary's keys, grouped; flow: the run's flow.csv)
WHAT = ("profile", "coordination", "order", "repose", "flow")
#: the flow series a case's [analysis] flow_point and flow_normal write (sqdem.io.runner)
FLOW_FILE = "flow.csv"


def load_packing(path: str | os.PathLike) -> Packing:
    """The packing of a checkpoint file, or of a run folder's latest checkpoint, with its
    contacts worked out again (a checkpoint does not hold the contact table)."""
    sim = checkpoint.load_simulation(path)
    sim.refresh_contacts()
    return Packing.of(sim)


def analyze(run_dir: str | os.PathLike, step: int | None = None, what: tuple[str, ...] = WHAT) -> Path:
    """Write the summary of ``run_dir``'s checkpoint at ``step`` (default: the latest);
    returns the JSON file's path. ``what``: the groups to keep (WHAT)."""
    run_dir = Path(run_dir)
    _check_what(what)
    folder = run_dir / "checkpoints"
    if step is None:
        path = checkpoint.latest_readable_checkpoint(folder)
        if path is None:
            raise ValueError(f"{run_dir}: no readable checkpoint in {folder}")
    else:
        path = checkpoint.checkpoint_path(folder, step)
        if not path.exists():
            kept = sorted(int(p.stem.split("_")[-1]) for p in folder.glob("checkpoint_*.npz")
                          if checkpoint.is_main_file(p))  # fmt: skip
            raise ValueError(f"--step = {step}: no checkpoint of that step in {folder} (kept: "
                             f"{', '.join(map(str, kept))})")  # fmt: skip
    sim = checkpoint.load_simulation(path)
    sim.refresh_contacts()  # (a checkpoint does not hold the contact table)
    return analyze_simulation(sim, run_dir, what, {"checkpoint": path.name})


def load_series(run_dir: str | os.PathLike):
    """The run's output series as packings: (time s, step, Packing) per frame of
    centres.pvd (an MPI run's pieces joined), in time order, without contacts (a frame has
    none); the box (lo, hi, periodic) is the run's latest checkpoint's (a [prepare]
    compress moves it before the first frame). Needs the viz extra (VTK) to read them."""
    from .vtk import CENTRES_PVD, read_centres_vtu, read_pvd

    run_dir = Path(run_dir)
    pvd = run_dir / CENTRES_PVD
    if not pvd.exists():
        raise ValueError(f"{run_dir}: no output series ({pvd} is missing)")
    config = _latest_config(run_dir)
    lo, hi = (np.asarray(v, dtype=float) for v in config["box"])
    periodic = np.asarray(config["periodic"], dtype=bool)
    times: dict[float, list[str]] = {}
    for t, file in read_pvd(pvd):
        times.setdefault(t, []).append(file)
    for t in sorted(times):
        pieces, metas = zip(*(read_centres_vtu(run_dir / f) for f in times[t]), strict=True)
        frame = {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}
        order = np.argsort(frame["ids"], kind="stable")
        frame = {k: v[order] for k, v in frame.items()}
        keys = np.column_stack([frame["semi_axes"], frame["blockiness"]]).reshape(len(order), 5)
        unique, kinds = np.unique(keys, axis=0, return_inverse=True)
        shapes = [Superquadric(tuple(u[:3]), tuple(u[3:])) for u in unique]
        yield t, metas[0]["step"], Packing(frame["ids"].astype(np.int64), frame["positions"], frame["orientations"],
                               kinds.ravel().astype(np.int64), shapes,
                               lo, hi, periodic, frame.get("masses"), frame["velocities"])  # fmt: skip


def _latest_config(run_dir: Path) -> dict:
    """The simulation's configuration (box, periodic, gravity, ...) of the run's latest
    readable checkpoint; a ValueError naming the folder where there is none."""
    found = checkpoint.latest_readable_checkpoint(run_dir / "checkpoints")
    if found is None:
        raise ValueError(f"{run_dir}: no readable checkpoint in {run_dir / 'checkpoints'} (for the box and gravity)")
    return checkpoint.read_config(found)


#: the columns of analysis/series.csv (analyze_series)
SERIES_COLUMNS = ("time", "step", "particles", "box_solid_fraction", "bed_height_m", "kinetic_energy_j",
                  "nematic_order_x", "nematic_order_y", "nematic_order_z")  # fmt: skip


def analyze_series(run_dir: str | os.PathLike) -> Path:
    """Measure every frame of the run's output series (load_series) and write
    ``analysis/series.csv`` (SERIES_COLUMNS: the box's solid fraction, the bed height along
    the run's gravity, or z (NaN where it cannot be measured: fewer than 8 particles, one
    layer), the translational kinetic energy (NaN without masses: frames of an older sqdem)
    and the nematic order of each body axis); returns its path."""
    run_dir = Path(run_dir)
    g = np.asarray(_latest_config(run_dir)["gravity"], dtype=float)
    axis = int(np.argmax(np.abs(g))) if np.any(g) else 2
    lines = [",".join(SERIES_COLUMNS)]
    for t, step, packing in load_series(run_dir):
        n = len(packing.ids)
        phi = float(packing.volumes.sum() / np.prod(packing.hi - packing.lo)) if n else 0.0
        height = math.nan
        if n >= 8:
            try:
                height = bed_height(packing, axis).value
            except ValueError:
                pass
        ke = math.nan if packing.masses is None else 0.5 * float(packing.masses @ np.sum(packing.velocities**2, axis=1))
        order = [nematic_order(packing, k)[0] if n else math.nan for k in range(3)]
        values = (t, step, n, phi, height, ke, *order)
        lines.append(",".join(f"{v:.10g}" if isinstance(v, float) else str(v) for v in values))
    target = run_dir / "analysis" / "series.csv"
    target.parent.mkdir(exist_ok=True)
    with atomic_file(target, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return target


def _check_what(what) -> None:
    unknown = [w for w in what if w not in WHAT]
    if unknown:
        raise ValueError(f"--what {unknown[0]!r} is not one of {', '.join(WHAT)}")


def analyze_simulation(sim, run_dir: str | os.PathLike, what: tuple[str, ...] = WHAT,
                       extra: dict | None = None) -> Path:  # fmt: skip
    """Write the summary of ``sim`` as it is (its contacts this step's) into ``run_dir``'s
    analysis/ folder: step_N.json (with ``extra``'s keys), and with "profile" its CSV and
    plot; "flow" adds the steady rate of ``run_dir``'s flow.csv (a case's [analysis] flow:
    an error naming the file where it is missing and "flow" is asked for alone). Collective
    under MPI (rank 0 writes). Returns the JSON path."""
    run_dir = Path(run_dir)
    _check_what(what)
    result = summary(Packing.of(sim), gravity=sim.gravity)
    result["step"], result["time_s"] = sim.step, sim.time
    result.update(extra or {})
    keep = {"profile": ("profile_axis", "profile", "bed_height_m", "bed_height_error_m"),
            "coordination": ("coordination", "fabric"),
            "order": ("nematic_order", "cubatic_order", "orientation_histogram"),
            "repose": ("angle_of_repose_deg", "angle_of_repose_error_deg")}  # fmt: skip
    for group, keys in keep.items():
        if group not in what:
            for key in keys:
                result.pop(key, None)
    if "flow" in what:
        flow = run_dir / FLOW_FILE
        if flow.exists():
            result["flow"] = _flow(flow)
        elif what == ("flow",):
            raise ValueError(f"--what flow: {flow} is missing (a case's [analysis] flow_point and flow_normal "
                             "write it)")  # fmt: skip
    target = run_dir / "analysis" / f"step_{sim.step}.json"
    if sim.comm.rank != 0:
        return target
    target.parent.mkdir(exist_ok=True)
    with atomic_file(target, "w") as fh:
        json.dump(result, fh, indent=1)
    if "profile" in result:
        rows = np.column_stack([result["profile"]["centre_m"], result["profile"]["solid_fraction"],
                                result["profile"]["error"]])  # fmt: skip
        with atomic_file(target.parent / f"profile_step_{sim.step}.csv", "w") as fh:
            fh.write(f"{result['profile_axis']}_m,solid_fraction,error\n")
            fh.write("".join(f"{a:.8g},{b:.8g},{c:.3g}\n" for a, b, c in rows))
        _plot(target.parent / f"profile_step_{sim.step}.png", rows, result)
    return target


def _flow(path: Path) -> dict:
    """The steady rate of a flow.csv (time, step, mass_on_side_kg: discharge_rate), or why
    there is none."""
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    try:
        return discharge_rate(rows[:, 0], rows[:, 2])
    except ValueError as err:
        return {"rate_kg_s": None, "why": str(err)}


def _plot(path: Path, rows: np.ndarray, result: dict) -> None:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:  # (the plot needs the viz extra; the JSON and CSV do not)
        return
    fig = Figure(figsize=(4.0, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.errorbar(rows[:, 1], rows[:, 0], xerr=rows[:, 2], fmt="-", lw=1)
    if "bed_height_m" in result:
        ax.axhline(result["bed_height_m"], color="0.5", ls=":", lw=1, label="bed height")
    ax.set_xlabel("solid fraction")
    ax.set_ylabel(f"{result['profile_axis']} (m)")
    ax.set_title(f"step {result['step']}")
    if "bed_height_m" in result:
        ax.legend()
    fig.tight_layout()
    with atomic_file(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
