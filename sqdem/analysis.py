"""Measurements of a packing: solid fraction, contacts, stress, orientational order
(docs/analysis.md).

Every function takes a :class:`Packing`: the particles' positions, orientations and
shapes, the box, and (when it came from a simulation) that step's contacts. Build one
with ``Packing.of(sim)`` (collective under MPI: every rank gets all particles and
contacts), of a ``State`` with ``Packing.of_state(state, sim)`` (no contacts), of a run's
checkpoint with ``sqdem.io.analyze.load_packing(path)``, or of its output frames with
``sqdem.io.analyze.load_series(run_dir)`` (no contacts).

* :func:`solid_fraction`: the solid fraction of a region (sqdem.insert Box, Cylinder,
  Sphere). Particles wholly inside count their exact volume, particles wholly outside
  nothing, and the cut ones the share of uniform points in them (drawn with the exact
  inside-outside function) that fall in the region. It returns the value and the standard
  error of that sampling. In a periodic box, points are wrapped into the box.
* :func:`coordination`: the mean contact number Z = 2 C / N, with rattlers (particles with
  fewer than ``min_contacts`` contacts, removed repeatedly) excluded or not, and its
  distribution.
* :func:`fabric`: the fabric tensor <n n> of the contact normals.
* :func:`force_distribution`: P(f / <f>) of the normal forces.
* :func:`stress`: the stress tensor of the box from the contact virial and the kinetic
  part, positive in compression.
* :func:`nematic_order`: S2 and its director for a body axis; :func:`cubatic_order`: P4;
  :func:`orientation_histogram`: the distribution of a body axis's angle to a direction.
* profiles: :func:`solid_fraction_profile` (slabs along an axis), :func:`radial_profile`
  (annuli of a cylinder), :func:`velocity_profile` (mean velocity and granular temperature
  per slab); :func:`bed_height` (from the solid volume and the bulk solid fraction);
  :func:`mass_flow` through a plane between two packings, :func:`mass_on_side` of one (its
  time series: :func:`discharge_rate`); :func:`angle_of_repose` of a
  heap or a slope (a straight line fitted to its free surface's tops).
* :func:`summary`: what ``sqdem analyze`` writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .contact.support import support_world
from .insert.regions import Box, Cylinder, Region
from .rotation import rotation_matrix
from .shape import Superquadric

__all__ = ["Packing", "Measurement", "solid_fraction", "solid_fraction_profile", "radial_profile",
           "velocity_profile", "bed_height", "mass_flow", "mass_on_side", "discharge_rate", "angle_of_repose",
           "coordination", "fabric", "orientation_histogram",
           "force_distribution", "stress", "nematic_order", "cubatic_order", "summary"]  # fmt: skip

#: default number of uniform points drawn in each particle the region's boundary cuts
SAMPLES_PER_CUT_PARTICLE = 4096
#: rattlers: particles with fewer contacts than this (d + 1 in 3-D: the fewest that can hold
#: a frictionless particle in place against any load; O'Hern et al. 2003), removed repeatedly
RATTLER_CONTACTS = 4
#: the same for frictional particles, which two contacts can hold (the criterion of
#: frictional packing studies, e.g. Silbert 2010)
FRICTIONAL_RATTLER_CONTACTS = 2
#: the angle of repose's fit: the surface's bins whose tops lie between these fractions of
#: the way from its lowest to its highest top (the apex's cap and the foot's run-out left
#: out, as in the usual heap-image methods), and the fewest such bins a fit needs
REPOSE_FIT_RANGE = (0.2, 0.8)
REPOSE_MIN_BINS = 4


@dataclass(frozen=True)
class Measurement:
    """A measured value and its standard error (0 where it is exact)."""

    value: float
    error: float


def _rows_of(ids, wanted) -> np.ndarray:
    """The index in ``ids`` of each of the ``wanted`` ids (-1 where absent), by binary search."""
    ids, wanted = np.asarray(ids, dtype=np.int64), np.asarray(wanted, dtype=np.int64)
    if not len(ids):
        return np.full(len(wanted), -1, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    rows = order[np.minimum(np.searchsorted(ids, wanted, sorter=order), len(order) - 1)]
    return np.where(ids[rows] == wanted, rows, -1)


#: the contact table's columns a Packing of an MPI run holds (gathered from every rank: its
#: rows and pair indices are one rank's, the ids everyone's)
GATHERED_CONTACT_KEYS = ("ids_i", "ids_j", "overlap", "normal", "point", "force", "force_vector")


@dataclass
class Packing:
    """Particles (rows ordered by id): ``ids``, ``positions`` (m), ``orientations`` (unit
    quaternions w, x, y, z), ``kinds`` (index into ``shapes``), ``masses`` (kg),
    ``velocities`` (m/s); the box ``lo``, ``hi`` (m) and ``periodic``; ``contacts`` (the
    simulation's contact dict, or None; of an MPI run, every rank's, GATHERED_CONTACT_KEYS),
    ``wall_contact_ids`` (each wall contact's particle id, or None); ``contact_virial``
    (N m, 3 x 3: the sum over the particle contacts of f (x_j - x_i), f the force on j, or
    None: worked out from ``contacts``), summed over the MPI ranks by ``Packing.of``."""

    ids: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    kinds: np.ndarray
    shapes: list[Superquadric]
    lo: np.ndarray
    hi: np.ndarray
    periodic: np.ndarray
    masses: np.ndarray | None = None
    velocities: np.ndarray | None = None
    contacts: dict | None = None
    wall_contact_ids: np.ndarray | None = None  # the particle id of each wall contact
    contact_virial: np.ndarray | None = None

    @classmethod
    def of(cls, sim) -> Packing:
        """The packing of a Simulation now (a checkpoint's: sqdem.io.analyze.load_packing);
        collective under MPI (every rank gets every particle and contact)."""
        rows = sim._local_rows(("ids", "id"), ("positions", "x"), ("orientations", "q"), ("kinds", "type"),
                               ("masses", "mass"), ("velocities", "v"))  # fmt: skip
        rows = sim.comm.gather_by_id(rows)
        order = np.argsort(rows["ids"], kind="stable")
        rows = {k: v[order] for k, v in rows.items()}
        contacts, walls = sim.contacts, np.asarray(sim.wall_contacts["ids"], dtype=np.int64)
        if sim.comm.parallel:  # every rank's contacts (each pair is one rank's), by the ids
            contacts = sim.comm.allgather({k: np.asarray(contacts[k]) for k in GATHERED_CONTACT_KEYS})
            walls = sim.comm.allgather({"ids": walls})["ids"]
        dom = sim.domain
        return cls(rows["ids"], rows["positions"], rows["orientations"], rows["kinds"].astype(np.int64),
                   list(sim.shapes), dom.lo.copy(), dom.hi.copy(), np.asarray(dom.periodic, dtype=bool),
                   rows["masses"], rows["velocities"], contacts, walls, _contact_virial(sim))  # fmt: skip

    @classmethod
    def of_state(cls, state, sim) -> Packing:
        """The packing of a ``State`` (sim.state(), sqdem.load_state: poses and velocities
        only), its particles' shapes, masses and box taken from ``sim`` (the simulation it
        came from, now or later: a particle of the state that ``sim`` no longer holds is an
        error naming it); no contacts. Collective under MPI."""
        rows = sim.comm.gather_by_id(sim._local_rows(("ids", "id"), ("kinds", "type"), ("masses", "mass")))
        found = _rows_of(rows["ids"], state.ids)
        if np.any(found < 0):
            missing = np.asarray(state.ids)[found < 0]
            raise ValueError(f"state particle id {int(missing[0])} is not in the simulation ({len(missing)} of "
                             f"{len(found)} are not): give the simulation the state came from")  # fmt: skip
        dom = sim.domain
        return cls(np.asarray(state.ids, dtype=np.int64), np.asarray(state.positions, dtype=float),
                   np.asarray(state.orientations, dtype=float), rows["kinds"][found].astype(np.int64),
                   list(sim.shapes), dom.lo.copy(),
                   dom.hi.copy(), np.asarray(dom.periodic, dtype=bool), rows["masses"][found],
                   np.asarray(state.velocities, dtype=float))  # fmt: skip

    @property
    def volumes(self) -> np.ndarray:
        """Each particle's volume (m^3, exact)."""
        return np.array([sh.volume for sh in self.shapes])[self.kinds]

    @property
    def bounding_radii(self) -> np.ndarray:
        return np.array([sh.bounding_radius for sh in self.shapes])[self.kinds]

    def _wrap(self, points: np.ndarray) -> np.ndarray:
        length = self.hi - self.lo
        out = points.copy()
        for d in np.flatnonzero(self.periodic):
            out[..., d] = self.lo[d] + np.mod(out[..., d] - self.lo[d], length[d])
        return out

    def rows_of(self, ids) -> np.ndarray:
        """The rows of particle ``ids`` (-1 for an id not in the packing), by binary search."""
        return _rows_of(self.ids, ids)

    def _contacts(self) -> dict:
        if self.contacts is None:
            raise ValueError("this packing has no contacts (made without a simulation, or from an output frame): "
                             "measure contacts on a simulation or a checkpoint")  # fmt: skip
        return self.contacts


def solid_fraction(packing: Packing, region: Region, samples: int = SAMPLES_PER_CUT_PARTICLE,
                   seed: int = 0) -> Measurement:  # fmt: skip
    """The solid fraction of ``region`` and its standard error (see the module docstring)."""
    if not isinstance(region, Region):
        raise ValueError(f"region = {region!r} must be a sqdem.insert Box, Cylinder or Sphere")
    samples = int(samples)
    if samples < 16:
        raise ValueError(f"samples = {samples} is out of range: it must be >= 16 per cut particle")
    x, r = packing.positions, packing.bounding_radii
    inside = region.contains(x, margin=r)
    outside = region.excludes(x, margin=r)
    if packing.periodic.any():  # (a particle across a periodic face is sampled, its points wrapped)
        near = np.zeros(len(x), dtype=bool)
        for d in np.flatnonzero(packing.periodic):
            near |= (x[:, d] - packing.lo[d] < r) | (packing.hi[d] - x[:, d] < r)
        inside &= ~near
        outside &= ~near
    volumes = packing.volumes
    total, variance = float(volumes[inside].sum()), 0.0
    rng = np.random.default_rng(seed)
    for i in np.flatnonzero(~inside & ~outside):
        shape = packing.shapes[packing.kinds[i]]
        semi = np.asarray(shape.semi_axes)
        body = (rng.random((samples, 3)) * 2.0 - 1.0) * semi
        body = body[shape.inside_outside(body) < 1.0]
        if not len(body):
            continue
        world = packing._wrap(x[i] + body @ rotation_matrix(packing.orientations[i]).T)
        share = float(np.mean(region.contains(world)))
        total += volumes[i] * share
        variance += volumes[i] ** 2 * share * (1.0 - share) / len(body)
    return Measurement(total / region.volume, math.sqrt(variance) / region.volume)


def _rattler_free(n: int, i: np.ndarray, j: np.ndarray, min_contacts: int, walls: np.ndarray) -> np.ndarray:
    """Which of n particles remain when those with fewer than min_contacts contacts (among
    the remaining, and with walls: ``walls`` per particle) are removed repeatedly."""
    keep = np.ones(n, dtype=bool)
    while True:
        live = keep[i] & keep[j]
        count = np.bincount(i[live], minlength=n) + np.bincount(j[live], minlength=n) + walls
        drop = keep & (count < min_contacts)
        if not drop.any():
            return keep
        keep &= ~drop


def _contact_pairs(packing: Packing) -> tuple[np.ndarray, np.ndarray]:
    c = packing._contacts()
    return packing.rows_of(c["ids_i"]), packing.rows_of(c["ids_j"])


def coordination(packing: Packing, rattlers: bool = False, min_contacts: int = RATTLER_CONTACTS) -> dict:
    """Particle-particle contacts: {"z": mean contact number 2 C / N, "particles": N,
    "contacts": C, "wall_contacts": those of the N with walls, "rattlers": particles
    removed, "histogram": counts of particles with 0, 1, 2, ... particle contacts}; with
    ``rattlers`` False (the default) the rattlers are removed first (particles with fewer
    than ``min_contacts`` contacts, walls' included, repeatedly)."""
    i, j = _contact_pairs(packing)
    n = len(packing.ids)
    walls = np.zeros(n, dtype=np.int64)
    if packing.wall_contact_ids is not None and len(packing.wall_contact_ids):
        walls = np.bincount(packing.rows_of(packing.wall_contact_ids), minlength=n)
    keep = np.ones(n, dtype=bool) if rattlers else _rattler_free(n, i, j, min_contacts, walls)
    live = keep[i] & keep[j]
    count = np.bincount(i[live], minlength=n) + np.bincount(j[live], minlength=n)
    m = int(keep.sum())
    return {"z": 2.0 * int(live.sum()) / m if m else 0.0, "particles": m, "contacts": int(live.sum()),
            "wall_contacts": int(walls[keep].sum()), "rattlers": n - m,
            "histogram": np.bincount(count[keep], minlength=1)}  # fmt: skip


def fabric(packing: Packing) -> np.ndarray:
    """The fabric tensor (3 x 3) <n n> over the particle-particle contacts' normals (trace
    1; isotropic: I / 3)."""
    n = packing._contacts()["normal"]
    if not len(n):
        raise ValueError("there are no contacts")
    return n.T @ n / len(n)


def force_distribution(packing: Packing, bins: int = 40, top: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """P(f / <f>): (bin centres, probability densities) of the normal forces over [0, top]
    in ``bins`` bins (densities of the whole set: the part above ``top`` is left out)."""
    f = np.abs(packing._contacts()["force"])
    if not len(f) or not f.mean() > 0.0:
        raise ValueError("there are no loaded contacts")
    edges = np.linspace(0.0, top, bins + 1)
    counts, _ = np.histogram(f / f.mean(), edges)
    return 0.5 * (edges[1:] + edges[:-1]), counts / (len(f) * np.diff(edges))


def _contact_virial(sim) -> np.ndarray:
    """Sum over the simulation's particle contacts of f (x_j - x_i) (N m, 3 x 3), f the
    force on j and x_j the position of the row it was computed with (a ghost: the periodic
    image or the other rank's copy), summed over the ranks (collective): each pair is one
    rank's (the pair list's rule), so the sum is the whole box's."""
    c = sim.contacts
    x = sim.store.array("x", ghosts=True)
    branch = x[c["rows_j"]] - x[c["rows_i"]]
    return np.asarray(sim.comm.sum(c["force_vector"].T @ branch), dtype=float).reshape(3, 3)


def stress(packing: Packing) -> np.ndarray:
    """The stress tensor (3 x 3, Pa, positive in compression) of the whole box:
    (sum over contacts of f (x_j - x_i), f the force on j, the branch vector the minimum
    image; plus sum of m v v) / V. Walls' forces are not in it: use it for periodic boxes.
    Under MPI too (Packing.of sums the contacts' part over the ranks)."""
    length = packing.hi - packing.lo
    if packing.contact_virial is not None:
        contact = packing.contact_virial
    else:
        c = packing._contacts()
        i, j = _contact_pairs(packing)
        branch = packing.positions[j] - packing.positions[i]
        for d in np.flatnonzero(packing.periodic):
            branch[:, d] -= length[d] * np.round(branch[:, d] / length[d])
        contact = c["force_vector"].T @ branch  # (a repulsive f on j points along the branch: compression > 0)
    kinetic = np.zeros((3, 3))
    if packing.velocities is not None and packing.masses is not None:
        v = packing.velocities - np.average(packing.velocities, axis=0, weights=packing.masses)
        kinetic = (packing.masses[:, None] * v).T @ v
    return (contact + kinetic) / float(np.prod(length))


def _body_axes(packing: Packing) -> np.ndarray:
    """(n, 3, 3): each particle's body axes (columns) in the world."""
    return rotation_matrix(packing.orientations)


def nematic_order(packing: Packing, axis: int = 2) -> tuple[float, np.ndarray]:
    """(S2, director): the largest eigenvalue of Q = <3/2 u u - I/2> over the particles'
    body axis ``axis`` (0, 1, 2: the a, b, c semi-axis), and its eigenvector. S2 = 1 when
    all are aligned; for N uniformly random axes it is of order 1/sqrt(N)."""
    u = _body_axes(packing)[:, :, axis]
    q = 1.5 * (u.T @ u) / len(u) - 0.5 * np.eye(3)
    values, vectors = np.linalg.eigh(q)
    return float(values[-1]), vectors[:, -1]


def orientation_histogram(packing: Packing, axis: int = 2, direction=(0.0, 0.0, 1.0),
                          bins: int = 18) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The distribution of the angle theta between each particle's body ``axis`` (0, 1, 2:
    x, y, z) and ``direction``, as |cos theta| (a body axis has no sign) in ``bins`` equal
    bins of [0, 1]: (edges, density, counts), the density normalised to a mean of 1, which
    is what uniformly random orientations give (|cos theta| is then uniform); axes along
    the direction fall in the last bin, across it in the first."""
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.linalg.norm(d) > 0.0:
        raise ValueError(f"direction = {np.asarray(direction).tolist()!r} must not be zero (three numbers)")
    if axis not in (0, 1, 2):
        raise ValueError(f"axis = {axis!r} must be 0, 1 or 2 (the body x, y or z axis)")
    cosine = np.abs(_body_axes(packing)[:, :, axis] @ (d / np.linalg.norm(d)))
    edges = np.linspace(0.0, 1.0, int(bins) + 1)
    counts = np.histogram(np.minimum(cosine, 1.0), edges)[0]
    density = counts / max(len(cosine), 1) * int(bins)
    return edges, density, counts


def cubatic_order(packing: Packing, seed: int = 0) -> tuple[float, np.ndarray]:
    """(P4, direction): the cubatic order max over unit n of 1/(14 N) sum_i sum_k
    (35 (u_ik.n)^4 - 30 (u_ik.n)^2 + 3) over each particle's three body axes u_ik: 1 for
    cubes all aligned, 0 on average for uniformly random ones. The maximum is searched from
    every particle's axes and 200 random directions, then refined (SciPy)."""
    from scipy.optimize import minimize

    axes = _body_axes(packing).transpose(0, 2, 1).reshape(-1, 3)  # every body axis, as rows

    def p4(n):
        n = n / np.linalg.norm(n)
        c = axes @ n
        return float(np.sum(35.0 * c**4 - 30.0 * c**2 + 3.0)) / (14.0 * len(packing.ids))

    rng = np.random.default_rng(seed)
    candidates = np.vstack([axes[: 3 * min(len(packing.ids), 300)], rng.standard_normal((200, 3))])
    best = max(candidates, key=p4)
    result = minimize(lambda n: -p4(n), best, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12})
    n = result.x / np.linalg.norm(result.x)
    return p4(n), n


Profile = tuple[np.ndarray, np.ndarray, np.ndarray]  # (bin centres (m), values, standard errors)


def solid_fraction_profile(packing: Packing, axis: int, edges, box: Region | None = None,
                           samples: int = SAMPLES_PER_CUT_PARTICLE) -> Profile:  # fmt: skip
    """The solid fraction of slabs along ``axis`` (0, 1, 2) between ``edges`` (m), each the
    slab of ``box`` (a Box; default the simulation box) there: (centres, values, errors)."""
    edges = np.asarray(edges, dtype=float)
    lo, hi = (box.lo, box.hi) if box is not None else (packing.lo, packing.hi)
    values, errors = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        slab_lo, slab_hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        slab_lo[axis], slab_hi[axis] = a, b
        m = solid_fraction(packing, Box(slab_lo, slab_hi), samples)
        values.append(m.value)
        errors.append(m.error)
    return 0.5 * (edges[1:] + edges[:-1]), np.array(values), np.array(errors)


def radial_profile(packing: Packing, center, axis, length: float, edges,
                   samples: int = SAMPLES_PER_CUT_PARTICLE) -> Profile:  # fmt: skip
    """The solid fraction of annuli of a cylinder (``center``, ``axis``, ``length``) between
    radii ``edges`` (m, increasing, the first >= 0): each the difference of the cylinders'
    solid volumes (centres, values, errors; the errors of the two added in quadrature)."""
    edges = np.asarray(edges, dtype=float)
    solid, error = [], []
    for r in edges:
        if r <= 0.0:
            solid.append(0.0)
            error.append(0.0)
            continue
        cylinder = Cylinder(center, axis, r, length)
        m = solid_fraction(packing, cylinder, samples)
        solid.append(m.value * cylinder.volume)
        error.append(m.error * cylinder.volume)
    ring = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2) * length
    values = np.diff(solid) / ring
    errors = np.hypot(error[1:], error[:-1]) / ring
    return 0.5 * (edges[1:] + edges[:-1]), values, errors


def velocity_profile(packing: Packing, axis: int, edges) -> dict[str, np.ndarray]:
    """Per slab along ``axis`` between ``edges`` (m), of the particles whose centre is in
    it: "centres", "count", the mass-weighted mean "velocity" (m/s, (n, 3)) and the
    granular "temperature" <|v - v_mean|^2> / 3 (m^2/s^2, mass-weighted); NaN where empty."""
    if packing.velocities is None or packing.masses is None:
        raise ValueError("this packing has no velocities")
    edges = np.asarray(edges, dtype=float)
    slab = np.digitize(packing.positions[:, axis], edges) - 1
    n = len(edges) - 1
    count = np.zeros(n, dtype=np.int64)
    mean = np.full((n, 3), np.nan)
    temperature = np.full(n, np.nan)
    for k in range(n):
        rows = slab == k
        count[k] = int(rows.sum())
        if count[k]:
            m, v = packing.masses[rows], packing.velocities[rows]
            mean[k] = np.average(v, axis=0, weights=m)
            temperature[k] = float(np.average(np.sum((v - mean[k]) ** 2, axis=1), weights=m)) / 3.0
    return {"centres": 0.5 * (edges[1:] + edges[:-1]), "count": count, "velocity": mean, "temperature": temperature}


def bed_height(packing: Packing, axis: int = 2, samples: int = 1024) -> Measurement:
    """The height (m, from the box's lower face along ``axis``) of a bed that spans the box
    across: its solid volume over (the box's cross-section times its bulk solid fraction),
    the bulk measured in the slab between the 25th and 75th percentiles of the centres'
    heights. Exact for a lattice bed whose bulk slab is whole layers; the error is the bulk
    fraction's."""
    heights = packing.positions[:, axis]
    z25, z75 = np.percentile(heights, [25.0, 75.0])
    if not z75 > z25:
        raise ValueError("the bed is one layer thick: its bulk solid fraction is not defined")
    lo, hi = packing.lo.copy(), packing.hi.copy()
    lo[axis], hi[axis] = z25, z75
    bulk = solid_fraction(packing, Box(lo, hi), samples)
    area = float(np.prod(np.delete(packing.hi - packing.lo, axis)))
    height = float(packing.volumes.sum()) / (area * bulk.value)
    return Measurement(height, height * bulk.error / bulk.value)


def mass_flow(before: Packing, after: Packing, point, normal) -> float:
    """The mass (kg) that crossed the plane through ``point`` with unit ``normal`` towards
    its negative side between two packings of the same run (by particle id, centres): mass
    whose centre went from the positive to the negative side, less the reverse; particles
    gone from ``after`` (left the box) count as crossed if they were on the positive side.
    Divide by the time between the two for the rate."""
    if before.masses is None:
        raise ValueError("the packing has no masses")
    above_before = _on_positive_side(before.positions, point, normal)
    rows = after.rows_of(before.ids)
    above_after = np.zeros(len(rows), dtype=bool)
    found = rows >= 0
    above_after[found] = _on_positive_side(after.positions[rows[found]], point, normal)
    down, up = above_before & ~above_after, ~above_before & above_after
    return float(before.masses[down].sum() - before.masses[up].sum())


def mass_on_side(positions, masses, point, normal) -> float:
    """The mass (kg) of the particles whose centre lies on the positive side of the plane
    through ``point`` (m) with ``normal`` (positions (n, 3) m, masses (n,) kg: a packing's,
    or one process's particles, summed over the ranks). Followed in time (a case's
    [analysis] flow, flow.csv) its decrease is the mass that crossed the plane towards
    -normal, exactly, where no particle reaches or leaves that side otherwise."""
    return float(np.asarray(masses, dtype=float)[_on_positive_side(positions, point, normal)].sum())


def _on_positive_side(positions, point, normal) -> np.ndarray:
    """Whether each centre (n, 3) lies on the side of the plane through ``point`` that
    ``normal`` points to (on the plane: yes)."""
    n = np.asarray(normal, dtype=float)
    return (np.asarray(positions, dtype=float) - np.asarray(point, dtype=float)) @ (n / np.linalg.norm(n)) >= 0.0


#: a discharge's steady part: the rate is fitted while the mass that has left is between these
#: fractions of all that left (the start-up as the outlet opens and the hopper's emptying left
#: out, as hopper_discharge.py does for the particle count)
DISCHARGE_FIT_RANGE = (0.2, 0.8)
#: the fewest samples in that window (a line and its error: np.polyfit's covariance needs 4)
DISCHARGE_MIN_SAMPLES = 4


def discharge_rate(times, mass_on_side_kg, fit_range=DISCHARGE_FIT_RANGE) -> dict:
    """The steady mass flow (kg/s) out of a side of a plane, from the time series of the
    mass on it (``mass_on_side``): the slope of a least-squares line through the samples
    whose mass gone (the first sample's less theirs) lies within ``fit_range`` of the total
    gone, with its standard error. Returns {"rate_kg_s", "rate_error_kg_s", "mass_gone_kg",
    "fit_window_s": [t0, t1], "samples"}; a ValueError where fewer than
    DISCHARGE_MIN_SAMPLES fall in the window (nothing has flowed yet, or too few thermo
    lines)."""
    t = np.asarray(times, dtype=float)
    m = np.asarray(mass_on_side_kg, dtype=float)
    gone = m[0] - m
    total = float(gone.max()) if len(gone) else 0.0
    window = (gone >= fit_range[0] * total) & (gone <= fit_range[1] * total) & (total > 0.0)
    if int(window.sum()) < DISCHARGE_MIN_SAMPLES:
        raise ValueError(f"the flow has {int(window.sum())} samples between {fit_range[0]:.0%} and "
                         f"{fit_range[1]:.0%} of the {total:.3g} kg gone: at least {DISCHARGE_MIN_SAMPLES} are needed "
                         "(more thermo lines, or a longer run)")  # fmt: skip
    (slope, _), cov = np.polyfit(t[window], m[window], 1, cov=True)
    return {"rate_kg_s": float(-slope), "rate_error_kg_s": float(math.sqrt(max(cov[0, 0], 0.0))),
            "mass_gone_kg": total, "fit_window_s": [float(t[window][0]), float(t[window][-1])],
            "samples": int(window.sum())}  # fmt: skip


@njit(cache=True, error_model="numpy")
def _tops(x, q, semi_axes, blockiness, ux, uy, uz):
    """Each particle's highest point along the unit u: its centre's height plus its exact
    support extent h(u) (m)."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        s = (semi_axes[i, 0], semi_axes[i, 1], semi_axes[i, 2], blockiness[i, 0], blockiness[i, 1])
        h = support_world((q[i, 0], q[i, 1], q[i, 2], q[i, 3]), s, ux, uy, uz)[3]
        out[i] = x[i, 0] * ux + x[i, 1] * uy + x[i, 2] * uz + h
    return out


def angle_of_repose(packing: Packing, up=(0.0, 0.0, 1.0), center=None, direction=None, bin_width: float | None = None,
                    fit_range=REPOSE_FIT_RANGE) -> Measurement:  # fmt: skip
    """The angle of repose (degrees) of a heap's free surface and its standard error.

    The surface: each particle's top along ``up`` (its exact highest point: centre plus
    support extent); the horizontal distance r of each particle from the vertical line
    through ``center`` (m; default: the particles' centroid) for a conical heap, or its
    coordinate along the horizontal ``direction`` (a slope: a heap against a wall, a pile
    across a periodic box; the angle is then that of the descent along ±direction); in bins
    of ``bin_width`` (m; default: the particles' largest bounding diameter) the highest
    top. A straight line is fitted by least squares to the bins whose tops lie within
    ``fit_range`` of the way from the lowest top to the highest (REPOSE_FIT_RANGE), and the
    angle is atan(|slope|); its error from the slope's standard error. A heap with fewer
    than REPOSE_MIN_BINS such bins is an error naming the bin count."""
    if not len(packing.ids):
        raise ValueError("the packing has no particles: it has no angle of repose")
    u = np.asarray(up, dtype=float)
    if u.shape != (3,) or not np.linalg.norm(u) > 0.0:
        raise ValueError(f"up = {np.asarray(up).tolist()!r} must be a nonzero 3-vector")
    u = u / np.linalg.norm(u)
    lo_f, hi_f = (float(v) for v in fit_range)
    if not 0.0 <= lo_f < hi_f <= 1.0:
        raise ValueError(f"fit_range = {[lo_f, hi_f]!r} must satisfy 0 <= low < high <= 1")
    semi = np.array([sh.semi_axes for sh in packing.shapes], dtype=float)[packing.kinds]
    blocky = np.array([sh.blockiness for sh in packing.shapes], dtype=float)[packing.kinds]
    x = np.ascontiguousarray(packing.positions, dtype=float)
    tops = _tops(x, np.ascontiguousarray(packing.orientations, dtype=float), semi, blocky, *u)
    across = x - np.outer(x @ u, u)  # the centres' horizontal parts
    if direction is None:
        c = across.mean(axis=0) if center is None else np.asarray(center, dtype=float)
        c = c - (c @ u) * u
        r = np.linalg.norm(across - c, axis=1)
    else:
        d = np.asarray(direction, dtype=float)
        d = d - (d @ u) * u
        if d.shape != (3,) or not np.linalg.norm(d) > 0.0:
            raise ValueError(f"direction = {np.asarray(direction).tolist()!r} must be a 3-vector not along up")
        r = across @ (d / np.linalg.norm(d))
    width = float(2.0 * packing.bounding_radii.max()) if bin_width is None else float(bin_width)
    if not (math.isfinite(width) and width > 0.0):
        raise ValueError(f"bin_width = {width!r} m must be finite and > 0")
    slot = np.floor((r - r.min()) / width).astype(np.int64)
    highest = np.full(int(slot.max()) + 1, -np.inf)
    np.maximum.at(highest, slot, tops)
    filled = np.isfinite(highest)
    centres = r.min() + (np.arange(len(highest)) + 0.5) * width
    low, high = highest[filled].min(), highest[filled].max()
    chosen = filled & (highest >= low + lo_f * (high - low)) & (highest <= low + hi_f * (high - low))
    if chosen.sum() < REPOSE_MIN_BINS:
        raise ValueError(f"the heap's surface has {int(chosen.sum())} bins within fit_range {[lo_f, hi_f]!r}: "
                         f"a fit needs at least {REPOSE_MIN_BINS} (a smaller bin_width, or a larger heap)")  # fmt: skip
    rs, hs = centres[chosen], highest[chosen]
    (slope, _), residuals = np.polyfit(rs, hs, 1, full=True)[:2]
    dof = len(rs) - 2
    spread = float(np.sum((rs - rs.mean()) ** 2))
    slope_error = math.sqrt(float(residuals[0]) / dof / spread) if dof > 0 and len(residuals) else 0.0
    angle = math.degrees(math.atan(abs(slope)))
    return Measurement(angle, math.degrees(slope_error / (1.0 + slope * slope)))


def summary(packing: Packing, gravity=(0.0, 0.0, -9.81), samples: int = 1024) -> dict:
    """What ``sqdem analyze`` reports of a packing (JSON-compatible): the particles, the
    solid fraction of the box (the volume fraction of all particles), the bed height and a
    solid fraction profile along gravity (or z), the coordination number with and without
    rattlers and the fabric tensor, the nematic order of each body axis,
    the distribution of the body z axis's angle to the vertical (against gravity, or z) and
    the cubatic order, and the angle of repose of the free surface, against gravity (0 for
    a flat bed; left out where the surface has too few bins to fit)."""
    g = np.asarray(gravity, dtype=float)
    axis = int(np.argmax(np.abs(g))) if np.any(g) else 2
    up = -g if np.any(g) else np.array([0.0, 0.0, 1.0])  # (the orientation histogram's and the heap's)
    out: dict = {"particles": int(len(packing.ids)),
                 "box_solid_fraction": float(packing.volumes.sum() / np.prod(packing.hi - packing.lo))}  # fmt: skip
    if not len(packing.ids):
        return out
    edges = np.linspace(packing.lo[axis], packing.hi[axis], 41)
    centres, values, errors = solid_fraction_profile(packing, axis, edges, samples=samples)
    out["profile_axis"] = "xyz"[axis]
    out["profile"] = {"centre_m": centres.tolist(), "solid_fraction": values.tolist(), "error": errors.tolist()}
    if len(packing.ids) >= 8:
        try:
            height = bed_height(packing, axis, samples)
            out["bed_height_m"], out["bed_height_error_m"] = height.value, height.error
        except ValueError:  # (one layer)
            pass
    if packing.contacts is not None:
        with_r, without = coordination(packing, rattlers=True), coordination(packing)
        frictional = coordination(packing, min_contacts=FRICTIONAL_RATTLER_CONTACTS)
        out["coordination"] = {"z_all": with_r["z"], "contacts": with_r["contacts"],
                               "wall_contacts": with_r["wall_contacts"],
                               "z_without_rattlers": without["z"], "rattlers": without["rattlers"],
                               "z_without_frictional_rattlers": frictional["z"],
                               "frictional_rattlers": frictional["rattlers"]}  # fmt: skip
        if with_r["contacts"]:
            out["fabric"] = fabric(packing).tolist()
    out["nematic_order"] = {"xyz"[k]: nematic_order(packing, k)[0] for k in range(3)}
    edges, density, _ = orientation_histogram(packing, 2, up, bins=10)
    out["orientation_histogram"] = {"axis": "z", "direction": up.tolist(), "abs_cos_edges": edges.tolist(),
                                    "density": density.tolist()}  # fmt: skip
    out["cubatic_order"] = cubatic_order(packing)[0]
    try:
        repose = angle_of_repose(packing, up=up)
        out["angle_of_repose_deg"], out["angle_of_repose_error_deg"] = repose.value, repose.error
    except ValueError:  # (too few bins: a handful of particles)
        pass
    return out
