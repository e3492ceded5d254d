"""Rate-based insertion for a simulation loop (restart-safe), with its schedule of events."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from ..shape import Superquadric
from .packing import (
    Inserted,
    Orientation,
    _check_fit,
    _check_fractions,
    _check_templates,
    _empty,
    _existing_arrays,
    _place,
    _reach_box,
    _sequence_templates,
    insertion_rng,
)
from .regions import Region, _check_region, _count, _positive, _vector

#: times within this fraction of an interval (or of a particle, or of a step) past a boundary
#: count as on it: t = start + k interval and k dt carry round-off, and an event or a
#: particle due exactly at a boundary must not slip to the next
TIME_ROUNDING = 1e-9


class Pour:
    """Rate-based insertion into ``region``, called from a simulation loop.

    rate : particles/s (``by="number"``) or kg/s (``by="mass"``, needs ``densities``
        (kg/m^3) per template; the particle rate is rate / mean template mass under the
        number ``fractions``). Insertion events happen every ``interval`` s from ``start``
        (interval 0: at every call); the event at t_k inserts the particles due up to
        min(t_k + interval, stop), so ``count(t)`` = floor(particle rate * (that time - start)).
    velocity : m/s, given to every inserted particle. seed, index : the stream keys.
    orientation : as in :func:`pack` (:class:`Orientation`); the overlap test uses it.

    The only state is :attr:`inserted` (settable, for checkpoints). The batch inserted
    when ``inserted`` = k draws from ``insertion_rng(seed, index, k)``, and the template of
    poured particle number m is a function of m (low-discrepancy sequence under the
    fractions), so a restarted Pour continues exactly as an uninterrupted one. When the
    region is too full, the due particles are placed in sequence order up to the first
    that finds no room in ``max_attempts_per_particle`` tries (so the template mix stays
    exact); the rest stay owed (:attr:`deficit`) for later events; no error is raised.
    """

    def __init__(
        self,
        region: Region,
        templates: Sequence[Superquadric],
        rate: float,
        fractions=None,
        by: Literal["number", "mass"] = "number",
        densities=None,
        start: float = 0.0,
        stop: float = math.inf,
        interval: float = 0.0,
        velocity=(0.0, 0.0, 0.0),
        seed: int = 0,
        index: int = 0,
        max_attempts_per_particle: int = 2000,
        orientation: Any = "random",
    ) -> None:
        self.region = _check_region(region)
        self.orientation = Orientation.of(orientation)
        self.templates = _check_templates(templates)
        self.fractions = _check_fractions(fractions, len(self.templates))
        _check_fit(self.region, self.templates, self.fractions > 0)
        if by not in ("number", "mass"):
            raise ValueError(f"by = {by!r} is out of range: it must be 'number' or 'mass'")
        self.by = by
        self.rate = _positive("rate", rate, "particles/s" if by == "number" else "kg/s")
        self.densities = None
        if densities is not None:
            d = np.asarray(densities, dtype=float)
            if d.shape != (len(self.templates),) or not np.all(np.isfinite(d)) or np.any(d <= 0.0):
                raise ValueError(f"densities = {densities!r} is out of range: it must hold {len(self.templates)} "
                                 "finite values > 0 (kg/m^3), one per template")  # fmt: skip
            self.densities = d
        if by == "mass":
            if self.densities is None:
                raise ValueError("densities = None is out of range: by='mass' needs one density > 0 (kg/m^3) per "
                                 "template")  # fmt: skip
            self.mean_mass = float(self.fractions @ (self.densities * [t.volume for t in self.templates]))
            self.particle_rate = self.rate / self.mean_mass
        else:
            self.mean_mass = (float(self.fractions @ (self.densities * [t.volume for t in self.templates]))
                              if self.densities is not None else math.nan)  # fmt: skip
            self.particle_rate = self.rate
        self.start = float(start)
        if not math.isfinite(self.start):
            raise ValueError(f"start = {start!r} is out of range: it must be finite (s)")
        self.stop = float(stop)
        if math.isnan(self.stop) or self.stop <= self.start:
            raise ValueError(f"stop = {stop!r} is out of range: it must be > start = {self.start!r} (s), or inf")
        self.interval = float(interval)
        if not math.isfinite(self.interval) or self.interval < 0.0:
            raise ValueError(f"interval = {interval!r} is out of range: it must be finite and >= 0 (s)")
        self.velocity = _vector("velocity", velocity)
        self.seed = _count("seed", seed)
        self.index = _count("index", index)
        self.max_attempts = _count("max_attempts_per_particle", max_attempts_per_particle)
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts_per_particle = {self.max_attempts} is out of range: it must be >= 1")
        self._reach = _reach_box(self.region, self.templates)
        self._inserted = 0
        self._due = 0

    @property
    def inserted(self) -> int:
        """Particles inserted so far (the whole state; set it when restarting)."""
        return self._inserted

    @inserted.setter
    def inserted(self, value: int) -> None:
        self._inserted = _count("inserted", value)

    @property
    def deficit(self) -> int:
        """Particles due at the last :meth:`insert` call that did not fit (owed)."""
        return max(self._due - self._inserted, 0)

    def count(self, t: float) -> int:
        """Particles that should have been inserted in total by time t (s)."""
        t = float(t)
        if not t >= self.start:
            return 0
        if self.interval > 0.0 and t < self.stop:
            k = math.floor((t - self.start) / self.interval + TIME_ROUNDING)
            t_due = min(self.start + (k + 1) * self.interval, self.stop)
        else:
            t_due = min(t, self.stop)
        return int(math.floor(self.particle_rate * (t_due - self.start) + TIME_ROUNDING))

    # -- the schedule of a simulation's steps --------------------------------------------------
    def event_step(self, k: int, dt: float) -> int:
        """The step (of length dt, s) of event k: the first whole step at or after its time."""
        return math.ceil((self.start + k * self.interval) / dt - TIME_ROUNDING)

    def next_event(self, step: int, dt: float) -> int | None:
        """The step of the first event at or after ``step`` (steps of dt s), or None after the
        pour's stop. With interval 0 every step from the start is an event."""
        if self.interval == 0.0:
            first = max(step, math.ceil(self.start / dt - TIME_ROUNDING))
            return first if first * dt <= self.stop else None
        k = max(0, math.floor((step * dt - self.start) / self.interval) - 1)
        while self.event_step(k, dt) < step:
            k += 1
        return self.event_step(k, dt) if self.start + k * self.interval <= self.stop else None

    def due(self, t: float) -> bool:
        """Whether :meth:`insert` at time t (s) has particles to insert."""
        return self.count(t) > self._inserted

    def insert(self, t: float, existing: Any = None) -> Inserted:
        """The particles missing up to ``count(t)``, avoiding ``existing`` (as in
        :func:`pack`: pass every particle present, those poured before included). Advances
        :attr:`inserted` by the number returned; velocities = ``velocity``."""
        self._due = self.count(t)
        start = self._inserted
        missing = self._due - start
        if missing <= 0:
            return _empty(self.templates)
        queue = _sequence_templates(np.arange(start, start + missing), self.fractions)
        rng = insertion_rng(self.seed, self.index, start)
        x, q, placed, _ = _place(self.region, self.templates, queue, rng, _existing_arrays(existing, *self._reach),
                                 self.max_attempts, self.orientation)  # fmt: skip
        self._inserted = start + placed
        return Inserted(x, q, queue[:placed], self.templates, np.tile(self.velocity, (placed, 1)))

    def __repr__(self) -> str:
        unit = "particles/s" if self.by == "number" else "kg/s"
        return (f"Pour({self.region!r}, {len(self.templates)} templates, rate={self.rate:g} {unit}, "
                f"inserted={self._inserted})")  # fmt: skip
