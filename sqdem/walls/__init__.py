"""Walls: rigid plane walls, infinite or bounded, moving at constant velocity; cylinders
(drums and posts), optionally rotating about their axis; triangle meshes (see below), translating and turning.

A plane wall is a point p (m, at t = 0), a unit normal n pointing into the particles'
side, a material, a velocity u (m/s) and an angular velocity w (rad/s) about an origin o
(m, at t = 0; it moves with the wall): at time t it is the plane through
o + u t + R(t) (p - o) with normal R(t) n, R(t) the rotation by |w| t about w, and its
surface moves at u + w x (x - o - u t). A
particle touches it where its support point in -n lies behind the plane (sqdem.walls.plane.
plane_contact); the overlap is that depth. A *bounded* wall acts only where the
contact point lies inside an axis-aligned world box (m, at t = 0, moving with the wall),
for example the four pieces of a floor around a hopper's outlet. Its rim is not a contact
of its own: a particle whose contact point passes the bound stops feeling the wall (use a
triangle mesh, where the rim is made of edges, when that matters).

A cylinder wall is an axis (a point a and a unit direction d), a radius R and a side:
particles inside it (a drum) or outside (a post), optionally only where the contact
point's axial coordinate (x - a).d lies in a range; it may turn about its axis at an
angular velocity (rad/s; right-handed about d: counter-clockwise seen from its tip), which moves its
surface at omega d x (x - a) (sqdem.walls.cylinder.cylinder_contact).

Contact state (tangential spring, held radius) is carried from step to step by the key
(particle id, wall index); a particle touching a mesh at several places has several
contacts of one key, told apart by their normals (contact.history.match_wall_contacts).
The loads on each wall (force, and torque about its reference point: a plane's point, a
cylinder's axis point, a mesh's origin) are summed every step (:attr:`WallSet.loads`).

One module per kind: ``plane`` (PlaneWall, plane_contact, detect_planes), ``cylinder``
(CylinderWall, cylinder_contact, detect_cylinders), ``mesh`` (MeshWall: reading,
validation, feature bins) with ``triangle`` (its contact kernels); ``common`` (validation,
the motion record); ``wallset`` (WallSet: the walls of a simulation, detection, their
contacts' state and loads).
"""

from __future__ import annotations

from .cylinder import CylinderWall
from .mesh import MeshWall
from .plane import PlaneWall
from .wallset import WallSet

__all__ = ["PlaneWall", "CylinderWall", "MeshWall", "WallSet"]
