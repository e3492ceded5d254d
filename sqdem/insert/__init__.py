"""Particle insertion: regions, lattices, random non-overlapping packings, pouring
(modules ``regions``, ``packing``, ``pour``).

Everything here is independent of :class:`~sqdem.Simulation`: functions return arrays
(positions m, unit quaternions scalar first, template indices, velocities m/s) that the
caller adds to its particle store.

* Regions :class:`Box`, :class:`Cylinder`, :class:`Sphere`: ``volume`` (m^3),
  ``bounds()``, ``contains(points, margin)``, exact uniform ``sample(rng, n, margin)``.
* :func:`lattice`: simple-cubic sites inside a region.
* :func:`pack`: random sequential insertion without overlaps. A particle is inside the
  region when its *bounding sphere* is (conservative: a blocky or elongated particle
  could sit closer to the boundary). Overlaps are exact: pairs whose bounding spheres
  overlap go to the superquadric contact detection.
* :class:`Pour`: rate-based insertion for a simulation loop, restart-safe.

Reproducibility: every random draw comes from the ``numpy.random.Generator`` passed in
(or, for :class:`Pour`, from :func:`insertion_rng`), so one seed gives bit-identical
results.
"""

from __future__ import annotations

from .packing import Inserted, InsertionError, Orientation, insertion_rng, pack
from .pour import Pour
from .regions import Box, Cylinder, Region, Sphere, lattice

__all__ = [
    "Box",
    "Cylinder",
    "InsertionError",
    "Inserted",
    "Pour",
    "Region",
    "Sphere",
    "insertion_rng",
    "lattice",
    "Orientation",
    "pack",
]
