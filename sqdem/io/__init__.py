"""Input and output: case files, VTK output, checkpoints, thermo, pictures."""
