"""sqdem: discrete element method for superquadric particles.

Conventions (SI units, frames, quaternions): docs/conventions.md and DESIGN.md §3.
"""

from .contact.query import Contact, detect_contact, detect_wall_contact
from .io.case import simulation_from_case as from_case
from .io.checkpoint import load_simulation as from_checkpoint
from .io.checkpoint import load_state
from .materials import Material
from .particles import ParticleStore
from .rotation import rotation_matrix
from .shape import Superquadric
from .simulation import Simulation, State

# The entry points that build a simulation from files live on the I/O side (the core never
# imports sqdem.io); the facade also offers them under their first names:
# Simulation.from_case(path) and Simulation.from_checkpoint(path).
Simulation.from_case = staticmethod(from_case)
Simulation.from_checkpoint = staticmethod(from_checkpoint)

__all__ = [
    "Contact",
    "detect_contact",
    "detect_wall_contact",
    "Material",
    "ParticleStore",
    "Simulation",
    "State",
    "load_state",
    "from_case",
    "from_checkpoint",
    "Superquadric",
    "rotation_matrix",
]
__version__ = "0.1.0"
