"""LAMMPS-format text dumps (LIGGGHTS' ``dump custom``): a case's ``[[dumps]]``.

Each dump writes, every ``every`` steps, the frame LAMMPS writes::

    ITEM: TIMESTEP / step / ITEM: NUMBER OF ATOMS / n / ITEM: BOX BOUNDS pp ff ff /
    three lines lo hi / ITEM: ATOMS col1 col2 ... / one line per particle, by id

into ``file`` (relative to the output folder): one file per frame where the name holds a
``*`` (replaced by the step), written atomically; else every frame appended to one file
(a frame is one write; on resume the frames after the checkpoint, and a torn last one,
are dropped). Particle ids are sqdem's plus 1 (LAMMPS counts from 1); ``type`` is the
particle's material's LIGGGHTS atom type where the case came from a deck (materials
``typeT``), else the material's index plus 1.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .atomic import atomic_file

#: the columns a dump may hold: name -> (frame field, component or None)
COLUMNS: dict[str, tuple[str, int | None]] = {
    "id": ("ids", None), "type": ("types", None), "x": ("positions", 0), "y": ("positions", 1),
    "z": ("positions", 2), "vx": ("velocities", 0), "vy": ("velocities", 1), "vz": ("velocities", 2),
    "fx": ("forces", 0), "fy": ("forces", 1), "fz": ("forces", 2), "omegax": ("angular_velocities", 0),
    "omegay": ("angular_velocities", 1), "omegaz": ("angular_velocities", 2), "tqx": ("torques", 0),
    "tqy": ("torques", 1), "tqz": ("torques", 2), "mass": ("masses", None), "radius": ("radii", None),
    "shapex": ("semi_axes", 0), "shapey": ("semi_axes", 1), "shapez": ("semi_axes", 2),
    "blockiness1": ("blockiness", 0), "blockiness2": ("blockiness", 1), "quat1": ("orientations", 0),
    "quat2": ("orientations", 1), "quat3": ("orientations", 2), "quat4": ("orientations", 3),
}  # fmt: skip
_STORE = (("ids", "id"), ("materials", "material"), ("positions", "x"), ("velocities", "v"), ("forces", "f"),
          ("angular_velocities", "omega"), ("torques", "torque"), ("masses", "mass"), ("radii", "bounding_radius"),
          ("semi_axes", "semi_axes"), ("blockiness", "blockiness"), ("orientations", "q"))  # fmt: skip


def dump_rows(sim, material_types: np.ndarray) -> dict[str, np.ndarray] | None:
    """Every particle's dump fields, ordered by id (collective under MPI; rank 0 gets them,
    the others None). ``material_types[k]``: the atom type of material k."""
    rows = sim.comm.gather_by_id(sim._local_rows(*_STORE))
    if sim.comm.rank != 0:
        return None
    rows["types"] = np.asarray(material_types, dtype=np.int64)[rows["materials"]]
    return rows


def frame_text(step: int, box: np.ndarray, periodic, columns: list[str], rows: dict[str, np.ndarray]) -> str:
    """One frame of a dump (see the module docstring)."""
    n = len(rows["ids"])
    flags = " ".join("pp" if p else "ff" for p in periodic)
    lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(n), f"ITEM: BOX BOUNDS {flags}"]
    lines += [f"{box[0][d]:.10g} {box[1][d]:.10g}" for d in range(3)]
    lines.append("ITEM: ATOMS " + " ".join(columns))
    table = []
    for name in columns:
        field, component = COLUMNS[name]
        values = rows[field] if component is None else rows[field][:, component]
        if name == "id":
            table.append([str(int(v) + 1) for v in values])
        elif name == "type":
            table.append([str(int(v)) for v in values])
        else:
            table.append([f"{v:.10g}" for v in values])
    lines += [" ".join(cells) for cells in zip(*table, strict=True)] if n else []
    return "\n".join(lines) + "\n"


def write_frame(out_dir: Path, spec: dict, step: int, box, periodic, rows) -> Path:
    """Write one frame of the dump ``spec`` ({every, file, columns}); returns its file."""
    text = frame_text(step, box, periodic, spec["columns"], rows)
    path = out_dir / spec["file"].replace("*", str(step))
    path.parent.mkdir(parents=True, exist_ok=True)
    if "*" in spec["file"]:
        with atomic_file(path, "w") as fh:
            fh.write(text)
    else:
        with open(path, "a") as fh:  # (one write per frame; resume drops a torn one)
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return path


def truncate_after(out_dir: Path, spec: dict, step: int) -> None:
    """On resume: drop the frames written after ``step`` (and a torn last frame)."""
    if "*" in spec["file"]:
        head, tail = spec["file"].split("*", 1)
        for path in (out_dir / head).parent.glob(Path(head).name + "*" + tail):
            middle = path.name[len(Path(head).name) : len(path.name) - len(tail)]
            if middle.isdigit() and int(middle) > step:
                path.unlink(missing_ok=True)
        return
    path = out_dir / spec["file"]
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    kept, k = [], 0
    while k + 9 <= len(lines) and lines[k].strip() == "ITEM: TIMESTEP":
        try:
            frame_step, n = int(lines[k + 1]), int(lines[k + 3])
        except ValueError:
            break
        end = k + 9 + n
        if end > len(lines) or frame_step > step:
            break
        kept += lines[k:end]
        k = end
    with atomic_file(path, "w") as fh:
        fh.write("".join(kept))
