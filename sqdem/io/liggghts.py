"""LIGGGHTS input decks: the superquadric subset read into a sqdem case (docs/liggghts.md).

``read_deck(path, variables)`` reads a LIGGGHTS 3.8 / LAMMPS-style input script and
returns a :class:`Deck`: the case tables it describes (the TOML case schema of
sqdem.io.case) and the deck line each key came from. ``Deck.toml()`` is that case as a
TOML file, commented with the lines; ``deck_case(path, variables)`` is the validated
:class:`~sqdem.io.case.Case`, parsed from that same text, so a deck and the case file
converted from it give the same run bit for bit.

The script is read as LAMMPS does, line by line: ``&`` continues a line, ``#`` starts a
comment outside quotes, ``${name}`` / ``$x`` substitute a variable and ``$(expr)`` an
expression, then the words are split (quotes keep spaces). Commands outside the subset are
an error naming the file, the line, the command and what is supported (a
:class:`DeckError`: ``sqdem run`` exits with status 2); commands that only tune LIGGGHTS'
own machinery are accepted with one info line each. A deck is one run: its ``run``
commands add up, and after the first only output commands may follow.
"""

from __future__ import annotations

import ast
import json
import logging
import math
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path

from ..shape import Superquadric
from .case import MAX_CASE_BYTES, Case, case_from_text
from .schema import CaseError

__all__ = ["DeckError", "Deck", "read_deck", "deck_case", "is_deck"]

log = logging.getLogger("sqdem")

#: commands accepted with an info line: they tune LIGGGHTS' own machinery
MACHINERY = {
    "atom_modify": "sqdem keeps its own particle maps",
    "communicate": "sqdem's ghosts reach one bounding diameter",
    "newton": "sqdem computes each pair once",
    "processors": "sqdem chooses its MPI grid ([parallel] grid)",
    "hard_particles": "sqdem takes any stiffness",
    "soft_particles": "sqdem takes any stiffness",
    "echo": "sqdem does not echo the deck",
    "log": "sqdem writes its log to the output folder",
}
#: thermo_style custom keywords sqdem's thermo.csv covers (its own columns)
THERMO_WORDS = ("step", "atoms", "ke", "time", "dt", "cpu", "vol", "numneigh")
#: the most nested variable substitutions on one line
MAX_SUBSTITUTIONS = 1000


class DeckError(CaseError):
    """A deck is outside the subset or malformed; the message names the file and line."""


@dataclass
class _Template:
    kind: str  # "superquadric" or "sphere"
    atom_type: int
    density: float
    semi_axes: tuple[float, float, float]
    blockiness: tuple[float, float] = (2.0, 2.0)
    line: int = 0


@dataclass
class _Atom:
    atom_id: int
    atom_type: int
    position: list[float]
    semi_axes: tuple[float, float, float] | None = None
    blockiness: tuple[float, float] = (2.0, 2.0)
    density: float | None = None
    quat: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    omega: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    line: int = 0


@dataclass
class _Fix:
    fix_id: str
    style: str
    line: int
    args: list[str]
    data: dict = field(default_factory=dict)


def is_deck(path: str | os.PathLike) -> bool:
    """Whether a file is named as a LIGGGHTS deck: in.*, *.in or *.liggghts."""
    name = Path(path).name
    return name.startswith("in.") or name.endswith(".in") or name.endswith(".liggghts")


_FUNCTIONS = {"sqrt": math.sqrt, "exp": math.exp, "ln": math.log, "log": math.log10, "abs": abs, "sin": math.sin,
              "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos, "atan": math.atan,
              "atan2": math.atan2, "ceil": math.ceil, "floor": math.floor, "round": round, "min": min,
              "max": max}  # fmt: skip
_CONSTANTS = {"PI": math.pi}


class Deck:
    """A LIGGGHTS deck read into case tables: ``data`` (the TOML case's tables, before
    validation), ``origin`` (key path -> deck line number), ``steps``. See read_deck."""

    def __init__(self, path: Path, variables: dict[str, str] | None = None) -> None:
        self.path = path
        self.variables: dict[str, tuple[str, str]] = {k: ("index", str(v)) for k, v in (variables or {}).items()}
        self.origin: dict[str, int] = {}
        self.line = 0
        self.command = ""
        self.atom_style: str | None = None
        self.periodic = [False, False, False]
        self.regions: dict[str, dict] = {}
        self.box: list[list[float]] | None = None
        self.n_types = 0
        self.dt: float | None = None
        self.skin: float | None = None
        self.properties: dict[str, tuple[int, list[float]]] = {}  # name -> (line, values)
        self.pair_model: tuple | None = None
        self.pair_coeff = False
        self.fixes: dict[str, _Fix] = {}
        self.atoms: list[_Atom] = []
        self.groups: dict[str, tuple[str, set[int]]] = {}  # name -> ("type" | "id", values)
        self.thermo_every: int | None = None
        self.dumps: dict[str, tuple[int, int]] = {}  # VTK dumps: id -> (line, every)
        self.text_dumps: dict[str, tuple[int, dict]] = {}  # dump custom: id -> (line, [[dumps]] entry)
        self.checkpoint_every: int | None = None
        self.steps = 0
        self.run_line = 0

    # --- messages -------------------------------------------------------------------------
    def fail(self, what: str, supported: str = "") -> DeckError:
        more = f"; supported: {supported}" if supported else ""
        return DeckError(f"{self.path}:{self.line}: {self.command}: {what}{more}")

    def info(self, what: str) -> None:
        log.info("%s:%d: %s: %s", self.path, self.line, self.command, what)

    def number(self, word: str, what: str, lo: float = -math.inf, positive: bool = False) -> float:
        try:
            value = float(word)
        except (TypeError, ValueError):
            raise self.fail(f"{what} = {word!r} is not a number") from None
        if not math.isfinite(value) or value < lo or (positive and not value > 0.0):
            bound = "> 0" if positive else f">= {lo:g}"
            raise self.fail(f"{what} = {word} is out of range: it must be finite and {bound}")
        return value

    def integer(self, word: str, what: str, lo: int = 0) -> int:
        try:
            value = int(word)
        except (TypeError, ValueError):
            raise self.fail(f"{what} = {word!r} is not an integer") from None
        if value < lo:
            raise self.fail(f"{what} = {value} is out of range: it must be >= {lo}")
        return value

    def need(self, words: list[str], count: int, usage: str) -> None:
        if len(words) < count:
            raise self.fail(f"needs {count - 1} arguments, got {len(words) - 1}", usage)

    def keep(self, key: str) -> None:
        self.origin[key] = self.line

    # --- reading --------------------------------------------------------------------------
    def read(self) -> None:
        try:
            size = self.path.stat().st_size
            if size > MAX_CASE_BYTES:
                raise DeckError(f"{self.path}: is {size / 2**20:.1f} MiB, more than a deck may be "
                                f"({MAX_CASE_BYTES // 2**20} MiB)")  # fmt: skip
            text = self.path.read_text()
        except FileNotFoundError:
            raise DeckError(f"{self.path}: no such deck") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise DeckError(f"{self.path}: cannot be read: {exc}") from None
        pending, first = "", 0
        for number, raw in enumerate(text.splitlines(), start=1):
            line = _strip_comment(raw).rstrip()
            if not pending:
                first = number
            if line.endswith("&"):
                pending += line[:-1] + " "
                continue
            whole, pending = pending + line, ""
            if whole.strip():
                self.line, self.command = first, whole.split()[0]
                self.execute(whole)
        if pending.strip():
            self.line, self.command = first, pending.split()[0]
            raise self.fail("the deck ends inside a continued line (a last '&')")
        if not self.steps:
            self.line, self.command = len(text.splitlines()), "run"
            raise self.fail("the deck has no run command: nothing to do")

    def execute(self, line: str) -> None:
        line = self.substitute(line)
        try:
            words = shlex.split(line, posix=True)
        except ValueError as exc:
            raise self.fail(f"cannot split the line into words: {exc}") from None
        if not words:
            return
        self.command = words[0]
        handler = getattr(self, "do_" + words[0].replace("/", "_"), None)
        if words[0] in MACHINERY:
            self.info(f"accepted and not needed ({MACHINERY[words[0]]})")
            return
        if handler is None:
            raise self.fail("is not in sqdem's LIGGGHTS subset", _SUPPORTED)
        if self.steps and words[0] not in _AFTER_RUN:
            raise self.fail("comes after a run: a deck is one run in sqdem (its runs add up, and only output "
                            "commands may follow the first)", ", ".join(sorted(_AFTER_RUN)))  # fmt: skip
        handler(words)

    def substitute(self, line: str) -> str:
        out, k, count = [], 0, 0
        while k < len(line):
            c = line[k]
            if c != "$" or k + 1 >= len(line):
                out.append(c)
                k += 1
                continue
            count += 1
            if count > MAX_SUBSTITUTIONS:
                raise self.fail(f"more than {MAX_SUBSTITUTIONS} substitutions on one line")
            nxt = line[k + 1]
            if nxt == "{":
                end = line.find("}", k + 2)
                if end < 0:
                    raise self.fail("an unterminated ${...}")
                out.append(self.value_of(line[k + 2 : end]))
                k = end + 1
            elif nxt == "(":
                depth, end = 0, -1
                for m in range(k + 1, len(line)):
                    depth += (line[m] == "(") - (line[m] == ")")
                    if depth == 0:
                        end = m
                        break
                if end < 0:
                    raise self.fail("an unterminated $(...)")
                out.append(_format(self.evaluate(line[k + 2 : end])))
                k = end + 1
            else:
                out.append(self.value_of(nxt))
                k += 2
        return "".join(out)

    def value_of(self, name: str) -> str:
        if name not in self.variables:
            raise self.fail(f"variable {name!r} is not defined"
                            + (f" (defined: {', '.join(sorted(self.variables))})" if self.variables else ""))
        style, value = self.variables[name]
        return _format(self.evaluate(value)) if style == "equal" else value

    def evaluate(self, expression: str) -> float:
        text = expression.replace("^", "**")
        try:
            tree = ast.parse(text.strip(), mode="eval")
        except SyntaxError:
            raise self.fail(f"cannot evaluate {expression!r}: not an arithmetic expression") from None
        try:
            value = self._eval(tree.body, 0)
        except (ArithmeticError, ValueError, TypeError) as exc:
            raise self.fail(f"cannot evaluate {expression!r}: {exc}") from None
        if not math.isfinite(value):
            raise self.fail(f"{expression!r} evaluates to {value}")
        return value

    def _eval(self, node, depth: int) -> float:
        if depth > 100:
            raise self.fail("an expression nested too deeply")
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.BinOp):
            a, b = self._eval(node.left, depth + 1), self._eval(node.right, depth + 1)
            ops = {ast.Add: lambda: a + b, ast.Sub: lambda: a - b, ast.Mult: lambda: a * b, ast.Div: lambda: a / b,
                   ast.Mod: lambda: math.fmod(a, b), ast.Pow: lambda: _power(a, b)}  # fmt: skip
            if type(node.op) in ops:
                return float(ops[type(node.op)]())
        if isinstance(node, ast.UnaryOp) and type(node.op) in (ast.USub, ast.UAdd):
            value = self._eval(node.operand, depth + 1)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.Name):
            if node.id in _CONSTANTS:
                return _CONSTANTS[node.id]
            if node.id.startswith("v_"):
                return float(self.number(self.value_of(node.id[2:]), f"v_{node.id[2:]}"))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS:
            if node.keywords:
                raise self.fail("keyword arguments in an expression")
            return float(_FUNCTIONS[node.func.id](*(self._eval(a, depth + 1) for a in node.args)))
        raise self.fail(f"{ast.unparse(node)!r} is not supported in an expression",
                        "numbers, + - * / ^ %, PI, v_name, " + ", ".join(_FUNCTIONS))  # fmt: skip

    # --- set-up ---------------------------------------------------------------------------
    def do_units(self, words):
        self.need(words, 2, "units si")
        if words[1] != "si":
            raise self.fail(f"units {words[1]} is not supported", "units si")

    def do_atom_style(self, words):
        self.need(words, 2, "atom_style superquadric | sphere | granular")
        if words[1] not in ("superquadric", "sphere", "granular"):
            raise self.fail(f"atom_style {words[1]} is not supported", "superquadric, sphere, granular")
        self.atom_style = words[1]

    def do_boundary(self, words):
        self.need(words, 4, "boundary x y z, each p, f, m or s")
        for axis, word in enumerate(words[1:4]):
            if word not in ("p", "f", "m", "s", "fm", "fs", "mf", "sf", "ff", "mm", "ss", "pp"):
                raise self.fail(f"boundary {word!r} is not supported", "p (periodic), f, m, s (non-periodic)")
            if "p" in word and word != "p" and word != "pp":
                raise self.fail(f"boundary {word!r} mixes periodic and non-periodic")
            self.periodic[axis] = word in ("p", "pp")
        self.keep("domain.periodic")

    def do_region(self, words):
        usage = "region ID block x0 x1 y0 y1 z0 z1 | cylinder x|y|z c1 c2 R lo hi | sphere x y z R [units box]"
        self.need(words, 3, usage)
        rid, style, rest = words[1], words[2], words[3:]
        if "units" in rest:
            k = rest.index("units")
            if k + 1 >= len(rest) or rest[k + 1] not in ("box", "lattice"):
                raise self.fail("units needs box or lattice", "units box (lattice: scale 1, LIGGGHTS' default)")
            rest = rest[:k] + rest[k + 2 :]
        if rest and rest[-1] in ("side",):
            raise self.fail("side is not supported")
        count = {"block": 6, "cylinder": 6, "sphere": 4}
        if style not in count:
            raise self.fail(f"region style {style} is not supported", "block, cylinder, sphere")
        if len(rest) != count[style]:
            raise self.fail(f"a {style} region takes {count[style]} numbers, got {len(rest)}", usage)
        if style == "cylinder":
            if rest[0] not in ("x", "y", "z"):
                raise self.fail(f"cylinder axis {rest[0]!r} must be x, y or z")
            axis = "xyz".index(rest[0])
            c1, c2, radius, lo, hi = (self.number(w, name) for w, name in
                                      zip(rest[1:], ("c1", "c2", "radius", "lo", "hi"), strict=True))  # fmt: skip
            if not radius > 0.0 or not hi > lo:
                raise self.fail(f"cylinder radius {radius:g} must be > 0 and hi {hi:g} > lo {lo:g}")
            centre = [c1, c2]
            centre.insert(axis, _tidy(0.5 * (lo + hi)))
            direction = [0.0, 0.0, 0.0]
            direction[axis] = 1.0
            region = {"shape": "cylinder", "center": centre, "axis": direction, "radius": radius,
                      "length": _tidy(hi - lo)}  # fmt: skip
        else:
            values = [self.number(w, f"{style} argument {k + 1}") for k, w in enumerate(rest)]
            if style == "block":
                lo, hi = values[0::2], values[1::2]
                if not all(h > low for low, h in zip(lo, hi, strict=True)):
                    raise self.fail(f"block bounds {values} must have each upper above its lower")
                region = {"shape": "box", "lo": lo, "hi": hi}
            else:
                if not values[3] > 0.0:
                    raise self.fail(f"sphere radius {values[3]:g} must be > 0")
                region = {"shape": "sphere", "center": values[:3], "radius": values[3]}
        self.regions[rid] = region | {"_line": self.line}

    def do_create_box(self, words):
        self.need(words, 3, "create_box N region-ID")
        self.n_types = self.integer(words[1], "number of atom types", 1)
        region = self._region(words[2])
        if region["shape"] != "box":
            raise self.fail(f"the box region {words[2]!r} must be a block")
        self.box = [list(region["lo"]), list(region["hi"])]
        self.keep("domain.box")

    def do_neighbor(self, words):
        self.need(words, 3, "neighbor SKIN bin")
        self.skin = self.number(words[1], "skin", positive=True)
        if words[2] not in ("bin", "nsq"):
            raise self.fail(f"neighbor style {words[2]} is not supported", "bin")
        self.keep("simulation.neighbor_skin")

    def do_neigh_modify(self, words):
        known = {"delay", "every", "check", "one", "page", "contact_distance_factor"}
        unknown = [w for w in words[1::2] if w not in known]
        if unknown:
            raise self.fail(f"neigh_modify {unknown[0]} is not supported", ", ".join(sorted(known)))
        self.info("accepted and not needed (sqdem rebuilds its list when a particle has moved half the skin)")

    def do_timestep(self, words):
        self.need(words, 2, "timestep DT")
        self.dt = self.number(words[1], "timestep", positive=True)
        self.keep("simulation.dt")

    def do_variable(self, words):
        self.need(words, 3, "variable NAME equal EXPR | string TEXT | index V1 [V2 ...]")
        name, style = words[1], words[2]
        if style not in ("equal", "string", "index"):
            raise self.fail(f"variable style {style} is not supported", "equal, string, index")
        if style == "index" and name in self.variables:  # (as LAMMPS: -var and an earlier index win)
            return
        self.need(words, 4, "variable NAME equal EXPR | string TEXT | index V1 [V2 ...]")
        text = " ".join(words[3:]) if style != "index" else words[3]
        if style == "equal":
            self.evaluate(text)  # (an error now, on its line)
        self.variables[name] = (style, text)

    def do_print(self, words):
        from ..mpi import launched_rank

        if launched_rank() == 0:  # (every rank reads the deck)
            print(" ".join(words[1:]))

    def do_group(self, words):
        self.need(words, 4, "group NAME type T... | id I...")
        if words[2] not in ("type", "id"):
            raise self.fail(f"group style {words[2]} is not supported", "type, id")
        values = {self.integer(w, f"group {words[2]}", 1) for w in words[3:]}
        self.groups[words[1]] = (words[2], values)

    # --- contact model --------------------------------------------------------------------
    def model(self, words: list[str], start: int, stop_words=()) -> tuple[tuple, int]:
        """The contact model of pair_style gran / fix wall/gran from words[start:] up to
        one of stop_words: (normal, rolling, cohesion, radius, limit_force), next index."""
        usage = ("model hertz | hooke tangential history [rolling_friction cdt | off] [cohesion sjkr | off] "
                 "[surface superquadric | default] [curvatureLimitFactor F] [meanCurvature | gaussianCurvature "
                 "yes | no] [limitForce on | off] [tangential_damping on]")  # fmt: skip
        normal, tangential, rolling, cohesion, radius = None, None, "off", "off", "volume_equivalent"
        limit = "off"
        k = start
        while k < len(words) and words[k] not in stop_words:
            key = words[k]
            if k + 1 >= len(words):
                raise self.fail(f"{key} needs a value", usage)
            value = words[k + 1]
            if key == "model":
                if value not in ("hertz", "hooke"):
                    raise self.fail(f"model {value} is not supported", "hertz, hooke")
                normal = value
            elif key == "tangential":
                if value != "history":
                    raise self.fail(f"tangential {value} is not supported", "history")
                tangential = value
            elif key == "rolling_friction":
                if value not in ("cdt", "epsd2", "off"):
                    raise self.fail(f"rolling_friction {value} is not supported", "cdt, epsd2, off")
                rolling = value
            elif key == "cohesion":
                if value not in ("sjkr", "off"):
                    raise self.fail(f"cohesion {value} is not supported", "sjkr, off")
                cohesion = value
            elif key == "surface":
                if value not in ("superquadric", "default"):
                    raise self.fail(f"surface {value} is not supported", "superquadric, default")
            elif key in ("meanCurvature", "gaussianCurvature"):
                if value == "yes":
                    radius = "curvature"
            elif key == "curvatureLimitFactor":
                self.number(value, key, lo=0.0)
            elif key == "limitForce":
                if value not in ("on", "off"):
                    raise self.fail(f"limitForce {value} must be on or off")
                limit = value
            elif key == "tangential_damping":
                if value != "on":
                    raise self.fail("tangential_damping off is not supported", "on")
            else:
                raise self.fail(f"contact model keyword {key} is not supported", usage)
            k += 2
        if normal is None or tangential is None:
            raise self.fail("the contact model needs model and tangential", usage)
        if radius == "curvature":
            self.info("meanCurvature/gaussianCurvature yes: sqdem's curvature radius is the Gaussian radius of the "
                      "principal curvatures, clamped to 0.01-10 x the semi-axes (no curvatureLimitFactor)")
        return (normal, rolling, cohesion, radius, limit), k

    def do_pair_style(self, words):
        self.need(words, 2, "pair_style gran model hertz tangential history ...")
        if words[1] != "gran":
            raise self.fail(f"pair_style {words[1]} is not supported", "gran")
        self.need(words, 4, "pair_style gran model hertz tangential history ...")
        self.pair_model, _ = self.model(words, 2)
        for key in ("simulation.normal_model", "simulation.contact_radius", "simulation.damping",
                    "simulation.limit_normal_force"):
            self.keep(key)

    def do_pair_coeff(self, words):
        if words[1:3] != ["*", "*"]:
            raise self.fail(f"pair_coeff {' '.join(words[1:])} is not supported", "pair_coeff * *")
        self.pair_coeff = True

    # --- fixes ----------------------------------------------------------------------------
    def do_fix(self, words):
        self.need(words, 4, "fix ID group style args")
        fid, group, style = words[1], words[2], words[3]
        handler = getattr(self, "fix_" + style.replace("/", "_"), None)
        if handler is None:
            raise self.fail(f"fix style {style} is not in sqdem's LIGGGHTS subset", _SUPPORTED_FIXES)
        if group != "all":
            raise self.fail(f"fix group {group!r}: sqdem applies {style} to all particles", "all")
        fix = _Fix(fid, style, self.line, words[4:])
        handler(fix)
        self.fixes[fid] = fix

    def do_unfix(self, words):
        self.need(words, 2, "unfix ID")
        fix = self.fixes.get(words[1])
        if fix is None:
            raise self.fail(f"no fix {words[1]!r} to remove")
        if self.steps and not (fix.style == "insert/pack" or fix.style.startswith("particle")):
            raise self.fail(f"removing fix {words[1]} ({fix.style}) after a run changes the set-up between runs")
        if not self.steps:
            del self.fixes[words[1]]

    def fix_property_global(self, fix):
        args = fix.args
        if len(args) < 2:
            raise self.fail("property/global needs a name and a style")
        name, style, values = args[0], args[1], args[2:]
        per_type = {"youngsModulus", "poissonsRatio"}
        per_pair = {"coefficientRestitution", "coefficientFriction", "coefficientRollingFriction",
                    "cohesionEnergyDensity"}  # fmt: skip
        if name in per_type:
            if style != "peratomtype":
                raise self.fail(f"{name} must be peratomtype")
            numbers = [self.number(v, f"{name} value") for v in values]
        elif name in per_pair:
            if style != "peratomtypepair":
                raise self.fail(f"{name} must be peratomtypepair")
            if not values:
                raise self.fail(f"{name} needs the number of types, then their values")
            n = self.integer(values[0], f"{name} number of types", 1)
            numbers = [self.number(v, f"{name} value") for v in values[1:]]
            if len(numbers) != n * n:
                raise self.fail(f"{name} peratomtypepair {n} needs {n * n} values, got {len(numbers)}")
        elif name == "characteristicVelocity":
            if style != "scalar" or len(values) != 1:
                raise self.fail("characteristicVelocity must be scalar V")
            numbers = [self.number(values[0], name, positive=True)]
        else:
            raise self.fail(f"property/global {name} is not supported",
                            ", ".join(sorted(per_type | per_pair | {"characteristicVelocity"})))  # fmt: skip
        self.properties[name] = (self.line, numbers)

    def fix_nve_superquadric(self, fix):
        if fix.args and fix.args[0] == "integration_scheme":
            self.info("integration_scheme: sqdem integrates rotations with its own no-squish scheme")

    fix_nve_sphere = fix_nve_superquadric

    def fix_gravity(self, fix):
        args = fix.args
        if len(args) != 5 or args[1] != "vector":
            raise self.fail("gravity needs G vector X Y Z", "fix ID all gravity G vector X Y Z")
        g = self.number(args[0], "gravity magnitude")
        v = [self.number(w, "gravity vector component") for w in args[2:5]]
        norm = math.sqrt(sum(c * c for c in v))
        if norm == 0.0:
            raise self.fail("the gravity vector is zero")
        fix.data["gravity"] = [g * c / norm for c in v]

    def fix_particletemplate_superquadric(self, fix):
        self._template(fix, "superquadric", {"shape": 4, "blockiness": 3})

    def fix_particletemplate_sphere(self, fix):
        self._template(fix, "sphere", {"radius": 2})

    def _template(self, fix, kind, shape_keys):
        args = fix.args
        if not args:
            raise self.fail("needs a seed")
        self.integer(args[0], "seed", 1)
        values: dict[str, list[str]] = {}
        k = 1
        sizes = {"atom_type": 1, "density": 2, "volume_limit": 1, "relative": 1} | shape_keys
        while k < len(args):
            key = args[k]
            if key not in sizes:
                raise self.fail(f"keyword {key} is not supported", ", ".join(sizes))
            values[key] = args[k + 1 : k + 1 + sizes[key]]
            if len(values[key]) != sizes[key]:
                raise self.fail(f"{key} needs {sizes[key]} values")
            k += 1 + sizes[key]
        for key in ("atom_type", "density") + tuple(shape_keys):
            if key not in values:
                raise self.fail(f"the template needs {key}")
        for key in ("density",) + tuple(shape_keys):
            if values[key][0] != "constant":
                raise self.fail(f"{key} {values[key][0]} is not supported", f"{key} constant ...")
        if values.get("relative", ["no"])[0] != "no":
            raise self.fail("relative yes is not supported", "relative no")
        atom_type = self._type(values["atom_type"][0])
        density = self.number(values["density"][1], "density", positive=True)
        if kind == "sphere":
            r = self.number(values["radius"][1], "radius", positive=True)
            fix.data["template"] = _Template(kind, atom_type, density, (r, r, r), line=self.line)
        else:
            semi = tuple(self.number(w, "shape semi-axis", positive=True) for w in values["shape"][1:])
            block = tuple(self.number(w, "blockiness", lo=2.0) for w in values["blockiness"][1:])
            fix.data["template"] = _Template(kind, atom_type, density, semi, block, line=self.line)

    def fix_particledistribution_discrete(self, fix):
        args = fix.args
        if len(args) < 4:
            raise self.fail("needs a seed, the number of templates, then template-ID weight pairs")
        self.integer(args[0], "seed", 1)
        n = self.integer(args[1], "number of templates", 1)
        pairs = args[2:]
        if len(pairs) != 2 * n:
            raise self.fail(f"{n} templates need {2 * n} words (template-ID weight), got {len(pairs)}")
        templates, weights = [], []
        for tid, w in zip(pairs[0::2], pairs[1::2], strict=True):
            if tid not in self.fixes or "template" not in self.fixes[tid].data:
                raise self.fail(f"{tid!r} is not a particle template")
            templates.append(tid)
            weights.append(self.number(w, f"weight of {tid}", lo=0.0))
        if not sum(weights) > 0.0:
            raise self.fail("the weights must not all be zero")
        fix.data["distribution"] = (templates, weights)

    def _distribution(self, fid: str) -> tuple[list[str], list[float]]:
        if fid not in self.fixes or "distribution" not in self.fixes[fid].data:
            raise self.fail(f"{fid!r} is not a particledistribution/discrete")
        templates, mass_weights = self.fixes[fid].data["distribution"]
        masses = [self._template_of(t).density * _volume(self._template_of(t)) for t in templates]
        numbers = [w / m for w, m in zip(mass_weights, masses, strict=True)]  # (LIGGGHTS' weights are by mass)
        total = sum(numbers)
        return templates, [x / total for x in numbers]

    def _template_of(self, fid: str) -> _Template:
        return self.fixes[fid].data["template"]

    def _insert_keywords(self, args: list[str], sizes: dict[str, int]) -> dict[str, list[str]]:
        values: dict[str, list[str]] = {}
        k = 0
        while k < len(args):
            key = args[k]
            if key == "vel" or key == "omega":
                if k + 1 >= len(args) or args[k + 1] != "constant":
                    raise self.fail(f"{key} {args[k + 1] if k + 1 < len(args) else ''} is not supported",
                                    f"{key} constant X Y Z")  # fmt: skip
                values[key] = args[k + 2 : k + 5]
                if len(values[key]) != 3:
                    raise self.fail(f"{key} constant needs 3 values")
                k += 5
                continue
            if key == "orientation":
                if k + 1 >= len(args):
                    raise self.fail("orientation needs random, template or constant Q0 Q1 Q2 Q3")
                if args[k + 1] == "constant":
                    values[key] = args[k + 1 : k + 6]
                    k += 6
                else:
                    values[key] = args[k + 1 : k + 2]
                    k += 2
                continue
            if key not in sizes:
                raise self.fail(f"keyword {key} is not supported", ", ".join(sorted(sizes) + ["vel", "omega",
                                                                                               "orientation"]))
            values[key] = args[k + 1 : k + 1 + sizes[key]]
            if len(values[key]) != sizes[key]:
                raise self.fail(f"{key} needs {sizes[key]} value(s)")
            k += 1 + sizes[key]
        return values

    def _orientation(self, values) -> str:
        word = values.get("orientation", ["template"])
        if word[0] == "random":
            return "random"
        if word[0] == "template":
            return "identity"
        if word[0] == "constant":
            q = [self.number(w, "orientation constant") for w in word[1:]]
            if len(q) == 4 and q[0] > 0.0 and q[1] == q[2] == q[3] == 0.0:
                return "identity"
            raise self.fail(f"orientation constant {' '.join(word[1:])} is not supported",
                            "orientation random | template | constant 1 0 0 0")  # fmt: skip
        raise self.fail(f"orientation {word[0]} is not supported", "random, template, constant 1 0 0 0")

    def _insert_common(self, fix, values, needed: str) -> dict:
        seed = self.integer(fix.args[1], "seed", 1) if fix.args[:1] == ["seed"] else None
        if seed is None or len(fix.args) < 4 or fix.args[2] != "distributiontemplate":
            raise self.fail(f"needs seed S distributiontemplate ID first ({needed})")
        templates, fractions = self._distribution(fix.args[3])
        if "region" not in values:
            raise self.fail("needs region ID")
        region = {k: v for k, v in self._region(values["region"][0]).items() if not k.startswith("_")}
        omega = [self.number(w, "omega") for w in values.get("omega", ["0", "0", "0"])]
        if any(omega):
            raise self.fail("omega constant other than 0 0 0 is not supported (sqdem inserts at rest)")
        if values.get("overlapcheck", ["yes"])[0] != "yes":
            self.info("overlapcheck no: sqdem always inserts without overlaps")
        if values.get("all_in", ["no"])[0] == "no":
            self.info("all_in no: sqdem inserts each particle wholly inside the region (all_in yes)")
        return {"seed": seed, "templates": templates, "fractions": fractions, "region": region,
                "velocity": [self.number(w, "vel") for w in values.get("vel", ["0", "0", "0"])],
                "orientation": self._orientation(values)}  # fmt: skip

    _GENERAL = {"verbose": 1, "maxattempt": 1, "insert_every": 1, "overlapcheck": 1, "all_in": 1,
                "random_distribute": 1, "compress_tags": 1, "start": 1, "region": 1, "ntry_mc": 1,
                "check_dist_from_subdomain_border": 1}  # fmt: skip

    def fix_insert_pack(self, fix):
        sizes = self._GENERAL | {"volumefraction_region": 1, "particles_in_region": 1, "mass_in_region": 1}
        values = self._insert_keywords(fix.args[4:], sizes)
        spec = self._insert_common(fix, values, "fix ID all insert/pack seed S distributiontemplate D ...")
        if values.get("insert_every", ["once"])[0] != "once":
            raise self.fail("insert_every N (repeated filling) is not supported", "insert_every once")
        if "start" in values:
            raise self.fail("start is not supported (sqdem packs at the start)")
        targets = [k for k in ("volumefraction_region", "particles_in_region", "mass_in_region") if k in values]
        if len(targets) != 1:
            raise self.fail("needs exactly one of volumefraction_region, particles_in_region, mass_in_region")
        spec["target"] = (targets[0], self.number(values[targets[0]][0], targets[0], positive=True))
        fix.data["insert"] = spec

    def fix_insert_rate_region(self, fix):
        sizes = self._GENERAL | {"nparticles": 1, "mass": 1, "particlerate": 1, "massrate": 1}
        values = self._insert_keywords(fix.args[4:], sizes)
        spec = self._insert_common(fix, values, "fix ID all insert/rate/region seed S distributiontemplate D ...")
        amounts = [k for k in ("nparticles", "mass") if k in values]
        rates = [k for k in ("particlerate", "massrate") if k in values]
        if len(amounts) != 1 or len(rates) != 1:
            raise self.fail("needs one of nparticles / mass and one of particlerate / massrate")
        if "insert_every" not in values:
            raise self.fail("needs insert_every N (steps)")
        spec["amount"] = (amounts[0], self.number(values[amounts[0]][0], amounts[0], positive=True))
        spec["rate"] = (rates[0], self.number(values[rates[0]][0], rates[0], positive=True))
        spec["every"] = self.integer(values["insert_every"][0], "insert_every", 1)
        spec["start"] = self.integer(values["start"][0], "start", 0) if "start" in values else 0
        fix.data["pour"] = spec

    def fix_mesh_surface(self, fix):
        args = fix.args
        if len(args) < 4 or args[0] != "file" or args[2] != "type":
            raise self.fail("needs file F type T first", "fix ID all mesh/surface file F type T [scale S] [move X Y Z]")
        path = Path(args[1])
        if not path.is_absolute():
            path = self.path.parent / path
        mesh = {"file": str(path), "type": self._type(args[3]), "scale": 1.0, "offset": [0.0, 0.0, 0.0]}
        k = 4
        while k < len(args):
            key = args[k]
            if key == "scale" and k + 1 < len(args):
                s = self.number(args[k + 1], "scale", positive=True)
                mesh["scale"] *= s
                mesh["offset"] = [s * c for c in mesh["offset"]]
                k += 2
            elif key == "move" and k + 3 < len(args):
                d = [self.number(w, "move") for w in args[k + 1 : k + 4]]
                mesh["offset"] = [a + b for a, b in zip(mesh["offset"], d, strict=True)]
                k += 4
            elif key in ("curvature", "curvature_tolerant", "verbose", "heal") and k + 1 < len(args):
                k += 2
            else:
                raise self.fail(f"mesh/surface keyword {key} is not supported (or lacks its values)",
                                "scale S, move X Y Z, curvature, curvature_tolerant, verbose, heal")  # fmt: skip
        fix.data["mesh"] = mesh

    def fix_move_mesh(self, fix):
        args = fix.args
        if len(args) < 3 or args[0] != "mesh":
            raise self.fail("needs mesh ID then linear VX VY VZ or rotate origin X Y Z axis X Y Z period T")
        target = self.fixes.get(args[1])
        if target is None or "mesh" not in target.data:
            raise self.fail(f"{args[1]!r} is not a mesh/surface fix")
        mesh = target.data["mesh"]
        if "velocity" in mesh or "angular_velocity" in mesh:
            raise self.fail(f"mesh {args[1]} already moves: sqdem takes one move/mesh per mesh")
        if args[2] == "linear" and len(args) == 6:
            mesh["velocity"] = [self.number(w, "linear velocity") for w in args[3:6]]
        elif args[2] == "rotate" and len(args) == 13 and (args[3], args[7], args[11]) == ("origin", "axis", "period"):
            origin = [self.number(w, "origin") for w in args[4:7]]
            axis = [self.number(w, "axis") for w in args[8:11]]
            period = self.number(args[12], "period", positive=True)
            norm = math.sqrt(sum(c * c for c in axis))
            if norm == 0.0:
                raise self.fail("the rotation axis is zero")
            mesh["angular_velocity"] = [2.0 * math.pi / period * c / norm for c in axis]
            mesh["origin"] = origin
        else:
            raise self.fail(f"move/mesh {' '.join(args[2:])} is not supported",
                            "linear VX VY VZ; rotate origin X Y Z axis X Y Z period T")  # fmt: skip
        mesh["moved_at"] = self.line

    def fix_wall_gran(self, fix):
        args = fix.args
        model, k = self.model(args, 0, stop_words=("primitive", "mesh"))
        if self.pair_model is not None and model != self.pair_model:
            raise self.fail("the wall's contact model differs from pair_style's: sqdem uses one for all contacts")
        fix.data["model"] = model
        if k >= len(args):
            raise self.fail("needs primitive type T ... or mesh n_meshes K meshes ...")
        if args[k] == "primitive":
            rest = args[k + 1 :]
            if len(rest) < 4 or rest[0] != "type":
                raise self.fail("primitive needs type T then xplane|yplane|zplane X or xcylinder|... R C1 C2")
            atom_type, style, values = self._type(rest[1]), rest[2], rest[3:]
            extra: dict = {}
            if "shear" in values:
                s = values.index("shear")
                if s + 2 >= len(values) or values[s + 1] not in ("x", "y", "z"):
                    raise self.fail("shear needs a direction x|y|z and a speed")
                velocity = [0.0, 0.0, 0.0]
                velocity["xyz".index(values[s + 1])] = self.number(values[s + 2], "shear speed")
                extra["velocity"] = velocity
                values = values[:s] + values[s + 3 :]
            for flag in ("store_force", "store_force_contact"):
                if flag in values:
                    s = values.index(flag)
                    values = values[:s] + values[s + 2 :]
            if style in ("xplane", "yplane", "zplane"):
                if len(values) != 1:
                    raise self.fail(f"{style} takes one position")
                fix.data["plane"] = ("xyz".index(style[0]), self.number(values[0], style), atom_type, extra)
            elif style in ("xcylinder", "ycylinder", "zcylinder"):
                if len(values) != 3:
                    raise self.fail(f"{style} takes radius c1 c2")
                radius, c1, c2 = (self.number(w, style) for w in values)
                if not radius > 0.0:
                    raise self.fail(f"{style} radius {radius:g} must be > 0")
                if extra:
                    raise self.fail("shear is not supported on a cylinder")
                fix.data["cylinder"] = ("xyz".index(style[0]), radius, c1, c2, atom_type)
            else:
                raise self.fail(f"primitive {style} is not supported", "xplane, yplane, zplane, xcylinder, ycylinder, "
                                "zcylinder")  # fmt: skip
        elif args[k] == "mesh":
            rest = args[k + 1 :]
            if len(rest) < 4 or rest[0] != "n_meshes" or rest[2] != "meshes":
                raise self.fail("mesh needs n_meshes K meshes ID1 ... IDK")
            n = self.integer(rest[1], "n_meshes", 1)
            ids = rest[3 : 3 + n]
            if len(ids) != n or len(rest) > 3 + n:
                raise self.fail(f"n_meshes {n} needs {n} mesh IDs, got {len(rest) - 3}")
            for mid in ids:
                if mid not in self.fixes or "mesh" not in self.fixes[mid].data:
                    raise self.fail(f"{mid!r} is not a mesh/surface fix")
            fix.data["meshes"] = ids
        else:
            raise self.fail(f"{args[k]} is not supported", "primitive, mesh")

    # --- particles ------------------------------------------------------------------------
    def do_create_atoms(self, words):
        self.need(words, 6, "create_atoms T single X Y Z [units box]")
        if words[2] != "single":
            raise self.fail(f"create_atoms {words[2]} is not supported", "create_atoms T single X Y Z")
        rest = words[6:]
        if rest and not (rest[0] == "units" and len(rest) == 2 and rest[1] in ("box", "lattice")):
            raise self.fail(f"create_atoms keywords {' '.join(rest)} are not supported", "units box")
        atom_type = self._type(words[1])
        position = [self.number(w, "position") for w in words[3:6]]
        self.atoms.append(_Atom(len(self.atoms) + 1, atom_type, position, line=self.line))

    def _selected(self, style: str, word: str) -> list[_Atom]:
        if style == "atom":
            ids = _range(word, len(self.atoms))
            if ids is None:
                raise self.fail(f"atom {word!r} must be an id or a range I*J")
            return [a for a in self.atoms if a.atom_id in ids]
        if style == "type":
            types = _range(word, self.n_types)
            if types is None:
                raise self.fail(f"type {word!r} must be a type or a range I*J")
            return [a for a in self.atoms if a.atom_type in types]
        if style == "group":
            return self._group(word)
        raise self.fail(f"set {style} is not supported", "atom, type, group")

    def _group(self, name: str) -> list[_Atom]:
        if name == "all":
            return list(self.atoms)
        if name not in self.groups:
            raise self.fail(f"group {name!r} is not defined")
        style, values = self.groups[name]
        return [a for a in self.atoms if (a.atom_type if style == "type" else a.atom_id) in values]

    def do_set(self, words):
        self.need(words, 5, "set atom|type|group ID keyword values ...")
        atoms = self._selected(words[1], words[2])
        k = 3
        sizes = {"shape": 3, "blockiness": 2, "density": 1, "quat": 4, "diameter": 1, "vx": 1, "vy": 1, "vz": 1,
                 "omega": 3, "type": 1}  # fmt: skip
        while k < len(words):
            key = words[k]
            if key not in sizes:
                raise self.fail(f"set keyword {key} is not supported", ", ".join(sizes))
            values = words[k + 1 : k + 1 + sizes[key]]
            if len(values) != sizes[key]:
                raise self.fail(f"{key} needs {sizes[key]} value(s)")
            for atom in atoms:
                if key == "shape":
                    atom.semi_axes = tuple(self.number(w, "shape", positive=True) for w in values)
                elif key == "diameter":
                    r = 0.5 * self.number(values[0], "diameter", positive=True)
                    atom.semi_axes = (r, r, r)
                elif key == "blockiness":
                    atom.blockiness = tuple(self.number(w, "blockiness", lo=2.0) for w in values)
                elif key == "density":
                    atom.density = self.number(values[0], "density", positive=True)
                elif key == "quat":
                    axis = [self.number(w, "quat axis") for w in values[:3]]
                    angle = math.radians(self.number(values[3], "quat angle (degrees)"))
                    norm = math.sqrt(sum(c * c for c in axis))
                    if norm == 0.0:
                        raise self.fail("the quat axis is zero")
                    atom.quat = [math.cos(angle / 2)] + [math.sin(angle / 2) * c / norm for c in axis]
                elif key in ("vx", "vy", "vz"):
                    atom.velocity["xyz".index(key[1])] = self.number(values[0], key)
                elif key == "omega":
                    atom.omega = [self.number(w, "omega") for w in values]
                else:
                    atom.atom_type = self._type(values[0])
                atom.line = max(atom.line, self.line)
            k += 1 + sizes[key]

    def do_velocity(self, words):
        self.need(words, 6, "velocity GROUP set VX VY VZ [sum no] [units box]")
        if words[2] != "set":
            raise self.fail(f"velocity {words[2]} is not supported", "velocity GROUP set VX VY VZ")
        rest = words[6:]
        for k in range(0, len(rest), 2):
            if rest[k : k + 2] not in (["sum", "no"], ["units", "box"]):
                raise self.fail(f"velocity keywords {' '.join(rest)} are not supported", "sum no, units box")
        for atom in self._group(words[1]):
            for d, w in enumerate(words[3:6]):
                if w != "NULL":
                    atom.velocity[d] = self.number(w, "velocity")
            atom.line = max(atom.line, self.line)

    # --- output and running ---------------------------------------------------------------
    def do_thermo(self, words):
        self.need(words, 2, "thermo N")
        self.thermo_every = self.integer(words[1], "thermo interval", 1)
        self.keep("output.thermo_every")

    def do_thermo_style(self, words):
        if len(words) < 2 or words[1] not in ("custom", "one"):
            raise self.fail(f"thermo_style {' '.join(words[1:2])} is not supported", "custom, one")
        for w in words[2:]:
            if w not in THERMO_WORDS and not w.startswith("c_") and not w.startswith("v_"):
                raise self.fail(f"thermo keyword {w} is not supported", ", ".join(THERMO_WORDS) + ", c_ID, v_NAME")
        self.info("sqdem's thermo.csv has its own columns (step, time, particles, kinetic energies, contacts, ...)")

    def do_thermo_modify(self, words):
        rest = words[1:]
        for k in range(0, len(rest), 2):
            pair = rest[k : k + 2]
            if pair not in (["lost", "ignore"], ["lost", "warn"], ["norm", "no"], ["norm", "yes"]):
                raise self.fail(f"thermo_modify {' '.join(pair)} is not supported", "lost ignore | warn, norm no")
        self.info("lost particles are counted in thermo.csv's lost column")

    def do_compute(self, words):
        self.need(words, 4, "compute ID all erotate/superquadric | erotate/sphere | ke")
        if words[3] not in ("erotate/superquadric", "erotate/sphere", "ke", "erotate"):
            raise self.fail(f"compute {words[3]} is not supported", "erotate/superquadric, erotate/sphere, ke")

    def do_dump(self, words):
        from .textdump import COLUMNS

        self.need(words, 5, "dump ID all custom | custom/vtk N FILE columns ...")
        if words[2] != "all":
            raise self.fail(f"dump group {words[2]!r}: sqdem dumps all particles", "all")
        style = words[3]
        if style not in ("custom", "custom/vtk", "mesh/stl", "mesh/vtk"):
            raise self.fail(f"dump style {style} is not supported", "custom, custom/vtk, mesh/stl, mesh/vtk")
        every = self.integer(words[4], "dump interval", 1)
        if style == "custom":
            self.need(words, 7, "dump ID all custom N FILE column ...")
            file, columns = words[5], words[6:]
            unknown = [c for c in columns if c not in COLUMNS]
            if unknown:
                raise self.fail(f"dump custom column {unknown[0]} is not supported", " ".join(COLUMNS))
            if Path(file).is_absolute() or ".." in Path(file).parts or file.count("*") > 1:
                raise self.fail(f"dump file {file!r} must be a relative path inside the output folder, with at "
                                "most one *")  # fmt: skip
            self.text_dumps[words[1]] = (self.line, {"every": every, "file": file, "columns": columns})
            return
        self.dumps[words[1]] = (self.line, every)
        what = "the mesh walls in walls.pvd" if style.startswith("mesh") else "sqdem's VTK series (particles.pvd)"
        self.info(f"written as {what} every {every} steps")

    def do_dump_modify(self, words):
        self.info("accepted and not needed (sqdem's VTK output has its own format)")

    def do_undump(self, words):
        self.need(words, 2, "undump ID")
        if words[1] not in self.dumps and words[1] not in self.text_dumps:
            raise self.fail(f"no dump {words[1]!r} to remove")
        if not self.steps:
            self.dumps.pop(words[1], None)
            self.text_dumps.pop(words[1], None)

    def do_restart(self, words):
        self.need(words, 2, "restart N FILE")
        self.checkpoint_every = self.integer(words[1], "restart interval", 1)
        self.info("written as sqdem checkpoints (checkpoints/ in the output folder)")
        self.keep("output.checkpoint_every")

    def do_run(self, words):
        self.need(words, 2, "run N [upto]")
        n = self.integer(words[1], "run steps", 0)
        rest = words[2:]
        if rest and rest != ["upto"]:
            raise self.fail(f"run keywords {' '.join(rest)} are not supported", "run N, run N upto")
        self.steps = max(self.steps, n) if rest == ["upto"] else self.steps + n
        self.run_line = self.line
        self.keep("simulation.steps")

    # --- helpers --------------------------------------------------------------------------
    def _region(self, rid: str) -> dict:
        if rid not in self.regions:
            raise self.fail(f"region {rid!r} is not defined"
                            + (f" (defined: {', '.join(self.regions)})" if self.regions else ""))
        return self.regions[rid]

    def _type(self, word: str) -> int:
        t = self.integer(word, "atom type", 1)
        if self.n_types and t > self.n_types:
            raise self.fail(f"atom type {t} is out of range: create_box made {self.n_types} types")
        return t

    # --- the case -------------------------------------------------------------------------
    def case_data(self) -> dict:
        """The TOML case's tables (before validation)."""
        self.command = "deck"
        if self.box is None:
            self.line = self.run_line
            raise self.fail("no create_box: the deck defines no box")
        if self.dt is None:
            self.line = self.run_line
            raise self.fail("no timestep")
        if self.pair_model is None or not self.pair_coeff:
            self.line = self.run_line
            raise self.fail("no pair_style gran and pair_coeff * *")
        normal, rolling, cohesion, radius, limit = self.pair_model
        gravity = [0.0, 0.0, 0.0]
        for fix in self.fixes.values():
            if "gravity" in fix.data:
                gravity = fix.data["gravity"]
                self.origin["simulation.gravity"] = fix.line
        sim = {"dt": self.dt, "steps": self.steps, "gravity": gravity, "normal_model": normal,
               "contact_radius": radius, "damping": "liggghts", "limit_normal_force": limit == "on"}  # fmt: skip
        if normal == "hooke":
            line, values = self.properties.get("characteristicVelocity", (0, []))
            if not values:
                self.line = self.run_line
                raise self.fail("model hooke needs fix property/global characteristicVelocity scalar V")
            sim["hooke_velocity"] = values[0]
            self.origin["simulation.hooke_velocity"] = line
        if self.skin is not None:
            sim["neighbor_skin"] = self.skin
        data: dict = {"simulation": sim, "domain": {"box": self.box, "periodic": list(self.periodic)},
                      "materials": {}, "pairs": [], "templates": {}, "particles": [], "insert": [], "walls": [],
                      "cylinders": [], "meshes": [], "dumps": [], "output": {}}  # fmt: skip
        if rolling == "epsd2":
            sim["rolling_model"] = "epsd2"
            self.origin["simulation.rolling_model"] = self.origin.get("simulation.normal_model", 0)
        materials = _Materials(self, rolling != "off", cohesion == "sjkr")
        seeds = [(fix.data[kind]["seed"], fix.line) for fix in self.fixes.values() for kind in ("insert", "pour")
                 if kind in fix.data]  # fmt: skip
        if seeds:  # (sqdem draws every insertion from one seed: the first insertion's)
            sim["seed"] = seeds[0][0] % 2**31
            self.origin["simulation.seed"] = seeds[0][1]
        # templates of the insertions, and the particles of create_atoms
        for fix in self.fixes.values():
            if "template" in fix.data:
                t = fix.data["template"]
                data["templates"][fix.fix_id] = {"semi_axes": list(t.semi_axes), "blockiness": list(t.blockiness),
                                                 "material": materials.of(t.atom_type, t.density, t.line)}
                self.origin[f"templates.{fix.fix_id}"] = t.line
        shapes: dict[tuple, str] = {}
        for atom in self.atoms:
            self.line = atom.line
            if atom.semi_axes is None:
                if self.atom_style in ("sphere", "granular"):
                    atom.semi_axes = (0.5, 0.5, 0.5)  # (LAMMPS' default diameter 1)
                else:
                    raise self.fail(f"atom {atom.atom_id} has no shape (set atom {atom.atom_id} shape A B C)")
            if atom.density is None:
                atom.density = 1.0  # (LAMMPS' default density)
                self.info(f"atom {atom.atom_id} has no density: LAMMPS' default 1 kg/m^3")
            material = materials.of(atom.atom_type, atom.density, atom.line)
            key = (atom.semi_axes, tuple(atom.blockiness), material)
            if key not in shapes:
                shapes[key] = f"atom{atom.atom_id}"
                data["templates"][shapes[key]] = {"semi_axes": list(atom.semi_axes),
                                                  "blockiness": list(atom.blockiness), "material": material}
                self.origin[f"templates.{shapes[key]}"] = atom.line
            data["particles"].append({"template": shapes[key], "position": atom.position, "orientation": atom.quat,
                                      "velocity": atom.velocity, "angular_velocity": atom.omega})  # fmt: skip
            self.origin[f"particles.{len(data['particles']) - 1}"] = atom.line
        for fix in self.fixes.values():
            self.line = fix.line
            if "insert" in fix.data:
                data["insert"].append(self._packing(fix))
                self.origin[f"insert.{len(data['insert']) - 1}"] = fix.line
            elif "pour" in fix.data:
                data["insert"].append(self._pour(fix))
                self.origin[f"insert.{len(data['insert']) - 1}"] = fix.line
        centre = [0.5 * (a + b) for a, b in zip(*self.box, strict=True)]
        for fix in self.fixes.values():
            self.line = fix.line
            if "plane" in fix.data:
                axis, position, atom_type, extra = fix.data["plane"]
                point = [0.0, 0.0, 0.0]
                point[axis] = position
                normal_vector = [0.0, 0.0, 0.0]
                if position == centre[axis]:
                    raise self.fail("a plane through the box's middle: sqdem's planes act on one side (the side of "
                                    "the box's centre)")  # fmt: skip
                normal_vector[axis] = 1.0 if centre[axis] > position else -1.0
                wall = {"point": point, "normal": normal_vector, "material": materials.wall(atom_type)} | extra
                data["walls"].append(wall)
                self.origin[f"walls.{len(data['walls']) - 1}"] = fix.line
            elif "cylinder" in fix.data:
                axis, radius, c1, c2, atom_type = fix.data["cylinder"]
                point = [c1, c2]
                point.insert(axis, 0.0)
                direction = [0.0, 0.0, 0.0]
                direction[axis] = 1.0
                off = [centre[d] - point[d] for d in range(3) if d != axis]
                inside = math.hypot(*off) < radius
                data["cylinders"].append({"point": point, "axis": direction, "radius": radius,
                                          "side": "inside" if inside else "outside",
                                          "material": materials.wall(atom_type)})  # fmt: skip
                self.origin[f"cylinders.{len(data['cylinders']) - 1}"] = fix.line
            elif "meshes" in fix.data:
                for mid in fix.data["meshes"]:
                    m = self.fixes[mid].data["mesh"]
                    entry = {"file": m["file"], "material": materials.wall(m["type"]), "scale": m["scale"],
                             "offset": m["offset"]}  # fmt: skip
                    for key in ("velocity", "angular_velocity", "origin"):
                        if key in m:
                            entry[key] = m[key]
                    data["meshes"].append(entry)
                    self.origin[f"meshes.{len(data['meshes']) - 1}"] = self.fixes[mid].line
        data["materials"] = materials.tables
        data["pairs"] = materials.pairs()
        out = data["output"]
        if self.thermo_every is not None:
            out["thermo_every"] = self.thermo_every
        every = [*self.dumps.values(), *((line, spec["every"]) for line, spec in self.text_dumps.values())]
        if every:  # (VTK frames at the most frequent dump: a dump custom also gets the VTK series)
            line, out["frame_every"] = min(every, key=lambda d: d[1])
            self.origin["output.frame_every"] = line
        if self.checkpoint_every is not None:
            out["checkpoint_every"] = self.checkpoint_every
        for line, spec in self.text_dumps.values():
            data["dumps"].append(spec)
            self.origin[f"dumps.{len(data['dumps']) - 1}"] = line
        return data

    def _packing(self, fix) -> dict:
        spec = fix.data["insert"]
        kind, value = spec["target"]
        count = self._count(spec, kind, value)
        return {"kind": "random", "templates": spec["templates"], "fractions": spec["fractions"],
                "region": spec["region"], "count": count, "velocity": spec["velocity"],
                "orientation": spec["orientation"]}  # fmt: skip

    def _count(self, spec, kind: str, value: float) -> int:
        templates = [self._template_of(t) for t in spec["templates"]]
        volume = sum(f * _volume(t) for f, t in zip(spec["fractions"], templates, strict=True))
        mass = sum(f * _volume(t) * t.density for f, t in zip(spec["fractions"], templates, strict=True))
        if kind == "particles_in_region":
            count = value
        elif kind == "volumefraction_region":
            if not value < 1.0:
                raise self.fail(f"volumefraction_region = {value:g} must be below 1")
            count = value * _region_volume(spec["region"]) / volume
        else:
            count = value / mass
        if round(count) < 1:
            raise self.fail(f"{kind} {value:g} asks for {count:.3g} particles: fewer than one")
        return int(round(count))

    def _pour(self, fix) -> dict:
        spec = fix.data["pour"]
        templates = [self._template_of(t) for t in spec["templates"]]
        mass = sum(f * _volume(t) * t.density for f, t in zip(spec["fractions"], templates, strict=True))
        rate_kind, rate = spec["rate"]
        amount_kind, amount = spec["amount"]
        per_second = rate if rate_kind == "particlerate" else rate / mass
        total = amount if amount_kind == "nparticles" else amount / mass
        start = spec["start"] * self.dt
        pour = {"kind": "pour", "templates": spec["templates"], "fractions": spec["fractions"],
                "region": spec["region"], "velocity": spec["velocity"], "orientation": spec["orientation"],
                "start": _tidy(start), "stop": _tidy(start + total / per_second),
                "interval": _tidy(spec["every"] * self.dt)}  # fmt: skip
        pour["rate" if rate_kind == "particlerate" else "mass_rate"] = rate
        return pour

    def toml(self, base: str | os.PathLike | None = None) -> str:
        """The case as a TOML file, each key commented with the deck line it came from; the
        mesh files named relative to ``base`` (the folder the case file goes to; default
        the deck's)."""
        data = self.case_data()
        base = Path(base) if base is not None else self.path.parent
        for mesh in data["meshes"]:
            mesh["file"] = Path(os.path.relpath(mesh["file"], base)).as_posix()
        return _toml(data, self.origin, self.path)


class _Materials:
    """sqdem materials of a deck: one per (atom type, density), their pair table from the
    peratomtypepair properties."""

    def __init__(self, deck: Deck, rolling: bool, cohesion: bool) -> None:
        self.deck, self.rolling, self.cohesion = deck, rolling, cohesion
        self.tables: dict[str, dict] = {}
        self.kinds: dict[str, int] = {}  # name -> atom type
        self.by_type: dict[int, list[str]] = {}

    def _property(self, name: str, t1: int, t2: int | None = None, default=None) -> float:
        deck = self.deck
        if name not in deck.properties:
            if default is not None:
                return default
            raise deck.fail(f"fix property/global {name} is needed and missing")
        line, values = deck.properties[name]
        n = deck.n_types
        if t2 is None:
            if len(values) < n:
                raise deck.fail(f"{name} has {len(values)} values for {n} atom types (line {line})")
            return values[t1 - 1]
        if len(values) != n * n:
            raise deck.fail(f"{name} has {len(values)} values for {n} x {n} type pairs (line {line})")
        a, b = values[(t1 - 1) * n + (t2 - 1)], values[(t2 - 1) * n + (t1 - 1)]
        if a != b:
            raise deck.fail(f"{name} is not symmetric: types {t1}-{t2} {a:g}, {t2}-{t1} {b:g} (line {line})")
        return a

    def _pair_values(self, t1: int, t2: int) -> dict:
        out = {"restitution": self._property("coefficientRestitution", t1, t2),
               "friction": self._property("coefficientFriction", t1, t2)}  # fmt: skip
        out["rolling_friction"] = self._property("coefficientRollingFriction", t1, t2) if self.rolling else 0.0
        out["cohesion_energy_density"] = self._property("cohesionEnergyDensity", t1, t2) if self.cohesion else 0.0
        return out

    def of(self, atom_type: int, density: float, line: int) -> str:
        for name in self.by_type.get(atom_type, []):
            if self.tables[name]["density"] == density:
                return name
        name = f"type{atom_type}" if atom_type not in self.by_type else f"type{atom_type}_{density:g}kgm3"
        self.tables[name] = {"density": density, "youngs_modulus": self._property("youngsModulus", atom_type),
                             "poisson_ratio": self._property("poissonsRatio", atom_type)}  # fmt: skip
        self.tables[name] |= self._pair_values(atom_type, atom_type)
        self.kinds[name] = atom_type
        self.by_type.setdefault(atom_type, []).append(name)
        self.deck.origin[f"materials.{name}"] = self.deck.properties.get("youngsModulus", (line,))[0]
        return name

    def wall(self, atom_type: int) -> str:
        if atom_type in self.by_type:
            return self.by_type[atom_type][0]
        return self.of(atom_type, 1000.0, self.deck.line)  # (a wall's density does not matter: it is rigid)

    def pairs(self) -> list[dict]:
        names = list(self.tables)
        out = []
        for k, a in enumerate(names):
            for b in names[k + 1 :]:
                values = self._pair_values(self.kinds[a], self.kinds[b])
                same = {key: self.tables[a][key] for key in values} == {key: self.tables[b][key] for key in values}
                if same and values == {key: self.tables[a][key] for key in values}:
                    continue  # (what mixing gives anyway)
                if self.tables[a] == self.tables[b]:  # (sqdem's materials are one by value)
                    raise self.deck.fail(f"atom types {self.kinds[a]} and {self.kinds[b]} have the same properties "
                                         "but other pair coefficients between them: sqdem cannot tell them apart")

                out.append({"materials": [a, b]} | values)
        return out


def _strip_comment(line: str) -> str:
    quote = None
    for k, c in enumerate(line):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#":
            return line[:k]
    return line


def _format(value: float) -> str:
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else repr(float(value))


def _tidy(value: float) -> float:
    """A derived value at 15 significant digits (0.009, not 0.009000000000000001)."""
    return float(f"{value:.15g}")


def _power(a: float, b: float) -> float:
    if abs(b) > 1e3 or (a == 0.0 and b < 0.0):
        raise ValueError(f"{a:g}^{b:g} is out of range")
    return a**b


def _range(word: str, top: int) -> set[int] | None:
    try:
        if "*" in word:
            lo, hi = word.split("*", 1)
            return set(range(int(lo) if lo else 1, (int(hi) if hi else top) + 1))
        return {int(word)}
    except ValueError:
        return None


def _volume(t: _Template) -> float:
    return Superquadric(t.semi_axes, t.blockiness).volume


def _region_volume(region: dict) -> float:
    if region["shape"] == "box":
        return math.prod(h - lo for lo, h in zip(region["lo"], region["hi"], strict=True))
    if region["shape"] == "cylinder":
        return math.pi * region["radius"] ** 2 * region["length"]
    return 4.0 / 3.0 * math.pi * region["radius"] ** 3


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml(data: dict, origin: dict[str, int], path: Path) -> str:
    def note(key: str) -> str:
        return f"  # {path.name}:{origin[key]}" if key in origin else ""

    lines = [f"# sqdem case converted from the LIGGGHTS deck {path.name} (sqdem convert); each key names the",
             "# deck line it came from. docs/liggghts.md lists what maps to what.", ""]  # fmt: skip
    for table in ("simulation", "domain", "output"):
        if not data[table] and table == "output":
            continue
        lines.append(f"[{table}]")
        for key, value in data[table].items():
            lines.append(f"{key} = {_toml_value(value)}{note(f'{table}.{key}')}")
        lines.append("")
    for table in ("materials", "templates"):
        for name, entry in data[table].items():
            lines.append(f"[{table}.{name}]{note(f'{table}.{name}')}")
            lines.extend(f"{key} = {_toml_value(value)}" for key, value in entry.items())
            lines.append("")
    for table in ("pairs", "particles", "insert", "walls", "cylinders", "meshes", "dumps"):
        for k, entry in enumerate(data[table]):
            lines.append(f"[[{table}]]{note(f'{table}.{k}')}")
            lines.extend(f"{key} = {_toml_value(value)}" for key, value in entry.items())
            lines.append("")
    return "\n".join(lines)


_AFTER_RUN = {"run", "thermo", "thermo_style", "thermo_modify", "print", "echo", "log", "dump", "undump",
              "dump_modify", "unfix", "variable", "compute"}  # fmt: skip
_SUPPORTED_FIXES = ("property/global, nve/superquadric, nve/sphere, gravity, particletemplate/superquadric, "
                    "particletemplate/sphere, particledistribution/discrete, insert/pack, insert/rate/region, "
                    "mesh/surface, move/mesh, wall/gran")  # fmt: skip
_SUPPORTED = ("units, atom_style, boundary, region, create_box, neighbor, neigh_modify, timestep, variable, print, "
              "group, pair_style, pair_coeff, fix (" + _SUPPORTED_FIXES + "), unfix, create_atoms, set, velocity, "
              "thermo, thermo_style, thermo_modify, compute, dump, dump_modify, undump, restart, run; accepted "
              "with an info line: " + ", ".join(sorted(MACHINERY)) + " (docs/liggghts.md)")  # fmt: skip


def read_deck(path: str | os.PathLike, variables: dict[str, str] | None = None) -> Deck:
    """Read a LIGGGHTS deck (see the module docstring); ``variables``: -var name value."""
    deck = Deck(Path(path), variables)
    deck.read()
    return deck


def deck_case(path: str | os.PathLike, variables: dict[str, str] | None = None) -> Case:
    """The validated case a deck describes (parsed from its converted TOML text)."""
    deck = read_deck(path, variables)
    return case_from_text(deck.toml(), deck.path)
