"""sqdem: discrete element method for superquadric particles.

Conventions (SI units, frames, quaternions): docs/conventions.md and DESIGN.md §3.
"""

from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric

__all__ = ["ParticleStore", "Superquadric", "rotation_matrix"]
__version__ = "0.1.0"
