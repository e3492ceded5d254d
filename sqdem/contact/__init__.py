"""Contacts between bodies, one module per subject:

* ``support``: world-frame support functions (shared by every body-body and body-wall test);
* ``obb``: oriented bounding boxes (separating-axis test);
* ``narrow``: the superquadric-superquadric solver (penetration depth by support-function duality);
* ``pairloop``: the per-step narrow phase over the pair list, and ``overlapping`` for insertion;
* ``history``: per-contact state carried between steps and neighbour-list rebuilds;
* ``radius``: the effective radius R* of a contact (curvature or volume-equivalent, held);
* ``laws``: the contact laws as plug-in evaluators (Hertz, Hooke, Mindlin, rolling, cohesion);
* ``loops``: the pair and wall force loops, generic over the law;
* ``query``: ``detect_contact`` and ``detect_wall_contact``, one-off queries (sqdem.detect_contact).

The wall kinds' own contact kernels live beside their geometry in sqdem.walls.
"""
