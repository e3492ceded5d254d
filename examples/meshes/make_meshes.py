"""Writes the example STL meshes (binary STL, metres) with trimesh:

* drum.stl: the inside of a drum of radius 3 cm, 12 mm long (z from -1 to 11 mm), 96
  facets around, open at both ends (drum_mesh.toml closes it with two plane walls). Its
  facets touch the 3 cm circle at their middles (vertices at R / cos(pi / 96)), so that
  it is the faceted twin of drum.toml's cylinder wall.
* hopper.stl: a conical hopper: a cone from an outlet of radius 6 mm at z = 0 opening at
  30 degrees from the vertical up to z = 40 mm, then a vertical cylinder to z = 75 mm; 48
  facets around, open at the top and at the outlet.

    python examples/meshes/make_meshes.py
"""

import math
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).parent


def lathe(profile, segments):
    """The surface of revolution about z of a (radius, z) polyline, open at its ends."""
    angles = 2 * math.pi * np.arange(segments) / segments
    rings = [np.column_stack([r * np.cos(angles), r * np.sin(angles), np.full(segments, z)]) for r, z in profile]
    vertices = np.concatenate(rings)
    faces = []
    for k in range(len(profile) - 1):
        for j in range(segments):
            a, b = k * segments + j, k * segments + (j + 1) % segments
            faces += [[a, b, b + segments], [a, b + segments, a + segments]]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def main() -> None:
    segments = 96
    radius = 0.03 / math.cos(math.pi / segments)
    drum = lathe([(radius, -0.001), (radius, 0.011)], segments)
    drum.export(HERE / "drum.stl")
    outlet, top_of_cone, top = 0.006, 0.04, 0.075
    rim = outlet + top_of_cone * math.tan(math.radians(30.0))
    hopper = lathe([(outlet, 0.0), (outlet + 0.5 * (rim - outlet), 0.5 * top_of_cone), (rim, top_of_cone), (rim, top)],
                   48)  # fmt: skip
    hopper.export(HERE / "hopper.stl")
    print(f"drum.stl: {len(drum.faces)} triangles; hopper.stl: {len(hopper.faces)} triangles (rim radius {rim:.4f} m)")


if __name__ == "__main__":
    main()
