"""Checkpoints: everything a run needs to continue bit-identically, in one ``.npz`` file.

A checkpoint holds the simulation's config (its constructor's arguments, as JSON) and
its :meth:`Simulation.snapshot` (particles and ghosts, ghost swaps, pair list, contact
histories, shapes, materials, walls, counters, statistics), plus any ``extra`` arrays of
the caller (the runner stores its pours' and output schedule's state there). No pickle:
only plain arrays and strings, read back with ``allow_pickle=False``.

Files are written atomically: to ``NAME.tmp`` in the same folder, flushed to disk, then
renamed over ``NAME`` (a rename within a file system is atomic), so a crash at any moment
leaves either the previous checkpoint or the new one, never a torn file. ``*.tmp`` files
left by a crash are ignored and cleaned up.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .atomic import atomic_file

FORMAT = "sqdem-checkpoint"
VERSION = 1
_NAME = re.compile(r"checkpoint_(\d+)\.npz$")

__all__ = ["write_checkpoint", "read_checkpoint", "latest_checkpoint", "load_state", "checkpoint_path"]


def checkpoint_path(folder: str | Path, step: int) -> Path:
    """``folder/checkpoint_{step:09d}.npz``."""
    return Path(folder) / f"checkpoint_{int(step):09d}.npz"


def write_checkpoint(path: str | Path, sim, extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write ``sim`` (and ``extra`` arrays, stored under ``extra.NAME``) to ``path`` atomically."""
    path = Path(path)
    snap = sim.snapshot()  # collective under MPI: rank 0 gets every rank's particles, the others {}
    if not snap:
        return path
    arrays = {f"sim/{k}": v for k, v in snap.items()}
    arrays.update({f"extra/{k}": np.asarray(v) for k, v in (extra or {}).items()})
    arrays["format"] = np.array(FORMAT)
    arrays["version"] = np.array(VERSION)
    arrays["config"] = np.array(json.dumps(sim.config()))
    with atomic_file(path, "wb", durable=True) as fh:
        np.savez(fh, **arrays)
    return path


def read_checkpoint(path: str | Path) -> tuple[dict, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(config, simulation snapshot, extra arrays) of a checkpoint file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data.files or str(data["format"]) != FORMAT:
                raise ValueError(f"{path} is not a sqdem checkpoint")
            if int(data["version"]) != VERSION:
                raise ValueError(f"{path} has checkpoint version {int(data['version'])}; this sqdem reads {VERSION}")
            config = json.loads(str(data["config"]))
            snap = {k[4:]: data[k] for k in data.files if k.startswith("sim/")}
            extra = {k[6:]: data[k] for k in data.files if k.startswith("extra/")}
    except FileNotFoundError:
        raise ValueError(f"checkpoint {path} does not exist") from None
    except ValueError:
        raise
    except Exception as exc:  # a torn or foreign file: zipfile.BadZipFile, EOFError, OSError, KeyError
        raise ValueError(f"checkpoint {path} cannot be read: {type(exc).__name__}: {exc}") from None
    return config, snap, extra


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The checkpoint with the highest step in ``folder`` (or its ``checkpoints/``
    sub-folder), ignoring and removing ``*.tmp`` leftovers of an interrupted write; None
    if there is none."""
    folder = Path(folder)
    if (folder / "checkpoints").is_dir():
        folder = folder / "checkpoints"
    if not folder.is_dir():
        return None
    for tmp in folder.glob("checkpoint_*.npz.tmp"):
        tmp.unlink(missing_ok=True)
    found = sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.search(p.name)))
    return found[-1][1] if found else None


def load_state(path: str | Path):
    """The :class:`sqdem.State` a checkpoint file holds, or the latest checkpoint's of an
    output folder: the same State that ``sim.state()`` gave when it was written."""
    from ..simulation import Simulation

    path = Path(path)
    if path.is_dir():
        found = latest_checkpoint(path)
        if found is None:
            raise ValueError(f"no checkpoint in {path}")
        path = found
    return Simulation.from_checkpoint(path).state()
