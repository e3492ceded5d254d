"""Hostile files (issue 19, item 5): STL meshes, case files and checkpoints that are absurd,
truncated or tampered with are each one error naming the file, with memory bounded (a case
file by MAX_CASE_BYTES, a checkpoint's arrays by the file's size), never a traceback."""

from __future__ import annotations

import io
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

import sqdem
from sqdem.io.case import MAX_CASE_BYTES
from sqdem.io.checkpoint import write_checkpoint
from sqdem.io.schema import CaseError

ROOT = Path(__file__).resolve().parents[1]


def _stl_case(tmp_path: Path, stl: bytes) -> Path:
    (tmp_path / "bad.stl").write_bytes(stl)
    text = (ROOT / "examples" / "hopper_stl.toml").read_text().replace('file = "meshes/hopper.stl"', 'file = "bad.stl"')
    assert 'file = "bad.stl"' in text
    case = tmp_path / "case.toml"
    case.write_text(text)
    return case


@pytest.mark.parametrize(
    "kind, pattern",
    [("claims 10^9 triangles", r"holds no triangles"), ("NaN vertex", r"non-finite vertex coordinates"),
     ("truncated", r"holds no triangles")],
)  # fmt: skip
def test_hostile_stl_files_are_one_error(tmp_path, kind, pattern):
    header = b"\0" * 80
    if kind == "claims 10^9 triangles":
        stl = header + struct.pack("<I", 10**9) + b"\0" * 50
    elif kind == "NaN vertex":
        triangle = np.zeros(12, np.float32)
        triangle[3:6] = np.nan
        stl = header + struct.pack("<I", 1) + triangle.tobytes() + b"\0\0"
    else:
        stl = header + struct.pack("<I", 5) + b"\0" * 70
    with pytest.raises(CaseError, match=rf"meshes\[0\]\.file: .*{pattern}") as err:
        sqdem.Simulation.from_case(_stl_case(tmp_path, stl))
    assert "\n" not in str(err.value)


def test_hostile_case_files_are_one_error(tmp_path):
    base = (ROOT / "examples" / "settling.toml").read_text()
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n" + base)
    with pytest.raises(CaseError, match=r"deep.toml: invalid TOML: arrays or tables nested too deeply"):
        sqdem.Simulation.from_case(deep)
    huge = tmp_path / "huge.toml"
    huge.write_text(base.replace("[simulation]", '[simulation]\njunk = "' + "a" * (MAX_CASE_BYTES + 1) + '"', 1))
    with pytest.raises(CaseError, match=r"huge.toml: is 4.0 MiB, more than a case file may be \(4 MiB\)"):
        sqdem.Simulation.from_case(huge)


@pytest.fixture(scope="module")
def arrays(tmp_path_factory):
    mat = sqdem.Material(2500.0, 1e7, 0.3, 0.5, 0.5)
    sim = sqdem.Simulation(box=((-1, -1, -1), (1, 1, 1)), dt=1e-6, gravity=(0, 0, 0))
    sim.add_particles(sqdem.Superquadric.sphere(1e-3), mat, [[0, 0, 0], [0.5, 0, 0]])
    sim.run(5)
    path = write_checkpoint(tmp_path_factory.mktemp("c") / "good.npz", sim)
    with np.load(path) as data:
        return {k: data[k] for k in data.files if k != "checksum"}  # (as a file without one, unchecked)


@pytest.mark.parametrize(
    "kind, pattern",
    [
        ("objects", r"is not plain arrays: sim/store.field.x holds Python objects"),
        ("int positions", r"does not hold what this sqdem restores: .* particle field x is int64 \(2, 3\); this "
                          r"sqdem's is float64 \(n, 3\)"),
        ("wrong shape", r"particle field x is float64 \(7, 2\)"),
        ("missing field", r"checkpoint lacks particle fields \['v'\]"),
        ("text counters", r"does not hold what this sqdem restores: ValueError: invalid literal"),
        ("huge header", r"is damaged: sim/store.field.mass claims 80000000000 bytes and holds \d+"),
        ("not a zip", r"cannot be read: BadZipFile"),
        ("unknown array", r"the checkpoint holds arrays this sqdem does not know: \['foo'\]"),
    ],
)  # fmt: skip
def test_hostile_checkpoints_are_one_error_naming_the_file(tmp_path, arrays, kind, pattern):
    path = tmp_path / "bad.npz"
    edited = dict(arrays)
    if kind == "objects":
        edited["sim/store.field.x"] = np.array([object()], dtype=object)
    elif kind == "int positions":
        edited["sim/store.field.x"] = np.zeros((2, 3), dtype=np.int64)
    elif kind == "wrong shape":
        edited["sim/store.field.x"] = np.zeros((7, 2))
    elif kind == "missing field":
        del edited["sim/store.field.v"]
    elif kind == "unknown array":
        edited["sim/foo"] = np.zeros(3)
    elif kind == "text counters":
        edited["sim/store.counts"] = np.array(["a", "b", "c"])
    if kind == "huge header":  # a member whose header claims 10^10 doubles
        with zipfile.ZipFile(path, "w") as archive:
            for name, value in edited.items():
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.asarray(value))
                raw = buffer.getvalue()
                if name == "sim/store.field.mass":
                    raw = raw.replace(b"(2,)", b"(10000000000,)", 1)
                archive.writestr(name + ".npy", raw)
    elif kind == "not a zip":
        path.write_bytes(b"PK\x03\x04" + b"\xff" * 100)
    else:
        np.savez(path, **edited)
    with pytest.raises(ValueError, match=pattern) as err:
        sqdem.load_state(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
