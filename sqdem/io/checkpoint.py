"""Checkpoints: everything a run needs to continue bit-identically, in one ``.npz`` file.

A checkpoint holds the simulation's config (its constructor's arguments, as JSON) and
its snapshot (sqdem.io.snapshot) (particles and ghosts, ghost swaps, pair list, contact
histories, shapes, materials, walls, counters, statistics), plus any ``extra`` arrays of
the caller (the runner stores its pours' and output schedule's state there). No pickle:
only plain arrays and strings, read back with ``allow_pickle=False``.

Files are written atomically: to ``NAME.tmp`` in the same folder, flushed to disk, then
renamed over ``NAME`` (a rename within a file system is atomic), so a crash at any moment
leaves either the previous checkpoint or the new one, never a torn file. ``*.tmp`` files
left by a crash are ignored and cleaned up.

Under MPI every rank writes its own particles and their contact state to
``NAME.partRRRRR.npz``; when all parts are on disk, rank 0 writes ``NAME`` itself (the
config, everything that is not per particle, the number of parts and the processor grid
with its slab boundaries), so ``NAME`` existing means the whole checkpoint does, and no
rank ever holds more than its own share. A restore on the same grid reads one part per
rank; on another number of processes (or one) each rank reads the parts one by one and
keeps what it owns.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import math
import re
import zipfile
from pathlib import Path

import numpy as np

from ..simulation import Simulation
from .atomic import atomic_file
from .snapshot import owned_part, snapshot
from .snapshot import restore as restore_snapshot

log = logging.getLogger("sqdem")

FORMAT = "sqdem-checkpoint"
VERSION = 1
#: the array holding a digest of all the others (BLAKE2b of their names, dtypes, shapes and
#: bytes), written in every main and part file, checked when a whole file is read: a damaged
#: file is refused, not half-read (files written before it existed are read unchecked)
CHECKSUM = "checksum"
#: config keys added since VERSION 1's first files: read from older checkpoints as the
#: constructor's defaults
_CONFIG_ADDED = ("contact_model", "allow_large_dt", "on_failure", "max_overlap_fraction", "max_lost",
                 "limit_normal_force", "rolling_model")
_NAME = re.compile(r"checkpoint_(\d+)\.npz$")
#: snapshot keys held per particle (or per contact): the parts of an MPI checkpoint
_PER_PARTICLE = ("store.field.", "history.", "walls.")

__all__ = [
    "write_checkpoint",
    "read_checkpoint",
    "latest_checkpoint",
    "latest_readable_checkpoint",
    "remove_leftovers",
    "load_state",
    "load_simulation",
    "checkpoint_path",
    "part_path",
    "restore",
]


def checkpoint_path(folder: str | Path, step: int) -> Path:
    """``folder/checkpoint_{step:09d}.npz``."""
    return Path(folder) / f"checkpoint_{int(step):09d}.npz"


def part_path(path: str | Path, part: int) -> Path:
    """``NAME.partRRRRR.npz`` of checkpoint ``NAME.npz``: one MPI rank's particles."""
    path = Path(path)
    return path.with_name(f"{path.stem}.part{int(part):05d}.npz")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    """The CHECKSUM of ``arrays`` (every one but CHECKSUM itself)."""
    digest = hashlib.blake2b(digest_size=16)
    for name in sorted(k for k in arrays if k != CHECKSUM):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        digest.update(a.data if a.size else b"")
    return digest.hexdigest()


def _save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` and their CHECKSUM to ``path``, atomically and durably."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    arrays[CHECKSUM] = np.array(_digest(arrays))
    with atomic_file(path, "wb", durable=True) as fh:
        np.savez(fh, **arrays)


def write_checkpoint(path: str | Path, sim, extra: dict[str, np.ndarray] | None = None) -> Path:
    """Write ``sim`` (and ``extra`` arrays, stored under ``extra.NAME``) to ``path``
    atomically; collective under MPI (one part file per rank, then ``path``)."""
    path = Path(path)
    snap = snapshot(sim)
    comm = sim.comm
    if comm.parallel:
        _save(part_path(path, comm.rank), {f"sim/{k}": v for k, v in snap.items() if k.startswith(_PER_PARTICLE)})
        snap = {k: v for k, v in snap.items() if not k.startswith(_PER_PARTICLE)}
        comm.any(False)  # every part is on disk before the main file makes the checkpoint exist
        if comm.rank != 0:
            return path
        snap["parts"] = np.array(comm.size)
        snap["grid"] = np.array(comm.dec.grid, dtype=np.int64)
        snap["edges"] = np.concatenate(comm.dec.edges)
    arrays = {f"sim/{k}": v for k, v in snap.items()}
    arrays.update({f"extra/{k}": np.asarray(v) for k, v in (extra or {}).items()})
    arrays["format"] = np.array(FORMAT)
    arrays["version"] = np.array(VERSION)
    arrays["config"] = np.array(json.dumps(sim.config()))
    _save(path, arrays)
    return path


def _check_members(path: Path) -> None:
    """Refuse, before anything is allocated, an array of the file that holds Python objects
    or whose header claims more bytes than its member holds (a damaged or hostile file: what
    a read allocates is then bounded by the file's size)."""
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            with archive.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0  # fmt: skip
                shape, _, dtype = read_header(fh)
            name = info.filename.removesuffix(".npy")
            if dtype.hasobject:
                raise ValueError(f"checkpoint {path} is not plain arrays: {name} holds Python objects")
            claimed = math.prod(int(n) for n in shape) * dtype.itemsize
            if claimed > info.file_size:
                raise ValueError(f"checkpoint {path} is damaged: {name} claims {claimed} bytes and holds "
                                 f"{info.file_size}")  # fmt: skip


def _load(path: Path, main: bool, names=None) -> dict[str, np.ndarray]:
    """The arrays of a checkpoint file (only ``names`` when given), its format checked
    when it is a ``main`` file, its CHECKSUM when it is read whole."""
    try:
        _check_members(path)
        with np.load(path, allow_pickle=False) as data:
            if main and ("format" not in data.files or str(data["format"]) != FORMAT):
                raise ValueError(f"{path} is not a sqdem checkpoint")
            if main and int(data["version"]) != VERSION:
                raise ValueError(f"{path} has checkpoint version {int(data['version'])}; this sqdem reads {VERSION}")
            arrays = {k: data[k] for k in (data.files if names is None else names)}
        if names is None and CHECKSUM in arrays and str(arrays.pop(CHECKSUM)) != _digest(arrays):
            raise ValueError(f"checkpoint {path} is damaged: its arrays do not match its checksum")
        return arrays
    except FileNotFoundError:
        raise ValueError(f"checkpoint {path} does not exist") from None
    except ValueError as exc:
        if str(path) in str(exc):
            raise
        raise ValueError(f"checkpoint {path} cannot be read: {exc}") from None
    except Exception as exc:  # a torn or foreign file: zipfile.BadZipFile, EOFError, OSError, KeyError
        raise ValueError(f"checkpoint {path} cannot be read: {type(exc).__name__}: {exc}") from None


def is_main_file(path: str | Path) -> bool:
    """Whether ``path`` is named as a checkpoint's main file (not a part, not a temporary)."""
    return _NAME.search(Path(path).name) is not None


def read_config(path: str | Path) -> dict:
    """The simulation config a checkpoint was written with (read alone, not the particles);
    keys older files lack (_CONFIG_ADDED) take the constructor's defaults."""
    config = json.loads(str(_load(Path(path), main=True, names=("config",))["config"]))
    defaults = inspect.signature(Simulation.__init__).parameters
    return {**{k: defaults[k].default for k in _CONFIG_ADDED if k not in config}, **config}


def read_checkpoint(
    path: str | Path, parts=None, keep=None
) -> tuple[dict, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(config, simulation snapshot, extra arrays) of a checkpoint file. For one written
    under MPI, the per-particle arrays of its parts are concatenated: of the part indices
    ``parts`` (default all), each first passed through ``keep`` (a function of a part's
    snapshot dict returning the rows to keep, as such a dict) when given."""
    return _assemble(Path(path), _load(Path(path), main=True), parts, keep)


def _assemble(path: Path, data: dict[str, np.ndarray], parts, keep):
    """read_checkpoint's result from the main file's arrays ``data`` (and the parts')."""
    config = json.loads(str(data["config"]))
    snap = {k[4:]: v for k, v in data.items() if k.startswith("sim/")}
    extra = {k[6:]: v for k, v in data.items() if k.startswith("extra/")}
    if "parts" in snap:
        pieces = []
        for k in range(int(snap["parts"])) if parts is None else parts:
            part = {name[4:]: v for name, v in _load(part_path(path, k), main=False).items()}
            pieces.append(keep(part) if keep is not None else part)
        for name in pieces[0] if pieces else ():
            snap[name] = np.concatenate([p[name] for p in pieces])
        snap["store.counts"] = np.array([len(snap.get("store.field.id", ())), 0, int(snap["store.counts"][2])],
                                        dtype=np.int64)  # fmt: skip
    return config, snap, extra


def latest_checkpoint(folder: str | Path) -> Path | None:
    """The checkpoint with the highest step in ``folder`` (or its ``checkpoints/``
    sub-folder), ignoring ``*.tmp`` leftovers of an interrupted write and the parts of an
    MPI checkpoint whose main file was never written; None if there is none. Read-only
    (a run may be writing meanwhile): :func:`remove_leftovers` cleans up."""
    folder = Path(folder)
    if (folder / "checkpoints").is_dir():
        folder = folder / "checkpoints"
    if not folder.is_dir():
        return None
    found = sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.search(p.name)))
    return found[-1][1] if found else None


def latest_readable_checkpoint(folder: str | Path) -> Path | None:
    """The newest checkpoint in ``folder`` (as :func:`latest_checkpoint`) that reads whole:
    its main file and every part, their checksums matching. Each newer one that does not is
    named in a warning and left in place (the run overwrites it when it reaches that step
    again). None if none reads."""
    found = latest_checkpoint(folder)
    if found is None:
        return None
    candidates = sorted((int(m.group(1)), p) for p in found.parent.iterdir() if (m := _NAME.search(p.name)))
    for _, path in reversed(candidates):
        try:
            main = _load(path, main=True)
            for k in range(int(main["sim/parts"])) if "sim/parts" in main else ():
                _load(part_path(path, k), main=False)
            return path
        except ValueError as exc:
            log.warning("%s; resuming from an earlier checkpoint", exc)
    return None


def remove_leftovers(folder: str | Path) -> None:
    """Remove what interrupted checkpoint writes left in ``folder``: ``*.tmp`` files and
    parts without their main file. Only while no run writes there (a resume does it)."""
    folder = Path(folder)
    for tmp in folder.glob("checkpoint_*.tmp"):
        tmp.unlink(missing_ok=True)
    for part in folder.glob("checkpoint_*.part*.npz"):
        if not (folder / (part.name.split(".part")[0] + ".npz")).exists():
            part.unlink(missing_ok=True)


def restore(sim, path: str | Path) -> dict[str, np.ndarray]:
    """Continue ``sim`` from the checkpoint at ``path`` (collective under MPI: on the grid
    the checkpoint was written on, each rank reads its own part; otherwise each keeps what
    it owns of every part). Returns the checkpoint's extra arrays."""
    path = Path(path)
    try:
        return _restore(sim, path)
    except (ValueError, TypeError, KeyError, IndexError) as exc:  # arrays of the wrong dtype or shape, missing
        if str(path) in str(exc):
            raise
        raise ValueError(f"checkpoint {path} does not hold what this sqdem restores: {type(exc).__name__}: "
                         f"{exc}") from None  # fmt: skip


def _restore(sim, path: Path) -> dict[str, np.ndarray]:
    comm = sim.comm
    if not comm.parallel:
        _, snap, extra = read_checkpoint(path)
        restore_snapshot(sim, snap)
        return extra
    meta = _load(path, main=True)
    same_grid = "sim/parts" in meta and tuple(meta["sim/grid"]) == tuple(comm.dec.grid)
    if same_grid:  # this rank's part, and the slab boundaries it was written with
        _, snap, extra = _assemble(path, meta, [comm.rank], None)
        edges = np.split(meta["sim/edges"], np.cumsum(np.array(comm.dec.grid) + 1)[:-1])
        comm.set_edges(edges)
        restore_snapshot(sim, snap, share=True)
    else:  # another grid, or a one-process checkpoint: keep what this rank owns
        _, snap, extra = _assemble(path, meta, None, lambda part: owned_part(sim, part))
        restore_snapshot(sim, snap, share="sim/parts" in meta)
    return extra


def load_simulation(path: str | Path) -> Simulation:
    """The simulation a checkpoint file holds (or the latest checkpoint of an output
    folder), ready to continue (``sqdem.from_checkpoint``; also ``Simulation.from_checkpoint``)."""
    path = Path(path)
    if path.is_dir():
        found = latest_checkpoint(path)
        if found is None:
            raise ValueError(f"no checkpoint in {path}")
        path = found
    sim = Simulation(**read_config(path))
    restore(sim, path)
    return sim


def load_state(path: str | Path):
    """The :class:`sqdem.State` a checkpoint file holds, or the latest checkpoint's of an
    output folder: the same State that ``sim.state()`` gave when it was written."""
    return load_simulation(path).state()
