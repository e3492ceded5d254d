"""Contact laws as plug-in evaluators (DESIGN.md §8).

A contact law is composed of four parts, each one module of this package holding its
parameters (how a pair of materials mixes them, calibrations such as the restitution's
damping coefficient) and one jitted scalar function:

* a **normal** law (``hertz``, ``hooke``): the repulsive normal force of the overlap and
  its rate, and the tangential stiffness scale and damping factor that go with it;
* a **tangential** law (``mindlin``): the tangential spring with damping and Coulomb's
  limit, its per-contact state the spring;
* a **rolling** law (``rolling``: LIGGGHTS' constant directional torque ``cdt``;
  ``epsd2``: its elastic-plastic rolling spring; or ``off``);
* a **cohesion** law (``cohesion``: LIGGGHTS' simplified JKR, or ``off``).

:func:`compose` builds from them one jitted ``evaluate(geometry, motion, params, state,
row, dt)`` of a single contact; ``sqdem.contact.loops`` builds the pair and wall loops
generic over it (a kernel factory: each combination is compiled, and cached on disk,
once). The records a law sees are named:

* :class:`Geometry`: overlap (m), unit normal (i -> j; particle -> wall), effective
  radius R* (m), effective mass m* (kg);
* :class:`Motion`: velocity of j's contact point relative to i's (m/s) and the relative
  angular velocity omega_i - omega_j (rad/s; a wall's for j);
* :class:`PairParams`: the mixed parameters of the two materials, one row of the material
  table (sqdem.materials.MaterialTable), a column per field;
* the per-contact state: a row of ``state`` with the columns STATE_SPRING (3, m),
  STATE_RADIUS (the held effective radius, m), STATE_TWIST (the patch model's twist
  spring, N m: contact.loops writes it, no law reads it), STATE_ROLLING (3, the epsd2
  rolling spring, N m) and STATE_ROCKING (records.ROCKING_WIDTH: the patch model's rocking
  record, contact.patch.rocking_rate; contact.loops keeps it) and STATE_MODEL (the model
  the contact holds, point or patch: contact.patch.MODEL_*), zeroed when the contact ends.

Adding a law: write its module (its ``pair_parameters`` and its jitted function), add its
parameters to PairParams and to sqdem.Material if they are material properties, and
register it in the dictionary of its part below (and in the case-file schema).
"""

from __future__ import annotations

from .compose import (
    COHESION_LAWS,
    NORMAL_LAWS,
    ROLLING_LAWS,
    TANGENTIAL_LAWS,
    ContactLaw,
    LawSettings,
    damping_beta,
    pair_params,
)
from .records import (
    STATE_RADIUS,
    STATE_ROLLING,
    STATE_SPRING,
    STATE_TWIST,
    STATE_WIDTH,
    Geometry,
    Motion,
    PairParams,
)

__all__ = [
    "ContactLaw",
    "LawSettings",
    "damping_beta",
    "Geometry",
    "Motion",
    "PairParams",
    "pair_params",
    "NORMAL_LAWS",
    "TANGENTIAL_LAWS",
    "ROLLING_LAWS",
    "COHESION_LAWS",
    "STATE_SPRING",
    "STATE_RADIUS",
    "STATE_TWIST",
    "STATE_ROLLING",
    "STATE_WIDTH",
]
