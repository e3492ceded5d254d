"""Plots of a run's ``thermo.csv`` (one row per thermo output, SI units)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

__all__ = ["THERMO_COLUMNS", "plot_thermo", "read_thermo"]

#: Columns of ``DIR/thermo.csv``: time (s), step, particles, translational and rotational
#: kinetic energy (J), contacts, max overlap / equivalent radius, narrow-phase fallbacks, lost
#: particles, wall-clock seconds per step.
THERMO_COLUMNS = (
    "time",
    "step",
    "particles",
    "ke_translational",
    "ke_rotational",
    "contacts",
    "max_overlap_ratio",
    "fallbacks",
    "lost",
    "wall_s_per_step",
    "rank_particles_min",
    "rank_particles_max",
)


def read_thermo(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a thermo .csv (header row) as float arrays; ValueError when the file is
    missing, has no data rows, lacks a ``time`` column or holds a non-number."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no thermo output to plot: {path} does not exist")
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"{path} is empty: expected a header row and data rows")
    header = [h.strip() for h in rows[0]]
    if "time" not in header:
        raise ValueError(f"{path} has no 'time' column; its header is {header}")
    data = rows[1:]
    if not data:
        raise ValueError(f"{path} has a header but no data rows")
    columns: dict[str, list[float]] = {h: [] for h in header}
    for line, row in enumerate(data, start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}, line {line}: {len(row)} values for {len(header)} columns")
        for h, value in zip(header, row, strict=True):
            try:
                columns[h].append(float(value))
            except ValueError:
                raise ValueError(f"{path}, line {line}: {h} = {value!r} is not a number") from None
    return {h: np.asarray(v) for h, v in columns.items()}


def _positive_or_nan(values: np.ndarray) -> np.ndarray:
    return np.where(values > 0.0, values, np.nan)


def plot_thermo(out_dir: str | os.PathLike, png_path: str | os.PathLike) -> Path:
    """Plot ``out_dir/thermo.csv`` against time into a PNG: kinetic energies (J, log scale where
    positive), particle and contact counts, max overlap ratio, wall time per step (s). Columns
    that are absent are left out. Returns the PNG's path."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plotting needs the viz extra: pip install 'sqdem[viz]'") from exc
    data = read_thermo(Path(out_dir) / "thermo.csv")
    t = data["time"]
    fig = Figure(figsize=(10.0, 7.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    ax_ke, ax_n, ax_ov, ax_wall = axes.ravel()

    def line(ax, key, label, log=False, **kw):
        if key not in data:
            return False
        y = _positive_or_nan(data[key]) if log else data[key]
        ax.plot(t, y, label=label, **kw)
        return True

    drawn = [
        line(ax_ke, k, lab, log=True)
        for k, lab in (("ke_translational", "translational"), ("ke_rotational", "rotational"))
    ]
    if any(drawn) and any(np.any(data[k] > 0) for k in ("ke_translational", "ke_rotational") if k in data):
        ax_ke.set_yscale("log")
    ax_ke.set_ylabel("kinetic energy (J)")
    ax_ke.set_title("kinetic energy")
    if any(drawn):
        ax_ke.legend()

    line(ax_n, "particles", "particles", color="C0")
    if "lost" in data and np.any(data["lost"] > 0):
        line(ax_n, "lost", "lost", color="C3", linestyle="--")
    ax_n.set_ylabel("particles")
    ax_c = ax_n.twinx()
    line(ax_c, "contacts", "contacts", color="C1")
    if "fallbacks" in data and np.any(data["fallbacks"] > 0):
        line(ax_c, "fallbacks", "fallbacks", color="C2", linestyle=":")
    ax_c.set_ylabel("contacts")
    handles = ax_n.get_legend_handles_labels()[0] + ax_c.get_legend_handles_labels()[0]
    if handles:
        ax_n.legend(handles=handles, loc="best")
    ax_n.set_title("particles and contacts")

    line(ax_ov, "max_overlap_ratio", "max overlap ratio", color="C4")
    ax_ov.set_ylabel("max overlap / radius")
    ax_ov.set_title("max overlap ratio")

    line(ax_wall, "wall_s_per_step", "wall time per step", color="C5")
    ax_wall.set_ylabel("wall time per step (s)")
    ax_wall.set_title("cost")

    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    for ax in (*axes.ravel(), ax_c):
        if ax is not ax_c:
            ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 4), useMathText=True)
        if ax.get_yscale() == "linear":
            ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 5), useMathText=True)
    png = Path(png_path)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    return png
