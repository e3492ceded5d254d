"""The named records a contact law reads (see sqdem.contact.laws)."""

from __future__ import annotations

from collections import namedtuple

#: per-contact state columns (one row per contact: contact.history's columns from PairHistory.STATE on for pairs)
STATE_SPRING = 0  # 3 columns: the tangential spring (m, relative displacement of j)
STATE_RADIUS = 3  # the held effective radius (m; 0: none yet)
STATE_TWIST = 4  # the patch model's torsional spring: its moment on j about the normal (N m; contact.patch)
STATE_ROLLING = 5  # 3 columns: the epsd2 rolling spring's couple on j (N m; contact.laws.epsd2)
STATE_ROCKING = 8  # ROCKING_WIDTH columns: the patch model's rocking record (contact.patch.rocking_rate)
STATE_MODEL = 13  # the model the contact holds (contact.patch.MODEL_*: 0 none yet, point, patch)
STATE_PATCH_SCALE = 14  # the factor on a patch's elastic energy (1, or held from a switch from the point model)
STATE_WIDTH = 15
#: the rocking record's columns (from STATE_ROCKING): last step's rocking rate (3, rad/s:
#: omega_i - omega_j in the patch's plane, a vector that flips with the pair's listing), and
#: the running means of its squared time derivative (1/s^4) and of its square (1/s^2), scalars
ROCKING_LAST, ROCKING_ACCELERATION, ROCKING_RATE = 0, 3, 4
ROCKING_WIDTH = 5

#: r_rolling: the radius of the rolling resistance's lever (m): R* for a point contact; for a
#: patch (contact.patch), whose R_eq follows the patch, the volume-equivalent radii's R*
Geometry = namedtuple("Geometry", ["overlap", "nx", "ny", "nz", "r_eff", "m_eff", "r_rolling"])
Motion = namedtuple("Motion", ["vx", "vy", "vz", "wx", "wy", "wz"])
#: the fields of a material pair's parameters, in the order of the material table's columns
PairParams = namedtuple("PairParams", ["e_star", "g_star", "beta", "friction", "rolling_friction", "hooke_velocity",
                                       "cohesion_energy_density"])  # fmt: skip
