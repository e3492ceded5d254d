import json
import subprocess
import sys

import pytest

from sqdem import Superquadric
from sqdem.cli import main


def test_shape_json(capsys):
    assert (
        main(["shape", "--semi-axes", "1e-3", "2e-3", "3e-3", "--blockiness", "4", "3", "--density", "2500", "--json"])
        == 0
    )
    rep = json.loads(capsys.readouterr().out)
    s = Superquadric((1e-3, 2e-3, 3e-3), (4, 3))
    assert rep["volume_m3"] == pytest.approx(s.volume)
    assert rep["mass_kg"] == pytest.approx(2500 * s.volume)
    assert rep["inertia_kg_m2"] == pytest.approx(list(s.inertia(2500)))
    assert rep["bounding_radius_m"] == pytest.approx(s.bounding_radius)
    assert set(rep["surface_area_m2"]) == {"default", "exact", "seed"}


def test_shape_table(capsys):
    assert main(["shape", "--semi-axes", "1", "1", "1", "--blockiness", "4", "4"]) == 0
    out = capsys.readouterr().out
    assert "bounding radius" in out and "1.316074013" in out and "-28.55%" in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["shape", "--semi-axes", "1", "1", "0"], "semi_axes[2] (c) = 0.0"),
        (["shape", "--semi-axes", "1", "1", "1", "--blockiness", "1", "2"], "blockiness[0] (e1) = 1.0"),
        (["shape", "--semi-axes", "1", "1"], "expected 3 arguments"),
        (["shape", "--semi-axes", "1", "1", "1", "--density", "-3"], "density = -3.0"),
        (["nonsense"], "invalid choice"),
        (["bench", "drum", "--shape", "cube"], "shape = 'cube'"),
        (["bench", "bed", "--shape", "1.5,4", "--steps", "1"], "blockiness[0] (e1) = 1.5"),
        (["bench", "fill", "--shape", "4,4,4"], "shape = '4,4,4'"),
    ],
)
def test_bad_input_one_line_exit_2(args, needle):
    proc = subprocess.run([sys.executable, "-m", "sqdem.cli", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr
