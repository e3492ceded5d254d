"""sqdem: discrete element method for superquadric particles.

Conventions (SI units, frames, quaternions): docs/conventions.md and DESIGN.md §3.
"""

from .contact.query import Contact, detect_contact, detect_wall_contact
from .io.checkpoint import load_state
from .materials import Material
from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric
from .simulation import Simulation, State

__all__ = [
    "Contact",
    "detect_contact",
    "detect_wall_contact",
    "Material",
    "ParticleStore",
    "Simulation",
    "State",
    "load_state",
    "Superquadric",
    "rotation_matrix",
]
__version__ = "0.1.0"
