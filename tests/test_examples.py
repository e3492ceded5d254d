"""Examples are tests: each example script and case file runs for a few steps."""

import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
CASES = sorted(EXAMPLES.glob("*.toml"))


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_runs(path, tmp_path):
    proc = subprocess.run([sys.executable, str(path), "--steps", "50", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr


# (the STL drum: 42 s of the default suite on 2026-12-25's slower machine, with the longest validations)
@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.long) if p.name == "drum_mesh.toml" else p
                                  for p in CASES], ids=[p.name for p in CASES])  # fmt: skip
def test_example_case_runs(path, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sqdem.cli", "run", str(path), "--out", str(tmp_path), "--steps", "20",
                           "--quiet"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "thermo.csv").exists() and (tmp_path / "particles.pvd").exists()


def test_readme_python_block_runs():
    """The README's Python example runs as written."""
    import re

    text = (EXAMPLES.parent / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {})
