"""Case files (TOML): what a run is, validated before anything runs.

``load_case(path)`` parses and validates a case (every key checked: unknown keys, types,
ranges, references between tables) and returns it with the defaults filled in;
``build(case)`` makes the Simulation it describes (materials, walls, templates, initial
insertion, pours) without running it; ``sqdem.from_case(path)`` (or ``Simulation.from_case``) does both. The key
reference (docs/case-file.md) is generated from ``SCHEMA`` by ``reference_markdown()``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import health, integrate
from .. import insert as insertion
from ..materials import Material
from ..prepare import axis_indices
from ..shape import Superquadric
from ..simulation import Simulation
from .analyze import WHAT
from .schema import REQUIRED, CaseError, Checker, Key, markdown

__all__ = ["CaseError", "Case", "load_case", "case_from_text", "build", "reference_markdown", "SCHEMA"]

INF = math.inf

_REGION = {
    "shape": Key("str", "region kind", choices=("box", "cylinder", "sphere")),
    "lo": Key("vec3", "box: lower corner", None, "m"),
    "hi": Key("vec3", "box: upper corner", None, "m"),
    "center": Key("vec3", "cylinder (middle of its axis) or sphere: centre", None, "m"),
    "axis": Key("vec3", "cylinder: axis direction (any, normalised)", None),
    "radius": Key("float", "cylinder or sphere: radius", None, "m", lo=0.0, lo_open=True),
    "length": Key("float", "cylinder: length along the axis", None, "m", lo=0.0, lo_open=True),
}

_DISTRIBUTION = {
    "distribution": Key("str", "size distribution of the scale factor", choices=("uniform", "normal", "lognormal")),
    "min": Key("float", "uniform: smallest scale", None, lo=0.0, lo_open=True),
    "max": Key("float", "uniform: largest scale", None, lo=0.0, lo_open=True),
    "mean": Key("float", "normal / lognormal: mean scale", None, lo=0.0, lo_open=True),
    "std": Key("float", "normal / lognormal: standard deviation of the scale", None, lo=0.0, lo_open=True),
    "classes": Key("int", "number of discrete size classes the distribution is binned into", 5, lo=1, hi=50),
}

_BLOCKINESS_RANGE = {
    "min": Key("vec2", "smallest (e1, e2)", REQUIRED, lo=2.0, hi=100.0),
    "max": Key("vec2", "largest (e1, e2)", REQUIRED, lo=2.0, hi=100.0),
    "classes": Key("int", "number of discrete shape classes between min and max (evenly spaced)", 3, lo=1, hi=20),
}

SCHEMA: dict[str, Key] = {
    "simulation": Key("table", "time stepping and physics options", keys={
        "dt": Key("float", "time step", REQUIRED, "s", lo=0.0, lo_open=True),
        "duration": Key("float", "simulated time; the run ends at step round(duration / dt)", None, "s", lo=0.0,
                        lo_open=True),
        "steps": Key("int", "number of steps (instead of duration)", None, lo=1),
        "gravity": Key("vec3", "gravitational acceleration, world frame", [0.0, 0.0, -9.81], "m/s^2"),
        "seed": Key("int", "random seed of every insertion (orientations, positions, pours)", 0, lo=0),
        "rotation_integrator": Key("str", "rotation scheme", integrate.DEFAULT_ROTATION,
                                   choices=tuple(sorted(integrate.ROTATION_SCHEMES))),
        "normal_model": Key("str", "normal force law", "hertz", choices=("hertz", "hooke")),
        "hooke_velocity": Key("float", "Hooke: characteristic impact speed setting the stiffness", 1.0, "m/s",
                              lo=0.0, lo_open=True),
        "contact_model": Key("str", "contact geometry: the deepest point, or blocky faces as a pressure over a patch"
                             " (hertz only)", "point", choices=("point", "patch")),
        "rolling_model": Key("str", "rolling resistance where a pair has rolling_friction: a constant torque (cdt) or "
                             "an elastic-plastic spring capped at it (epsd2; LIGGGHTS' models)", "cdt",
                             choices=("cdt", "epsd2")),
        "limit_normal_force": Key("bool", "clip the damped normal force at zero (LIGGGHTS' limitForce on); false: it "
                                  "may turn tensile at a contact's end (LIGGGHTS' default; point model only)", True),
        "allow_large_dt": Key("bool", "run with dt above the Rayleigh time (else an error; above 20% a warning)",
                              False),
        "on_failure": Key("str", "what a failed health check does (a non-finite state, an overlap beyond "
                          "max_overlap_fraction, a particle through a wall, kinetic energy from nowhere): stop the "
                          "run (exit status 3) or warn once and go on", "stop", choices=health.ON_FAILURE),
        "max_overlap_fraction": Key("float", "the health check's limit of a contact's overlap, of the smaller "
                                    "particle's smallest semi-axis", health.OVERLAP_FRACTION, lo=0.0, lo_open=True,
                                    hi=1.0),
        "max_lost": Key("float", "stop the run (a health failure) once more particles have left the box than this: "
                        "a fraction (< 1) of those added, or a whole count (unset: counted and logged only)", None,
                        lo=0.0, lo_open=True),
        "contact_radius": Key("str", "effective radius of a contact", "curvature",
                              choices=("curvature", "volume_equivalent")),
        "damping": Key("str", "normal damping from restitution", "calibrated", choices=("calibrated", "liggghts")),
        "neighbor_skin": Key("float", "Verlet skin (default 0.3 x the largest bounding radius)", None, "m", lo=0.0,
                             lo_open=True),
    }),
    "domain": Key("table", "simulation box", keys={
        "box": Key("box", "box corners; particles leaving a non-periodic side are removed and counted", REQUIRED,
                   "m"),
        "periodic": Key("bools3", "periodic axes (x, y, z)", [False, False, False]),
    }),
    "materials": Key("table", "named materials, one table each", REQUIRED, keys={
        "density": Key("float", "density", REQUIRED, "kg/m^3", lo=0.0, lo_open=True),
        "youngs_modulus": Key("float", "Young's modulus", REQUIRED, "Pa", lo=0.0, lo_open=True),
        "poisson_ratio": Key("float", "Poisson's ratio", REQUIRED, lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
        "restitution": Key("float", "normal coefficient of restitution", REQUIRED, lo=0.0, hi=1.0, lo_open=True),
        "friction": Key("float", "Coulomb friction coefficient", REQUIRED, lo=0.0),
        "rolling_friction": Key("float", "rolling resistance coefficient (0 = off)", 0.0, lo=0.0),
        "cohesion_energy_density": Key("float", "cohesion energy density k_c of the simplified JKR cohesion (0 = off)",
                                       0.0, "J/m^3", lo=0.0),
    }),
    "pairs": Key("table", "overrides of the mixing rules (geometric means) for a pair of materials",
                 None, keys={
        "materials": Key("names", "the two material names", REQUIRED),
        "restitution": Key("float", "restitution of the pair", None, lo=0.0, hi=1.0, lo_open=True),
        "friction": Key("float", "friction of the pair", None, lo=0.0),
        "rolling_friction": Key("float", "rolling friction of the pair", None, lo=0.0),
        "cohesion_energy_density": Key("float", "cohesion energy density of the pair", None, "J/m^3", lo=0.0),
    }),
    "templates": Key("table", "named particle templates, one table each", REQUIRED, keys={
        "semi_axes": Key("vec3", "semi-axes a, b, c at scale 1", REQUIRED, "m", lo=0.0, lo_open=True),
        "blockiness": Key("vec2_or_table", "(e1, e2), or a table {min, max, classes} of evenly spaced shape "
                          "classes", [2.0, 2.0], lo=2.0, hi=100.0, keys=_BLOCKINESS_RANGE),
        "material": Key("str", "material name", REQUIRED),
        "scale": Key("float_or_table", "size: a fixed scale factor of the semi-axes, or a distribution "
                     "{distribution, min, max | mean, std, classes}", 1.0, lo=0.0, lo_open=True,
                     keys=_DISTRIBUTION),
    }),
    "insert": Key("table", "insertions, done in order", None, keys={
        "kind": Key("str", "lattice (simple cubic), random (non-overlapping packing) or pour (at a rate)",
                    REQUIRED, choices=("lattice", "random", "pour")),
        "templates": Key("names", "template names", REQUIRED),
        "fractions": Key("floats", "number fractions of the templates (default equal)", None, lo=0.0),
        "region": Key("table", "where: {shape = box | cylinder | sphere, ...}", REQUIRED, keys=_REGION),
        "count": Key("int", "lattice (at most; default all sites) or random: number of particles", None, lo=1),
        "spacing": Key("float_or_vec3", "lattice: site spacing", None, "m", lo=0.0, lo_open=True),
        "orientation": Key("str", "initial orientations: random (uniform), identity (all aligned with the axes) or "
                           "axis (identity, then a random turn about orientation_axis); the overlap test of random "
                           "and pour uses them", "random", choices=("random", "identity", "axis")),
        "orientation_axis": Key("vec3", "orientation = axis: the world axis of the random turn", [0.0, 0.0, 1.0]),
        "velocity": Key("vec3", "initial velocity", [0.0, 0.0, 0.0], "m/s"),
        "rate": Key("float", "pour: particles per second", None, "1/s", lo=0.0, lo_open=True),
        "mass_rate": Key("float", "pour: kilograms per second (instead of rate)", None, "kg/s", lo=0.0,
                         lo_open=True),
        "start": Key("float", "pour: start time", 0.0, "s", lo=0.0),
        "stop": Key("float", "pour: stop time (default: the end of the run)", None, "s", lo=0.0),
        "interval": Key("float", "pour: time between insertion events (default 100 dt)", None, "s", lo=0.0,
                        lo_open=True),
    }),
    "particles": Key("table", "single particles, placed before the insertions", None, keys={
        "template": Key("str", "template name (its shape and material; a distribution's first class)", REQUIRED),
        "position": Key("vec3", "centre", REQUIRED, "m"),
        "orientation": Key("floats", "unit quaternion (w, x, y, z), normalised", [1.0, 0.0, 0.0, 0.0]),
        "velocity": Key("vec3", "initial velocity", [0.0, 0.0, 0.0], "m/s"),
        "angular_velocity": Key("vec3", "initial angular velocity (world)", [0.0, 0.0, 0.0], "rad/s"),
    }),
    "walls": Key("table", "plane walls", None, keys={
        "point": Key("vec3", "a point of the plane at t = 0", REQUIRED, "m"),
        "normal": Key("vec3", "normal pointing into the particles' side", REQUIRED),
        "material": Key("str", "material name", REQUIRED),
        "velocity": Key("vec3", "constant velocity of the wall", [0.0, 0.0, 0.0], "m/s"),
        "bounds": Key("box", "optional world box (at t = 0, moving with the wall) outside which the wall does not "
                      "act", None, "m"),
        "angular_velocity": Key("vec3", "constant angular velocity of the wall (world)", [0.0, 0.0, 0.0], "rad/s"),
        "origin": Key("vec3", "the point (at t = 0) it turns about (default: point)", None, "m"),
    }),
    "cylinders": Key("table", "cylinder walls: drums (particles inside) and posts (outside)", None, keys={
        "point": Key("vec3", "a point of the axis", REQUIRED, "m"),
        "axis": Key("vec3", "direction of the axis", REQUIRED),
        "radius": Key("float", "radius", REQUIRED, "m", lo=0.0, lo_open=True),
        "side": Key("str", "where the particles are", "inside", choices=("inside", "outside")),
        "material": Key("str", "material name", REQUIRED),
        "angular_velocity": Key("float", "rotation about the axis, right-handed (counter-clockwise seen from "
                                "its tip)", 0.0, "rad/s"),
        "axial": Key("vec2", "optional range (t0, t1) along the axis from point where it acts", None, "m"),
    }),
    "meshes": Key("table", "triangle-mesh walls from STL files (ASCII or binary): hoppers, chutes, drums", None, keys={
        "file": Key("str", "the STL file (relative to the case file)", REQUIRED),
        "material": Key("str", "material name", REQUIRED),
        "scale": Key("float", "factor from the file's units to metres (e.g. 0.001 for mm)", 1.0, lo=0.0,
                     lo_open=True),
        "offset": Key("vec3", "translation after scaling", [0.0, 0.0, 0.0], "m"),
        "velocity": Key("vec3", "constant velocity of the mesh", [0.0, 0.0, 0.0], "m/s"),
        "angular_velocity": Key("vec3", "constant angular velocity of the mesh (world)", [0.0, 0.0, 0.0], "rad/s"),
        "origin": Key("vec3", "the point (at t = 0) it turns about, and its torque's reference point",
                      [0.0, 0.0, 0.0], "m"),
        "merge_angle": Key("float", "contacts of one particle whose normals are closer than this are one (a flat or "
                           "gently curved surface made of several triangles)", 20.0, "degrees", lo=0.0, hi=89.0),
    }),
    "dumps": Key("table", "LAMMPS-format text dumps (LIGGGHTS' dump custom; sqdem.io.textdump)", None, keys={
        "every": Key("int", "steps between frames", REQUIRED, lo=1),
        "file": Key("str", "the file, relative to the output folder; a * in the name: one file per frame (the "
                    "step), else the frames appended", REQUIRED),
        "columns": Key("names", "columns: id type x y z vx vy vz fx fy fz omegax omegay omegaz tqx tqy tqz mass "
                       "radius shapex shapey shapez blockiness1 blockiness2 quat1 quat2 quat3 quat4", REQUIRED),
    }),
    "parallel": Key("table", "MPI runs (mpiexec -n P sqdem run CASE): domain decomposition", {}, keys={
        "grid": Key("ints3", "processor grid (px, py, pz) with px py pz = P (default: least subdomain surface)",
                    None, lo=1),
        "rebalance_threshold": Key("float", "move the subdomain boundaries to equal particle counts when the "
                                   "most loaded process holds more than this times the mean (0 = never)", 1.2,
                                   lo=0.0),
    }),
    "prepare": Key("table", "a preparation protocol run before the steps, in a fresh run (sqdem.prepare; its result "
                   "in the output folder's prepare.json)", {}, keys={
        "protocol": Key("str", "none; grow (the particles scaled up to a solid fraction or to jamming); compress "
                        "(a servo on the periodic box's lengths to a pressure); jamming_point (grown past jamming, "
                        "then relaxed down to it: phi_J and Z_c)", "none",
                        choices=("none", "grow", "compress", "jamming_point")),
        "rate": Key("float", "grow and jamming_point: the growth rate d ln(size)/dt (default 20); compress: the "
                    "largest strain rate of the box (default 1)", None, "1/s", lo=0.0, lo_open=True),
        "target_solid_fraction": Key("float", "grow: stop at this solid fraction of the box", None, lo=0.0, hi=1.0,
                                     lo_open=True, hi_open=True),
        "pressure": Key("float", "grow: stop when jammed at this reduced pressure p / E* (and at rest); compress: "
                        "the target p / E*", None, lo=0.0, lo_open=True),
        "kinetic": Key("float", "at rest: the kinetic energy per particle below this x p x the mean particle "
                       "volume (default: grow 1e-3, compress 1e-4)", None, lo=0.0, lo_open=True),
        "tolerance": Key("float", "compress: at the target when p is within this fraction of it", 0.02, lo=0.0,
                         lo_open=True, hi=1.0),
        "axes": Key("str", "compress: the axes whose lengths move (xyz: isotropic; e.g. z: one-axis)", "xyz"),
        "every": Key("int", "steps between the protocol's increments and checks", 20, lo=1),
        "keep": Key("float", "compress and jamming_point: the share of the velocities kept at each check "
                    "(damping; default 0.9 and 0.8)", None, lo=0.0, hi=1.0, lo_open=True),
        "hold_mass": Key("bool", "grow: keep the masses as the particles grow (the densities fall)", False),
        "max_steps": Key("int", "the protocol's most steps (grow, compress)", 2_000_000, lo=1),
    }),
    "analysis": Key("table", "measurements of the run (sqdem.analysis, docs/analysis.md), written to the output "
                    "folder: the end state's in analysis/, as `sqdem analyze` writes them", {}, keys={
        "what": Key("names", "the end state's measurements: profile, coordination, order, repose, flow (sqdem "
                    "analyze's --what groups); unset: none", []),
        "flow_point": Key("vec3", "a point (m) of a plane whose mass flow is followed: the mass on the side "
                          "flow_normal points to, at each thermo line (flow.csv); its steady rate in the end "
                          "state's analysis", None, "m"),
        "flow_normal": Key("vec3", "that plane's normal, towards the side whose mass is followed (a hopper's "
                           "outlet: up)", None),
    }),
    "output": Key("table", "output, thermo and checkpoints (intervals in steps)", {}, keys={
        "dir": Key("str", "output folder (relative to the current directory; `sqdem run --out` overrides)",
                   None),
        "frame_every": Key("int", "steps between VTK frames (default: 50 frames per run)", None, lo=1),
        "surfaces": Key("bool", "write the triangulated surfaces (.vtp) as well as the centres (.vtu)", True),
        "resolution": Key("int", "surface mesh: squares per cube-face edge (12 r^2 triangles per particle)", 6,
                          lo=1, hi=64),
        "thermo_every": Key("int", "steps between thermo lines (default: 100 lines per run)", None, lo=1),
        "checkpoint_every": Key("int", "steps between checkpoints (default: 10 per run); one is also written at "
                                "the end", None, lo=1),
        "keep_checkpoints": Key("int", "how many of the latest checkpoints to keep", 2, lo=1),
    }),
}  # fmt: skip

_ARRAYS_OF_TABLES = ("pairs", "particles", "insert", "walls", "cylinders", "meshes", "dumps")
_NAMED_TABLES = ("materials", "templates")


@dataclass
class Case:
    """A validated case: ``data`` (tables with defaults filled in), its file and steps."""

    path: Path
    data: dict
    steps: int

    @property
    def name(self) -> str:
        return self.path.stem


#: the largest case file read (bytes): a case names its meshes and data by file, so a larger
#: one is a mistake (or hostile), refused before it is read; with it the parse holds under
#: about 100 MB
MAX_CASE_BYTES = 4 * 2**20


def load_case(path: str | Path) -> Case:
    """Parse and validate a case file; raises CaseError naming the file and key."""
    path = Path(path)
    where = str(path)
    try:
        size = path.stat().st_size
        if size > MAX_CASE_BYTES:
            raise CaseError(f"{where}: is {size / 2**20:.1f} MiB, more than a case file may be "
                            f"({MAX_CASE_BYTES // 2**20} MiB): meshes and data belong in files of their "
                            "own")  # fmt: skip
        text = path.read_text()
    except FileNotFoundError:
        raise CaseError(f"{where}: no such case file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"{where}: cannot be read: {exc}") from None
    return case_from_text(text, path)


def case_from_text(text: str, path: str | Path) -> Case:
    """Parse and validate a case's TOML ``text``; ``path`` names it in messages and is
    where the files it names are found from (a LIGGGHTS deck's converted text: the deck)."""
    path = Path(path)
    where = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{where}: invalid TOML: {exc}") from None
    except RecursionError:
        raise CaseError(f"{where}: invalid TOML: arrays or tables nested too deeply") from None
    chk = Checker(where)
    for name in raw:
        if name not in SCHEMA:
            chk.fail(name, f"is not a known table (allowed: {', '.join(SCHEMA)})")
    data: dict = {}
    for name, key in SCHEMA.items():
        value = raw.get(name)
        if value is None:
            if key.default is REQUIRED:
                chk.fail(f"[{name}]", f"is required: {key.doc}")
            data[name] = (
                [] if name in _ARRAYS_OF_TABLES else ({} if name in _NAMED_TABLES else chk.table(name, key.keys, {}))
            )
            continue
        if name in _ARRAYS_OF_TABLES:
            if not isinstance(value, list):
                chk.fail(name, f"must be an array of tables, written [[{name}]]")
            data[name] = [chk.table(f"{name}[{i}]", key.keys, t) for i, t in enumerate(value)]
        elif name in _NAMED_TABLES:
            if not isinstance(value, dict) or not value or not all(isinstance(t, dict) for t in value.values()):
                chk.fail(f"[{name}]", f"must hold at least one named table, e.g. [{name}.NAME]")
            data[name] = {n: chk.table(f"{name}.{n}", key.keys, t) for n, t in value.items()}
        else:
            data[name] = chk.table(name, key.keys, value)
    _check_references(chk, data)
    sim = data["simulation"]
    if (sim["duration"] is None) == (sim["steps"] is None):
        chk.fail("simulation", "needs exactly one of duration (s) or steps")
    if sim["contact_model"] == "patch" and not sim["limit_normal_force"]:
        chk.fail("simulation.limit_normal_force", "= false needs contact_model = 'point'")
    if sim["contact_model"] == "patch" and sim["normal_model"] != "hertz":
        chk.fail("simulation.contact_model", f"= 'patch' needs normal_model = 'hertz' (it is {sim['normal_model']!r})")
    _check_prepare(chk, data)
    _check_analysis(chk, data["analysis"])
    steps = sim["steps"] if sim["steps"] is not None else max(1, round(sim["duration"] / sim["dt"]))
    return Case(path, data, int(steps))


#: the [prepare] keys each protocol reads (the others are refused: a key set for another
#: protocol is a mistake)
_PROTOCOL_KEYS = {
    "none": (),
    "grow": ("rate", "target_solid_fraction", "pressure", "kinetic", "every", "hold_mass", "max_steps"),
    "compress": ("rate", "pressure", "kinetic", "tolerance", "axes", "every", "keep", "max_steps"),
    "jamming_point": ("rate", "keep"),
}


def _check_prepare(chk: Checker, data: dict) -> None:
    p = data["prepare"]
    protocol = p["protocol"]
    defaults = {k: v.default for k, v in SCHEMA["prepare"].keys.items()}
    for k, v in p.items():
        if k not in _PROTOCOL_KEYS[protocol] and k != "protocol" and v != defaults[k]:
            chk.fail(f"prepare.{k}", f"does not apply to protocol = {protocol!r} (its keys: "
                     f"{', '.join(_PROTOCOL_KEYS[protocol]) or 'none'})")  # fmt: skip
    if protocol == "grow" and p["target_solid_fraction"] is None and p["pressure"] is None:
        chk.fail("prepare", "protocol = 'grow' needs target_solid_fraction or pressure (jammed) to stop at")
    if protocol == "compress":
        if p["pressure"] is None:
            chk.fail("prepare.pressure", "is required for protocol = 'compress' (the target p / E*)")
        axes = p["axes"]
        try:
            moving = axis_indices(axes)
        except ValueError:
            chk.fail("prepare.axes", f"= {axes!r} must name distinct axes among x, y, z")
        for k in moving:
            if not data["domain"]["periodic"][k]:
                chk.fail("prepare.axes", f"= {axes!r} moves {'xyz'[k]}, along which the box is not periodic "
                         "(domain.periodic)")  # fmt: skip


def _check_analysis(chk: Checker, a: dict) -> None:
    for name in a["what"]:
        if name not in WHAT:
            chk.fail("analysis.what", f"names {name!r}, which is not one of {', '.join(WHAT)}")
    if (a["flow_point"] is None) != (a["flow_normal"] is None):
        chk.fail("analysis", "flow_point and flow_normal go together (the plane of the mass flow)")
    if a["flow_normal"] is not None and not math.hypot(*a["flow_normal"]) > 0.0:
        chk.fail("analysis.flow_normal", f"= {a['flow_normal']!r} must not be zero")
    if "flow" in a["what"] and a["flow_point"] is None:
        chk.fail("analysis.what", "names 'flow', which needs flow_point and flow_normal (the plane)")


def _defined(names) -> str:
    return "defined: " + ", ".join(names)


def _check_references(chk: Checker, data: dict) -> None:
    """Names that refer to other tables, and keys that depend on each other."""
    materials, templates = data["materials"], data["templates"]
    for name, m in materials.items():
        try:
            Material(**m)
        except ValueError as exc:
            chk.fail(f"materials.{name}", f"is invalid: {exc}")
    for i, p in enumerate(data["pairs"]):
        if len(p["materials"]) != 2:
            chk.fail(f"pairs[{i}].materials", f"= {p['materials']!r} must name exactly two materials")
        for m in p["materials"]:
            if m not in materials:
                chk.fail(f"pairs[{i}].materials", f"names {m!r}, which is not a material ({_defined(materials)})")
    for name, t in templates.items():
        path = f"templates.{name}"
        if t["material"] not in materials:
            chk.fail(f"{path}.material", f"= {t['material']!r} is not a material ({_defined(materials)})")
        scale = t["scale"]
        if isinstance(scale, dict):
            need = ("min", "max") if scale["distribution"] == "uniform" else ("mean", "std")
            for k in need:
                if scale[k] is None:
                    chk.fail(f"{path}.scale.{k}", f"is required for a {scale['distribution']} distribution")
            if scale["distribution"] == "uniform" and not scale["max"] >= scale["min"]:
                chk.fail(f"{path}.scale", f"max = {scale['max']} must be >= min = {scale['min']}")
        try:
            for shape, _ in template_classes(t):
                shape.bounding_radius  # noqa: B018 - validates the shape
        except ValueError as exc:
            chk.fail(path, f"is invalid: {exc}")
    for i, ins in enumerate(data["insert"]):
        path = f"insert[{i}]"
        for t in ins["templates"]:
            if t not in templates:
                chk.fail(f"{path}.templates", f"names {t!r}, which is not a template ({_defined(templates)})")
        if ins["fractions"] is not None:
            if len(ins["fractions"]) != len(ins["templates"]):
                chk.fail(
                    f"{path}.fractions", f"has {len(ins['fractions'])} entries; templates has {len(ins['templates'])}"
                )
            if not sum(ins["fractions"]) > 0.0:
                chk.fail(f"{path}.fractions", "must not all be zero")
        _check_region(chk, f"{path}.region", ins["region"])
        kind = ins["kind"]
        if kind == "lattice" and ins["spacing"] is None:
            chk.fail(f"{path}.spacing", "is required for a lattice insertion (m)")
        if kind == "random" and ins["count"] is None:
            chk.fail(f"{path}.count", "is required for a random insertion")
        if kind == "pour" and (ins["rate"] is None) == (ins["mass_rate"] is None):
            chk.fail(path, "a pour needs exactly one of rate (1/s) or mass_rate (kg/s)")
        if kind != "pour":
            for k in ("rate", "mass_rate", "stop", "interval"):
                if ins[k] is not None:
                    chk.fail(f"{path}.{k}", f'applies only to kind = "pour" (this is {kind!r})')
    for i, p in enumerate(data["particles"]):
        if p["template"] not in templates:
            chk.fail(f"particles[{i}].template", f"= {p['template']!r} is not a template ({_defined(templates)})")
        q = p["orientation"]
        if len(q) != 4 or not math.fsum(c * c for c in q) > 0.0:
            chk.fail(f"particles[{i}].orientation", f"= {q!r} must be a non-zero quaternion [w, x, y, z]")
    for i, w in enumerate(data["walls"]):
        if w["material"] not in materials:
            chk.fail(f"walls[{i}].material", f"= {w['material']!r} is not a material ({_defined(materials)})")
        if not any(w["normal"]):
            chk.fail(f"walls[{i}].normal", f"= {w['normal']!r} must be non-zero")
    for i, c in enumerate(data["cylinders"]):
        if c["material"] not in materials:
            chk.fail(f"cylinders[{i}].material", f"= {c['material']!r} is not a material ({_defined(materials)})")
        if not any(c["axis"]):
            chk.fail(f"cylinders[{i}].axis", f"= {c['axis']!r} must be non-zero")
        if c["axial"] is not None and not c["axial"][0] < c["axial"][1]:
            chk.fail(f"cylinders[{i}].axial", f"= {c['axial']!r} must be [t0, t1] with t0 < t1 (m)")
    for i, m in enumerate(data["meshes"]):
        if m["material"] not in materials:
            chk.fail(f"meshes[{i}].material", f"= {m['material']!r} is not a material ({_defined(materials)})")
    from .textdump import COLUMNS

    for i, d in enumerate(data["dumps"]):
        unknown = [c for c in d["columns"] if c not in COLUMNS]
        if unknown or not d["columns"]:
            chk.fail(f"dumps[{i}].columns", f"= {d['columns']!r}: {unknown[0] if unknown else 'none'} is not a "
                     f"column (allowed: {', '.join(COLUMNS)})")  # fmt: skip
        file = Path(d["file"])
        if file.is_absolute() or ".." in file.parts or not file.name or d["file"].count("*") > 1:
            chk.fail(f"dumps[{i}].file", f"= {d['file']!r} must be a relative path inside the output folder, with "
                     "at most one *")  # fmt: skip


_REGION_KEYS = {"box": ("lo", "hi"), "cylinder": ("center", "axis", "radius", "length"), "sphere": ("center", "radius")}


def _check_region(chk: Checker, path: str, region: dict) -> None:
    kind = region["shape"]
    needed = _REGION_KEYS[kind]
    for k in needed:
        if region[k] is None:
            chk.fail(f"{path}.{k}", f"is required for a {kind} region")
    for k, v in region.items():
        if k != "shape" and v is not None and k not in needed:
            chk.fail(f"{path}.{k}", f"does not apply to a {kind} region (it takes {', '.join(needed)})")
    if kind == "box" and not all(h > lo for lo, h in zip(region["lo"], region["hi"], strict=True)):
        chk.fail(path, f"hi = {region['hi']} must exceed lo = {region['lo']} on every axis (m)")
    if kind == "cylinder" and not any(region["axis"]):
        chk.fail(f"{path}.axis", "must be non-zero")


def make_region(region: dict):
    """The sqdem.insert region a validated region table describes."""

    kind = region["shape"]
    if kind == "box":
        return insertion.Box(region["lo"], region["hi"])
    if kind == "cylinder":
        return insertion.Cylinder(region["center"], region["axis"], region["radius"], region["length"])
    return insertion.Sphere(region["center"], region["radius"])


def template_classes(template: dict) -> list[tuple[Superquadric, float]]:
    """The discrete (shape, number fraction) classes of a template: the product of its
    size classes (scale distribution binned into equal-width classes over [min, max] or
    mean +- 2.5 std, each weighted by its probability) and its shape classes (blockiness
    evenly spaced between min and max, equal weights)."""
    semi = np.asarray(template["semi_axes"], dtype=float)
    scale = template["scale"]
    if isinstance(scale, dict):
        n = scale["classes"]
        if scale["distribution"] == "uniform":
            edges = np.linspace(scale["min"], scale["max"], n + 1)
            scales, weights = 0.5 * (edges[1:] + edges[:-1]), np.full(n, 1.0 / n)
            if n == 1 or scale["max"] == scale["min"]:
                scales, weights = np.array([0.5 * (scale["min"] + scale["max"])]), np.array([1.0])
        else:
            from scipy import stats

            if scale["distribution"] == "normal":
                dist = stats.truncnorm(-scale["mean"] / scale["std"], np.inf, loc=scale["mean"], scale=scale["std"])
            else:  # lognormal with the given mean and standard deviation of the scale
                s2 = math.log(1.0 + (scale["std"] / scale["mean"]) ** 2)
                dist = stats.lognorm(math.sqrt(s2), scale=math.exp(math.log(scale["mean"]) - 0.5 * s2))
            lo = max(dist.ppf(0.005), 1e-6 * scale["mean"])
            hi = dist.ppf(0.995)
            edges = np.linspace(lo, hi, n + 1)
            weights = np.diff(dist.cdf(edges))
            scales, weights = 0.5 * (edges[1:] + edges[:-1]), weights / weights.sum()
    else:
        scales, weights = np.array([float(scale)]), np.array([1.0])
    block = template["blockiness"]
    if isinstance(block, dict):
        lo, hi = np.asarray(block["min"]), np.asarray(block["max"])
        n = block["classes"]
        blocks = [tuple(lo + (hi - lo) * (k / (n - 1) if n > 1 else 0.5)) for k in range(n)]
    else:
        blocks = [tuple(block)]
    return [(Superquadric(tuple(semi * s), b), float(w) / len(blocks)) for s, w in zip(scales, weights, strict=True)
            for b in blocks]  # fmt: skip


def reference_markdown() -> str:
    """The key reference of docs/case-file.md, generated from SCHEMA."""
    parts = []
    for name, key in SCHEMA.items():
        title = f"[[{name}]]" if name in _ARRAYS_OF_TABLES else (f"[{name}.NAME]" if name in _NAMED_TABLES else
                                                                f"[{name}]")  # fmt: skip
        parts.append(markdown(f"`{title}`", key.doc, key.keys))
    return "\n".join(parts)


def _mixture(case: Case, spec: dict) -> tuple[list[Superquadric], np.ndarray, list[Material]]:
    """The (shape, number fraction, material) classes of an insertion's templates."""
    data = case.data
    weights = spec["fractions"] or [1.0] * len(spec["templates"])
    total = float(sum(weights))
    shapes, fractions, materials = [], [], []
    for name, w in zip(spec["templates"], weights, strict=True):
        template = data["templates"][name]
        material = Material(**data["materials"][template["material"]])
        for shape, f in template_classes(template):
            shapes.append(shape)
            fractions.append(w / total * f)
            materials.append(material)
    return shapes, np.asarray(fractions), materials


def simulation_from_case(path) -> Simulation:
    """The simulation a TOML case file describes (docs/case-file.md), built and with its
    initial particles inserted, not run (``sqdem.from_case``; also ``Simulation.from_case``);
    raises sqdem.io.schema.CaseError (a ValueError naming the file and key) for an invalid
    case."""
    return build(load_case(path))


def build(case: Case, insert: bool = True, box=None):
    """The Simulation a validated case describes, not run. ``insert=False`` skips the
    initial (lattice and random) insertions, for a run that continues from a checkpoint;
    ``box`` ((lo, hi), m) replaces the case's, for one whose box a [prepare] compress moved."""

    d = case.data
    s = d["simulation"]
    sim = Simulation(box=d["domain"]["box"] if box is None else box, periodic=d["domain"]["periodic"], dt=s["dt"],
                     gravity=s["gravity"],
                     rotation_integrator=s["rotation_integrator"], neighbor_skin=s["neighbor_skin"],
                     contact_radius=s["contact_radius"], damping=s["damping"], normal_model=s["normal_model"],
                     hooke_velocity=s["hooke_velocity"], contact_model=s["contact_model"],
                     limit_normal_force=s["limit_normal_force"], rolling_model=s["rolling_model"],
                     allow_large_dt=s["allow_large_dt"], on_failure=s["on_failure"],
                     max_overlap_fraction=s["max_overlap_fraction"], max_lost=s["max_lost"],
                     processor_grid=d["parallel"]["grid"],
                     rebalance_threshold=d["parallel"]["rebalance_threshold"])  # fmt: skip
    materials = {name: Material(**m) for name, m in d["materials"].items()}
    for p in d["pairs"]:
        a, b = (materials[m] for m in p["materials"])
        sim.set_pair(a, b, restitution=p["restitution"], friction=p["friction"], rolling_friction=p["rolling_friction"],
                     cohesion_energy_density=p["cohesion_energy_density"])
    for w in d["walls"]:
        sim.add_wall(w["point"], w["normal"], materials[w["material"]], w["velocity"], w["bounds"],
                     w["angular_velocity"], w["origin"])  # fmt: skip
    for c in d["cylinders"]:
        sim.add_cylinder(c["point"], c["axis"], c["radius"], materials[c["material"]], c["side"] == "inside",
                         c["angular_velocity"], c["axial"])  # fmt: skip
    for k, m in enumerate(d["meshes"]):
        try:
            sim.add_mesh(Path(case.path).parent / m["file"], materials[m["material"]], m["scale"], m["offset"],
                         m["velocity"], m["angular_velocity"], m["origin"], m["merge_angle"])  # fmt: skip
        except ValueError as exc:
            raise CaseError(f"{case.path}: meshes[{k}].file: {exc}") from None
    for k, p in enumerate(d["particles"] if insert else []):
        template = d["templates"][p["template"]]
        shape = template_classes(template)[0][0]
        q = np.asarray(p["orientation"], dtype=float)
        try:
            sim.add_particles(shape, materials[template["material"]], [p["position"]], [q / np.linalg.norm(q)],
                              [p["velocity"]], [p["angular_velocity"]])  # fmt: skip
        except ValueError as exc:
            raise CaseError(f"{case.path}: particles[{k}]: {exc}") from None
    for k, spec in enumerate(d["insert"]):
        where = f"{case.path}: insert[{k}]"
        shapes, fractions, mats = _mixture(case, spec)
        region = make_region(spec["region"])
        rng = insertion.insertion_rng(s["seed"], k)
        try:
            orientation = insertion.Orientation.of(
                {"axis": spec["orientation_axis"]} if spec["orientation"] == "axis" else spec["orientation"])
        except ValueError as exc:
            raise CaseError(f"{where}: {exc}") from None
        if spec["kind"] == "pour":
            by_mass = spec["mass_rate"] is not None
            pour = insertion.Pour(region, shapes, spec["mass_rate"] if by_mass else spec["rate"], fractions=fractions,
                            by="mass" if by_mass else "number", densities=[m.density for m in mats],
                            start=spec["start"], stop=spec["stop"] if spec["stop"] is not None else INF,
                            interval=spec["interval"] or 100 * s["dt"], velocity=spec["velocity"], seed=s["seed"],
                            index=k, orientation=orientation)  # fmt: skip
            sim.add_pour(pour, mats)
            continue
        if not insert:
            continue
        try:
            if spec["kind"] == "lattice":
                margin = max(sh.bounding_radius for sh in shapes)
                sites = insertion.lattice(region, spec["spacing"], margin=margin)
                count = spec["count"] if spec["count"] is not None else len(sites)
                if count > len(sites):
                    raise CaseError(f"{where}: count = {count} exceeds the {len(sites)} lattice sites of the region "
                                    f"(spacing {spec['spacing']} m, margin {margin:.3g} m = the largest bounding "
                                    "radius)")  # fmt: skip
                positions = sites[:count]
                template = rng.choice(len(shapes), size=count, p=fractions / fractions.sum())
                orientations = orientation.draw(rng, count)
            else:
                x, q, (known, types) = sim.existing_particles()
                existing = (x, q, (list(known), types))
                placed = insertion.pack(region, shapes, spec["count"], rng, fractions=fractions, existing=existing,
                                        orientation=orientation)  # fmt: skip
                positions, orientations, template = placed.positions, placed.orientations, placed.template
        except CaseError:
            raise
        except ValueError as exc:
            raise CaseError(f"{where}: {exc}") from None
        for t in np.unique(template):
            rows = template == t
            velocity = np.tile(spec["velocity"], (int(rows.sum()), 1))
            try:
                sim.add_particles(shapes[t], mats[t], positions[rows], orientations[rows], velocity)
            except ValueError as exc:  # (a particle outside the box or on a wall's solid side)
                raise CaseError(f"{where}: {exc}") from None
    try:  # the time step against the inserted particles now (a pour's are checked when they arrive)
        sim.check_time_step()
    except ValueError as exc:
        raise CaseError(f"{case.path}: simulation.{exc}") from None
    return sim


if __name__ == "__main__":  # python -m sqdem.io.case: print the key reference
    print(reference_markdown())
