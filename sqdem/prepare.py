"""Preparation protocols: packings grown to a solid fraction or to jamming (docs/analysis.md).

``grow(sim, ...)`` scales every particle up (Simulation.scale_particles) by a constant
relative rate while the simulation runs, in increments every ``every`` steps. It stops at
a target solid fraction of the box, or when the packing is jammed by a
:class:`JammingRule`, or after ``max_steps``. Between increments the dynamics relaxes the
overlaps the growth made. Use a periodic box; the solid fraction is the particles' volume
over the box's.

Jammed (O'Hern et al., Phys. Rev. E 68, 011306, 2003: the onset of a finite pressure in a
packing at rest). Once an increment leaves a pressure above the rule's, the growth pauses
and the packing relaxes at constant size: it is jammed when the pressure stays while the
motion dies out; if the pressure falls below a tenth of the rule's first, the growth
resumes. The rule:
- the reduced pressure p / E* exceeds ``pressure``, with p the trace of the contact
  virial over 3 V and E* the particles' effective modulus (Hertz: the typical overlap over
  the size goes as (p / E*)^(2/3));
- and the kinetic energy per particle is below ``kinetic`` times p times the mean particle
  volume (the packing is nearly at rest under that pressure).

A growth rule stops near jamming, not at it: a faster growth overshoots by the overlap it
makes in one relaxation time, a slow one lets monodisperse spheres order. For the jamming
point itself, :func:`jamming_point` quenches the packing past jamming and comes down to it
through relaxed states (:func:`relax`: damped dynamics to force balance), as O'Hern et al.
did by energy minimisation.

``compress(sim, pressure, ...)`` is the stress-controlled route: a servo on the periodic
box's lengths (Simulation.scale_box, the particles remapped affinely) drives the measured
stress (the contact virial's mean normal stress over the compressed axes) to a target, and
stops when the packing is at rest there (a :class:`PressureRule`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .analysis import Packing, stress
from .materials import effective_modulus

__all__ = ["JammingRule", "PressureRule", "grow", "relax", "jamming_point", "compress"]

#: relax: a packing is at rest when the mean net force on its particles is below this share of
#: the mean contact force (force balance, the jamming literature's criterion)
FORCE_BALANCE = 1e-3
#: the growth rate (1/s, d ln(size)/dt) of jamming_point's quench, and a case's [prepare] grow's
#: default: fast enough that monodisperse spheres do not order (docs/analysis.md)
GROWTH_RATE = 20.0


@dataclass(frozen=True)
class JammingRule:
    """Jammed when the reduced pressure p / E* > ``pressure`` and the kinetic energy per
    particle < ``kinetic`` x p x the mean particle volume (see the module docstring)."""

    pressure: float = 1e-5
    kinetic: float = 1e-3


@dataclass(frozen=True)
class PressureRule:
    """compress's stopping rule: at the target when the measured stress is within the
    relative ``tolerance`` of it and the kinetic energy per particle is below ``kinetic``
    x p x the mean particle volume (at rest under it), at ``checks`` checks in a row."""

    tolerance: float = 0.02
    kinetic: float = 1e-4
    checks: int = 3


def _state(sim, axes=(0, 1, 2)) -> dict:
    """(solid fraction, reduced pressure, kinetic energy ratio) of the simulation now, the
    pressure the mean normal stress over ``axes`` (collective under MPI: every rank's
    contacts)."""
    packing = Packing.of(sim)
    volumes = packing.volumes
    box = float(np.prod(packing.hi - packing.lo))
    p = float(np.mean(np.diag(stress(packing))[list(axes)])) if len(volumes) else 0.0
    m = sim.materials[0]
    e_star = effective_modulus(m.youngs_modulus, m.poisson_ratio, m.youngs_modulus, m.poisson_ratio)
    kinetic = sum(sim.kinetic_energy()) / max(len(volumes), 1)
    return {"solid_fraction": float(volumes.sum()) / box, "reduced_pressure": p / e_star,
            "kinetic_ratio": kinetic / (p * float(volumes.mean())) if p > 0.0 else math.inf}  # fmt: skip


def _checked_pace(rate, every, keep) -> tuple[float, int]:
    """(rate, every) of a protocol as numbers, each with keep checked: a ValueError naming
    the one out of range."""
    rate, every = float(rate), int(every)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"rate = {rate!r} is out of range: it must be finite and > 0 (1/s)")
    if every < 1:
        raise ValueError(f"every = {every} is out of range: it must be >= 1 (steps)")
    if not 0.0 < float(keep) <= 1.0:
        raise ValueError(f"keep = {keep!r} is out of range: it must be in (0, 1]")
    return rate, every


def axis_indices(axes: str) -> tuple[int, ...]:
    """The indices (0-2) of ``axes``, distinct letters among x, y, z (compress's axes; the
    case files' prepare.axes), else a ValueError naming them."""
    if not axes or any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
        raise ValueError(f"axes = {axes!r} must name distinct axes among x, y, z")
    return tuple("xyz".index(a) for a in axes)


def grow(sim, rate: float, every: int = 20, target_solid_fraction: float | None = None,
         jammed: JammingRule | None = None, max_steps: int = 10_000_000, hold_mass: bool = False,
         progress=None, keep: float = 1.0, pause=None, resume: dict | None = None) -> dict:  # fmt: skip
    """Grow the particles at the relative ``rate`` (1/s: d(ln size)/dt), scaling them every
    ``every`` steps, until the solid fraction reaches ``target_solid_fraction``, or
    ``jammed`` holds (checked every increment once the pressure is positive), or
    ``max_steps`` steps. Returns the last state (solid_fraction, reduced_pressure,
    kinetic_ratio), the steps run and why it stopped ("target", "jammed", "steps").
    ``progress(state)`` is called after each increment; ``keep`` < 1 damps the velocities
    and angular momenta by that factor after each increment's state is measured (a quench:
    jamming_point's). ``pause(counters)`` is called after each increment with what the
    protocol needs to go on (JSON-compatible): a checkpoint of the simulation then, read
    back, continues it bit for bit with ``grow(..., resume=counters)`` and the same
    arguments (a case's [prepare] checkpoints so). Collective under MPI (the same decisions
    on every rank)."""
    rate, every = _checked_pace(rate, every, keep)
    if target_solid_fraction is None and jammed is None:
        raise ValueError("grow needs a target_solid_fraction or a jammed rule to stop at")
    factor = math.exp(rate * every * sim.dt)
    if resume is None:
        start, holding = sim.step, False
        sim.run(0)
        state = _state(sim)
    else:
        start, holding, state = int(resume["start"]), bool(resume["holding"]), dict(resume["state"])
    while sim.step - start < max_steps:
        if holding:
            # jammed by the pressure: the size held while the packing relaxes; jammed if the
            # pressure stays while the motion dies out, else (the growth's transient) grow on
            if state["reduced_pressure"] <= 0.1 * jammed.pressure:
                holding = False
                continue
            if state["kinetic_ratio"] < jammed.kinetic:
                return state | {"steps": sim.step - start, "stopped": "jammed"}
        else:
            step_factor = factor
            if target_solid_fraction is not None:
                step_factor = min(factor, (target_solid_fraction / state["solid_fraction"]) ** (1.0 / 3.0))
                if step_factor <= 1.0:
                    return state | {"steps": sim.step - start, "stopped": "target"}
            sim.scale_particles(step_factor, hold_mass=hold_mass)
        sim.run(every)
        state = _state(sim)
        if keep != 1.0:  # (after the state: its pressure's kinetic part is the run's)
            _damp(sim, keep)
        if progress is not None:
            progress(state)
        if not holding:
            holding = jammed is not None and state["reduced_pressure"] > jammed.pressure
        if pause is not None:
            pause({"start": start, "holding": holding, "state": state})
    return state | {"steps": sim.step - start, "stopped": "steps"}


#: compress's servo: a check's strain of the box is SERVO_GAIN times the Newton step of ln p
#: on Hertz's stiffness of a jammed packing, d ln p / d strain = -3 (p / E*)^(-2/3) (the
#: overlaps go as R (p / E*)^(2/3) and a strain moves them by 2 R times it; a packing near
#: jamming is that stiff: a strain of 1e-4 doubles p at p / E* = 1e-5), taken at the larger of
#: p and the target, and at most the largest strain rate times the check's time. Under-relaxed:
#: the packing's inertia and its softer unjammed states would overshoot a full step
SERVO_GAIN = 0.5


def compress(sim, pressure: float, axes: str = "xyz", rate: float = 1.0, every: int = 20, keep: float = 0.9,
             rule: PressureRule = PressureRule(), max_steps: int = 2_000_000, progress=None, pause=None,
             resume: dict | None = None) -> dict:  # fmt: skip
    """Compress (or expand) a periodic box to the reduced ``pressure`` p / E* along ``axes``
    ("xyz": isotropic, the pressure the trace of the stress over 3; one or two axes, e.g.
    "z": those lengths alone move, the pressure their mean normal stress). Every ``every``
    steps the stress is measured (sqdem.analysis.stress, the contact virial and the kinetic
    part) and the moving axes' lengths scaled by exp(-strain): the strain is SERVO_GAIN
    times the one Hertz's stiffness says reaches the target, at most the strain rate
    ``rate`` (1/s) times the check's time; every check the velocities are damped by
    ``keep`` (as grow's). Stops when ``rule`` holds, or after ``max_steps``. Returns the last state (solid_fraction,
    reduced_pressure, kinetic_ratio, box lengths), the steps run and why it stopped
    ("pressure", "steps"). ``pause`` and ``resume``: as grow's. Collective under MPI."""
    pressure = float(pressure)
    if not (math.isfinite(pressure) and pressure > 0.0):
        raise ValueError(f"pressure = {pressure!r} is out of range: it must be finite and > 0 (p / E*)")
    rate, every = _checked_pace(rate, every, keep)
    moving = axis_indices(axes)
    periodic = np.asarray(sim.domain.periodic, dtype=bool)
    if not periodic[list(moving)].all():
        axis = next(a for a in axes if not periodic["xyz".index(a)])
        raise ValueError(f"axes = {axes!r}: the box is not periodic along {axis} (compress moves periodic axes)")
    if resume is None:
        start, held = sim.step, 0
        sim.run(0)
        state = _state(sim, moving)
    else:
        start, held, state = int(resume["start"]), int(resume["held"]), dict(resume["state"])
    while sim.step - start < max_steps:
        p = state["reduced_pressure"]
        if abs(p - pressure) <= rule.tolerance * pressure and state["kinetic_ratio"] < rule.kinetic:
            held += 1
            if held >= rule.checks:
                return _compressed(sim, state, start, "pressure")
        else:
            held = 0
        largest = rate * every * sim.dt
        if p > 0.0:
            stiffness = 3.0 * max(p, pressure) ** (-2.0 / 3.0)  # -d ln p / d strain
            strain = max(-largest, min(largest, SERVO_GAIN * math.log(pressure / p) / stiffness))
        else:
            strain = largest  # (no contacts yet)
        factors = np.ones(3)
        factors[list(moving)] = math.exp(-strain)
        sim.scale_box(factors)
        sim.run(every)
        _damp(sim, keep)
        state = _state(sim, moving)
        if progress is not None:
            progress(state)
        if pause is not None:
            pause({"start": start, "held": held, "state": state})
    return _compressed(sim, state, start, "steps")


def _compressed(sim, state: dict, start: int, why: str) -> dict:
    """compress's result: the state, the box's lengths (m), the steps since ``start``, why it stopped."""
    return state | {"box": (sim.domain.hi - sim.domain.lo).tolist(), "steps": sim.step - start, "stopped": why}


def _unbalance(sim) -> float:
    """Mean |net force| over the particles with contacts / mean |contact force| (inf
    without contacts, NaN where none carries a force; collective under MPI: each rank's
    locals and contacts)."""
    c = sim.contacts
    rows = np.unique(np.concatenate([c["rows_i"], c["rows_j"]]))
    rows = rows[rows < sim.store.n_local]
    f = np.linalg.norm(sim.store.array("f")[rows], axis=1)
    net, touching, force, contacts = sim.comm.sum(np.array([f.sum(), len(rows), np.abs(c["force"]).sum(),
                                                            len(c["force"])], dtype=float))  # fmt: skip
    if not contacts:
        return math.inf
    if not force > 0.0:  # (touching, but no contact carries a force yet: neither balanced nor empty)
        return math.nan
    return float((net / touching) / (force / contacts))


def _damp(sim, keep: float) -> None:
    """Scale every velocity and angular momentum (and so angular velocity) by ``keep``."""
    for name in ("v", "angmom", "omega"):
        sim.store.array(name)[:] *= keep


def relax(sim, every: int = 20, keep: float = 0.8, balance: float = FORCE_BALANCE,
          max_steps: int = 400_000, pause=None, resume: dict | None = None) -> dict:  # fmt: skip
    """Relax a packing at constant size by damped dynamics (every ``every`` steps the
    velocities and angular momenta are scaled by ``keep``) until its forces balance (mean
    net force below ``balance`` x the mean contact force: jammed) or it has no contacts
    left (unjammed), or ``max_steps``. Returns the state with "steps" and "balanced".
    ``pause`` and ``resume``: as grow's. Collective under MPI."""
    start = sim.step if resume is None else int(resume["start"])
    unbalance = math.inf
    while sim.step - start < max_steps:
        sim.run(every)
        _damp(sim, keep)
        unbalance = _unbalance(sim)
        if unbalance < balance or unbalance == math.inf:  # (inf: no contact left on any rank)
            break
        if pause is not None:
            pause({"start": start})
    if sim.step == start:  # (max_steps 0: the state as it is)
        unbalance = _unbalance(sim)
    return _state(sim) | {"steps": sim.step - start, "balanced": bool(unbalance < balance)}


def _fit_jamming(states: list[tuple]) -> tuple[float, float]:
    """(phi_J, its error) from the relaxed states (phi, p, ...): where the straight line
    through (phi, p^(2/3)) of the three lowest pressures meets p = 0 (Hertz: exact near
    phi_J); the error is how far the line through the two lowest puts it (the curvature
    the fit leaves), NaN with fewer than three states."""

    def intercept(rows) -> float:
        phi, p = np.array([st[:2] for st in rows]).T
        slope, cut = np.polyfit(phi, p ** (2.0 / 3.0), 1)
        return float(-cut / slope)

    lowest = sorted(states, key=lambda st: st[1])[:3]
    phi_j = intercept(lowest)
    return phi_j, abs(phi_j - intercept(lowest[:2])) if len(lowest) == 3 else math.nan


def jamming_point(sim, rate: float = GROWTH_RATE, pressures=(1e-3, 4e-4, 1.6e-4, 6.4e-5, 2.6e-5), keep: float = 0.8,
                  progress=None, rattler_contacts: int | None = None, pause=None,
                  resume: dict | None = None) -> dict:  # fmt: skip
    """The jamming solid fraction of a packing, from above (Hertz contacts: the pressure
    of a jammed packing goes as (phi - phi_J)^(3/2)). Grow it (at ``rate``, its velocities
    damped by ``keep`` every increment) until, relaxed (:func:`relax`), its reduced pressure
    exceeds ``pressures[0]``; then shrink it towards each lower pressure in turn (the
    target solid fraction from the Hertz scaling through the states so far), relaxing each.
    phi_J is where the straight line through (phi, p^(2/3)) of the three lowest pressures
    meets p = 0, and the jammed contact number Z_c (rattlers excluded) the intercept of Z
    against sqrt(phi - phi_J) (O'Hern et al. 2003). Returns {"solid_fraction" (phi_J),
    "error" (its standard error from the fit), "coordination" (Z_c), "states" [(phi,
    reduced pressure, Z)], "steps"}; the simulation ends at the lowest pressure's state.
    Rattlers: particles with fewer than ``rattler_contacts`` contacts (default: 4,
    sqdem.analysis.RATTLER_CONTACTS, where every pair is frictionless, else 2,
    FRICTIONAL_RATTLER_CONTACTS). ``pause`` and ``resume``: as grow's (the counters say
    where in the quench or the descent it is). Collective under MPI."""
    from .analysis import FRICTIONAL_RATTLER_CONTACTS, RATTLER_CONTACTS, Packing, coordination

    if rattler_contacts is None:
        frictional = any(sim.pair_property("friction", a, b) > 0.0 for a in range(len(sim.materials))
                         for b in range(len(sim.materials)))  # fmt: skip
        rattler_contacts = FRICTIONAL_RATTLER_CONTACTS if frictional else RATTLER_CONTACTS

    def relaxed(state) -> tuple[float, float, float]:
        z = coordination(Packing.of(sim), min_contacts=rattler_contacts)["z"]
        return state["solid_fraction"], state["reduced_pressure"], z

    # where it is: the quench (grow, relax, again while the relaxed pressure is low) or the
    # descent to pressures[k]; the states so far; inner: the grow's or relax's own counters
    r = resume or {}
    start, stage, k = int(r.get("start", sim.step)), r.get("stage", "quench"), int(r.get("k", 1))
    states = [tuple(st) for st in r.get("states", [])]
    inner = r.get("inner")

    def paused(kind: str):
        if pause is None:
            return None
        return lambda counters: pause({"start": start, "stage": stage, "k": k, "states": states,
                                       "inner": counters | {"kind": kind}})  # fmt: skip

    if stage == "quench":
        while True:
            if inner is None or inner["kind"] == "grow":
                grow(sim, rate, jammed=JammingRule(pressures[0], math.inf), keep=keep, pause=paused("grow"),
                     resume=inner)  # fmt: skip
                inner = None
            state = relax(sim, keep=keep, pause=paused("relax"), resume=inner)
            inner = None
            if state["reduced_pressure"] > pressures[0]:
                break
        states, stage = [relaxed(state)], "descend"
    while k < len(pressures):
        if inner is None:  # (resumed inside this target's relaxation: its size is set)
            phi_now, p_now = states[-1][:2]
            phi_j = _fit_jamming(states)[0] if len(states) >= 2 else phi_now - 0.01  # (a first guess)
            goal = phi_j + (phi_now - phi_j) * (pressures[k] / p_now) ** (2.0 / 3.0)
            sim.scale_particles((goal / phi_now) ** (1.0 / 3.0))
        state = relax(sim, keep=keep, pause=paused("relax"), resume=inner)
        inner = None
        if progress is not None:
            progress(state)
        if state["reduced_pressure"] > 0.0:
            states.append(relaxed(state))
        k += 1
    phi_j, error = _fit_jamming(states)
    above = [(phi, z) for phi, _, z in states if phi > phi_j]
    z_c = math.nan
    if len(above) >= 2:  # Z = Z_c + b sqrt(phi - phi_J) (O'Hern et al. 2003)
        b, z_c = np.polyfit(np.sqrt([phi - phi_j for phi, _ in above]), [z for _, z in above], 1)
    return {"solid_fraction": phi_j, "error": error, "coordination": float(z_c), "states": states,
            "steps": sim.step - start}  # fmt: skip
