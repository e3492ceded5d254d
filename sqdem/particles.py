"""ParticleStore: structure-of-arrays per-particle state, the AtomVec of sqdem.

Rows ``[0, n_local)`` are the particles this process owns; rows
``[n_local, n_local + n_ghost)`` are ghosts (periodic images or copies from neighbouring
subdomains), appended by :meth:`unpack_border` and dropped by :meth:`clear_ghosts`.

Units (SI) and frames, per row:

=================  =======  ====  ============================================
field              dtype    comp  meaning
=================  =======  ====  ============================================
id                 int64    1     unique, stable across removals and migration
type               int32    1     particle template (user's group) index
material           int32    1     index into the simulation's material table
x                  float64  3     centre position, m, world
v                  float64  3     velocity, m/s, world
f                  float64  3     force, N, world
q                  float64  4     orientation (q0..q3), body -> world
angmom             float64  3     angular momentum L, kg m^2/s, world
omega              float64  3     angular velocity, rad/s, world
torque             float64  3     torque, N m, world
semi_axes          float64  3     a, b, c, m, body
blockiness         float64  2     e1, e2
density            float64  1     kg/m^3
mass               float64  1     kg
inertia            float64  3     principal moments Ixx, Iyy, Izz, kg m^2, body
bounding_radius    float64  1     circumscribed radius, m
travel             float64  1     motion since added, m: a bound on how far any point of
                                  the body has moved (sum over steps of the centre's
                                  displacement plus 2 |dq| bounding_radius; see
                                  sqdem.integrate), what the pair loop's motion bound reads
=================  =======  ====  ============================================

Mass properties are computed once, when a particle is added, never per step.

Communication packs (the note's communication layer) are float64 buffers, one row per
particle; integer fields travel bit-exactly as their int64 bit pattern (as LAMMPS'
``ubuf``), so every round trip is exact to the bit:

* forward: 8 doubles (x + shift, q, travel), 14 with velocities (then v, omega);
* reverse: 6 doubles (f, torque), added into the owners;
* border: what a ghost needs to take part in contacts (x + shift, q, v, omega, id, type,
  material, shape and mass properties, travel);
* exchange / restart: every field, including fields registered later with
  :meth:`add_field` (for example per-particle contact history).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .rotation import rotation_matrix
from .shape import Superquadric

__all__ = ["ParticleStore", "FORWARD_SLOTS", "FORWARD_VEL_SLOTS", "REVERSE_SLOTS"]

FORWARD_SLOTS = 8
FORWARD_VEL_SLOTS = 14
REVERSE_SLOTS = 6

_CORE_FIELDS: dict[str, tuple[type, int]] = {
    "id": (np.int64, 1),
    "type": (np.int32, 1),
    "material": (np.int32, 1),
    "x": (np.float64, 3),
    "v": (np.float64, 3),
    "f": (np.float64, 3),
    "q": (np.float64, 4),
    "angmom": (np.float64, 3),
    "omega": (np.float64, 3),
    "torque": (np.float64, 3),
    "semi_axes": (np.float64, 3),
    "blockiness": (np.float64, 2),
    "density": (np.float64, 1),
    "mass": (np.float64, 1),
    "inertia": (np.float64, 3),
    "bounding_radius": (np.float64, 1),
    "travel": (np.float64, 1),
}

#: core fields an older checkpoint may lack (restored as zeros)
_ADDED_LATER = ("travel",)

_BORDER_FIELDS = (
    "x", "q", "v", "omega", "id", "type", "material",
    "semi_axes", "blockiness", "density", "mass", "inertia", "bounding_radius", "travel",
)  # fmt: skip


# --- hot-path packs (every step): Numba kernels --------------------------------------------
@njit(cache=True, error_model="numpy")
def _pack_forward_kernel(idx, shift, x, q, travel, v, omega, with_velocity, out):
    for k in range(idx.shape[0]):
        i = idx[k]
        for d in range(3):
            out[k, d] = x[i, d] + shift[k, d]
        for d in range(4):
            out[k, 3 + d] = q[i, d]
        out[k, 7] = travel[i]
        if with_velocity:
            for d in range(3):
                out[k, 8 + d] = v[i, d]
                out[k, 11 + d] = omega[i, d]


@njit(cache=True, error_model="numpy")
def _unpack_forward_kernel(first, buf, x, q, travel, v, omega, with_velocity):
    for k in range(buf.shape[0]):
        i = first + k
        for d in range(3):
            x[i, d] = buf[k, d]
        for d in range(4):
            q[i, d] = buf[k, 3 + d]
        travel[i] = buf[k, 7]
        if with_velocity:
            for d in range(3):
                v[i, d] = buf[k, 8 + d]
                omega[i, d] = buf[k, 11 + d]


@njit(cache=True, error_model="numpy")
def _unpack_reverse_kernel(idx, buf, f, torque):
    for k in range(idx.shape[0]):
        i = idx[k]
        for d in range(3):
            f[i, d] += buf[k, d]
            torque[i, d] += buf[k, 3 + d]


class ParticleStore:
    """Structure-of-arrays particle state with amortised growth (see module docstring)."""

    def __init__(self, capacity: int = 64) -> None:
        self._schema: dict[str, tuple[type, int]] = dict(_CORE_FIELDS)
        self._capacity = max(int(capacity), 1)
        self._data: dict[str, np.ndarray] = {name: self._alloc(name, self._capacity) for name in self._schema}
        self.n_local = 0
        self.n_ghost = 0
        self.next_id = 0

    # -- storage ----------------------------------------------------------------------
    def _alloc(self, name: str, rows: int) -> np.ndarray:
        dtype, comp = self._schema[name]
        shape = (rows,) if comp == 1 else (rows, comp)
        return np.zeros(shape, dtype=dtype)

    @property
    def n_total(self) -> int:
        """Locals plus ghosts."""
        return self.n_local + self.n_ghost

    @property
    def capacity(self) -> int:
        return self._capacity

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(self._schema)

    def _reserve(self, rows: int) -> None:
        if rows <= self._capacity:
            return
        new_cap = max(rows, 2 * self._capacity)
        for name, old in self._data.items():
            arr = self._alloc(name, new_cap)
            arr[: self.n_total] = old[: self.n_total]
            self._data[name] = arr
        self._capacity = new_cap

    def add_field(self, name: str, dtype=np.float64, components: int = 1, fill=0) -> None:
        """Register an extra per-particle field (e.g. contact history slots). It travels
        with exchange and restart packs."""
        if name in self._schema:
            raise ValueError(f"field {name!r} already exists")
        self._schema[name] = (np.dtype(dtype).type, int(components))
        arr = self._alloc(name, self._capacity)
        arr[...] = fill
        self._data[name] = arr

    def array(self, name: str, ghosts: bool = False) -> np.ndarray:
        """View of a field over locals (or locals + ghosts); writes go to the store."""
        return self._data[name][: self.n_total if ghosts else self.n_local]

    def full(self, name: str) -> np.ndarray:
        """The whole backing array of a field (capacity rows), for kernels."""
        return self._data[name]

    def __getattr__(self, name: str) -> np.ndarray:
        # store.x, store.q, ... : views over locals and ghosts
        data = self.__dict__.get("_data")
        if data is not None and name in data:
            return data[name][: self.n_total]
        raise AttributeError(name)

    # -- add / remove -----------------------------------------------------------------------
    def add(
        self,
        shape: Superquadric,
        density: float,
        positions,
        orientations=None,
        velocities=None,
        angular_velocities=None,
        type_id: int = 0,
        material: int = 0,
        select=None,
    ) -> np.ndarray:
        """Append local particles of one shape; returns their new ids.

        positions (n, 3) m; orientations (n, 4) unit quaternions (default identity);
        velocities (n, 3) m/s; angular_velocities (n, 3) rad/s in the world frame.
        ``select`` (MPI runs): a function of the validated positions returning which rows
        this process keeps; all n rows get ids (the same on every rank) and all are returned.
        """
        if self.n_ghost:
            raise RuntimeError("clear ghosts before adding local particles")
        pos = _rows(positions, 3, "positions")
        n = len(pos)
        quat = _rows(orientations, 4, "orientations", n, default=(1.0, 0.0, 0.0, 0.0))
        norms = np.linalg.norm(quat, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-6):
            bad = int(np.argmax(np.abs(norms - 1.0)))
            raise ValueError(f"orientations[{bad}] has norm {norms[bad]!r}; orientations must be unit quaternions")
        quat = quat / norms[:, None]
        vel = _rows(velocities, 3, "velocities", n)
        omg = _rows(angular_velocities, 3, "angular_velocities", n)
        all_ids = np.arange(self.next_id, self.next_id + n, dtype=np.int64)
        kept_ids = all_ids
        if select is not None:
            keep = np.asarray(select(pos), dtype=bool)
            pos, quat, vel, omg, kept_ids = pos[keep], quat[keep], vel[keep], omg[keep], all_ids[keep]
        n = len(kept_ids)

        mass = shape.mass(density)
        inertia = shape.inertia(density)
        rot = rotation_matrix(quat)
        # L = R I R^T omega (world)
        ang = np.einsum("nij,j,nkj,nk->ni", rot, inertia, rot, omg)

        lo, hi = self.n_local, self.n_local + n
        self._reserve(hi)
        d = self._data
        d["id"][lo:hi] = kept_ids
        d["type"][lo:hi] = type_id
        d["material"][lo:hi] = material
        d["x"][lo:hi] = pos
        d["v"][lo:hi] = vel
        d["f"][lo:hi] = 0.0
        d["q"][lo:hi] = quat
        d["angmom"][lo:hi] = ang
        d["omega"][lo:hi] = omg
        d["torque"][lo:hi] = 0.0
        d["semi_axes"][lo:hi] = shape.semi_axes
        d["blockiness"][lo:hi] = shape.blockiness
        d["density"][lo:hi] = density
        d["mass"][lo:hi] = mass
        d["inertia"][lo:hi] = inertia
        d["bounding_radius"][lo:hi] = shape.bounding_radius
        d["travel"][lo:hi] = 0.0
        for name in self._schema.keys() - _CORE_FIELDS.keys():
            d[name][lo:hi] = 0
        self.n_local = hi
        self.next_id += len(all_ids)
        return all_ids

    def remove(self, local_indices) -> np.ndarray:
        """Remove local particles (order of the rest kept); returns the removed ids."""
        if self.n_ghost:
            raise RuntimeError("clear ghosts before removing local particles")
        idx = np.asarray(local_indices, dtype=np.int64)
        if idx.size == 0:
            return np.empty(0, dtype=np.int64)
        if idx.min() < 0 or idx.max() >= self.n_local:
            raise IndexError(f"local index out of range [0, {self.n_local})")
        keep = np.ones(self.n_local, dtype=bool)
        keep[idx] = False
        removed = self._data["id"][: self.n_local][~keep].copy()
        n_keep = int(keep.sum())
        for arr in self._data.values():
            arr[:n_keep] = arr[: self.n_local][keep]
        self.n_local = n_keep
        return removed

    def permute(self, order) -> None:
        """Reorder the local particles: row k becomes the old row order[k] (a permutation
        of range(n_local); ghosts must be cleared)."""
        if self.n_ghost:
            raise RuntimeError("clear ghosts before reordering local particles")
        order = np.asarray(order, dtype=np.int64)
        if order.shape != (self.n_local,):
            raise ValueError(f"order has shape {order.shape}; expected ({self.n_local},)")
        for arr in self._data.values():
            arr[: self.n_local] = arr[: self.n_local][order]

    def clear_ghosts(self) -> None:
        self.n_ghost = 0

    # -- forward / reverse (every step) ---------------------------------------------------
    def pack_forward(self, indices, shift=None, with_velocity: bool = False) -> np.ndarray:
        """(k, 7) doubles x + shift, q; (k, 13) with v, omega when ``with_velocity``.

        ``shift`` (m) is one (3,) periodic offset for all rows or a (k, 3) array."""
        idx = np.ascontiguousarray(indices, dtype=np.int64)
        out = np.empty((len(idx), FORWARD_VEL_SLOTS if with_velocity else FORWARD_SLOTS))
        d = self._data
        _pack_forward_kernel(idx, _shifts(shift, len(idx)), d["x"], d["q"], d["travel"], d["v"], d["omega"],
                             with_velocity, out)  # fmt: skip
        return out

    def unpack_forward(self, first: int, buf: np.ndarray) -> None:
        """Write a forward pack into rows first, first + 1, ... (ghost rows)."""
        buf = np.ascontiguousarray(buf, dtype=np.float64)
        if buf.shape[1] not in (FORWARD_SLOTS, FORWARD_VEL_SLOTS):
            raise ValueError(f"forward buffer has {buf.shape[1]} columns; expected {FORWARD_SLOTS} or "
                             f"{FORWARD_VEL_SLOTS}")  # fmt: skip
        if first + len(buf) > self.n_total:
            raise IndexError("forward buffer runs past the last ghost")
        d = self._data
        _unpack_forward_kernel(first, buf, d["x"], d["q"], d["travel"], d["v"], d["omega"],
                               buf.shape[1] == FORWARD_VEL_SLOTS)  # fmt: skip

    def pack_reverse(self, indices) -> np.ndarray:
        """(k, 6) doubles: force and torque of (ghost) rows, to send to their owners."""
        idx = np.asarray(indices, dtype=np.int64)
        return np.concatenate([self._data["f"][idx], self._data["torque"][idx]], axis=1)

    def unpack_reverse(self, indices, buf: np.ndarray) -> None:
        """Add a reverse pack's forces and torques into the given (owner) rows."""
        idx = np.ascontiguousarray(indices, dtype=np.int64)
        buf = np.ascontiguousarray(buf, dtype=np.float64)
        if buf.shape != (len(idx), REVERSE_SLOTS):
            raise ValueError(f"reverse buffer has shape {buf.shape}; expected ({len(idx)}, 6)")
        _unpack_reverse_kernel(idx, buf, self._data["f"], self._data["torque"])

    # -- border / exchange / restart (at re-neighbouring) -------------------------------------
    def _layout(self, names) -> list[tuple[str, int, int]]:
        """(name, first column, components) for each field of a pack."""
        cols, out = 0, []
        for name in names:
            comp = self._schema[name][1]
            out.append((name, cols, comp))
            cols += comp
        return out

    def _pack(self, names, idx: np.ndarray, shift: np.ndarray | None) -> np.ndarray:
        layout = self._layout(names)
        width = sum(comp for _, _, comp in layout)
        out = np.empty((len(idx), width))
        for name, col, comp in layout:
            values = self._data[name][idx].reshape(len(idx), comp)
            if name == "x" and shift is not None:
                values = values + shift
            if values.dtype.kind in "iu":
                values = values.astype(np.int64).view(np.float64)
            out[:, col : col + comp] = values
        return out

    def _unpack_rows(self, names, lo: int, buf: np.ndarray) -> None:
        layout = self._layout(names)
        width = sum(comp for _, _, comp in layout)
        if buf.ndim != 2 or buf.shape[1] != width:
            raise ValueError(f"buffer has shape {buf.shape}; expected (k, {width})")
        hi = lo + len(buf)
        for name, col, comp in layout:
            dtype = self._schema[name][0]
            values = np.ascontiguousarray(buf[:, col : col + comp])
            if np.dtype(dtype).kind in "iu":
                values = values.view(np.int64).astype(dtype)
            self._data[name][lo:hi] = values.reshape(self._data[name][lo:hi].shape)

    @property
    def border_fields(self) -> tuple[str, ...]:
        return _BORDER_FIELDS

    def pack_border(self, indices, shift=None) -> np.ndarray:
        """Everything a ghost copy needs, positions shifted by ``shift`` (m)."""
        idx = np.asarray(indices, dtype=np.int64)
        return self._pack(_BORDER_FIELDS, idx, _shifts(shift, len(idx)))

    def unpack_border(self, buf: np.ndarray) -> np.ndarray:
        """Append ghosts from a border pack; returns their row indices."""
        lo = self.n_total
        self._reserve(lo + len(buf))
        self._unpack_rows(_BORDER_FIELDS, lo, np.asarray(buf, dtype=np.float64))
        for name in ("f", "torque"):
            self._data[name][lo : lo + len(buf)] = 0.0
        self.n_ghost += len(buf)
        return np.arange(lo, lo + len(buf))

    def pack_exchange(self, indices) -> np.ndarray:
        """Every field of the given local rows (migration to another subdomain, restart)."""
        return self._pack(tuple(self._schema), np.asarray(indices, dtype=np.int64), None)

    def unpack_exchange(self, buf: np.ndarray) -> np.ndarray:
        """Append local particles from an exchange or restart pack; returns their rows."""
        if self.n_ghost:
            raise RuntimeError("clear ghosts before adding local particles")
        buf = np.asarray(buf, dtype=np.float64)
        lo = self.n_local
        self._reserve(lo + len(buf))
        self._unpack_rows(tuple(self._schema), lo, buf)
        self.n_local += len(buf)
        if len(buf):
            self.next_id = max(self.next_id, int(self._data["id"][lo : self.n_local].max()) + 1)
        return np.arange(lo, self.n_local)

    pack_restart = pack_exchange
    unpack_restart = unpack_exchange

    # -- checkpoints ---------------------------------------------------------------------------
    def snapshot(self, ghosts: bool = True) -> dict[str, np.ndarray]:
        """Every field over locals and ghosts (exact dtypes) plus the counters: what a
        checkpoint needs to continue bit-identically (registered extra fields included);
        locals only without ``ghosts``."""
        n = self.n_total if ghosts else self.n_local
        out = {f"field.{name}": arr[:n].copy() for name, arr in self._data.items()}
        out["counts"] = np.array([self.n_local, self.n_ghost if ghosts else 0, self.next_id], dtype=np.int64)
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Replace the contents by a :meth:`snapshot` (fields missing from it are refused;
        extra fields in it are registered)."""
        n_local, n_ghost, next_id = (int(v) for v in snap["counts"])
        names = [k[len("field.") :] for k in snap if k.startswith("field.")]
        missing = set(self._schema) - set(names) - set(_ADDED_LATER)
        if missing:
            raise ValueError(f"checkpoint lacks particle fields {sorted(missing)}")
        for name in names:
            arr = snap[f"field.{name}"]
            if name not in self._schema:
                self.add_field(name, arr.dtype, 1 if arr.ndim == 1 else arr.shape[1])
            elif arr.dtype.kind != self._data[name].dtype.kind or arr.shape[1:] != self._data[name].shape[1:]:
                raise ValueError(f"checkpoint particle field {name} is {arr.dtype} {arr.shape}; this sqdem's is "
                                 f"{self._data[name].dtype} (n{', ' if arr.ndim > 1 else ''}"
                                 f"{', '.join(map(str, self._data[name].shape[1:]))})")  # fmt: skip
        self.n_local, self.n_ghost = 0, 0
        self._reserve(n_local + n_ghost)
        for name in _ADDED_LATER:
            self._data[name][: n_local + n_ghost] = 0  # (no motion bounds held in an older checkpoint)
        for name in names:
            self._data[name][: n_local + n_ghost] = snap[f"field.{name}"]
        self.n_local, self.n_ghost, self.next_id = n_local, n_ghost, next_id


def _rows(values, width: int, name: str, n: int | None = None, default=None) -> np.ndarray:
    """Validate an (n, width) per-particle input array (None -> default or zeros)."""
    if values is None:
        if n is None:
            raise ValueError(f"{name} is required")
        out = np.zeros((n, width))
        if default is not None:
            out[:] = default
        return out
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width or (n is not None and arr.shape[0] != n):
        expected = f"({n if n is not None else 'n'}, {width})"
        raise ValueError(f"{name} has shape {np.shape(values)}; expected {expected}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


def _shifts(shift, k: int) -> np.ndarray:
    if shift is None:
        return np.zeros((k, 3))
    s = np.asarray(shift, dtype=float)
    if s.shape == (3,):
        return np.broadcast_to(s, (k, 3)).copy()
    if s.shape != (k, 3):
        raise ValueError(f"shift has shape {s.shape}; expected (3,) or ({k}, 3)")
    return np.ascontiguousarray(s)
