"""A small declarative schema for TOML case files: keys with types, ranges, defaults and
documentation; validation with messages naming the file, the key path and what is allowed;
and the Markdown key reference of docs/case-file.md, generated from the same table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

REQUIRED = object()


class CaseError(ValueError):
    """A case file is invalid; the message names the file, the key and what is allowed."""


@dataclass(frozen=True)
class Key:
    """One key of a table.

    kind: "float", "int", "bool", "str", "vec2", "vec3", "box" (two 3-vectors, lo < hi
    component-wise), "bools3", "ints3", "names" (list of strings), "floats" (list of numbers),
    "float_or_vec3", "table" (a sub-table with its own ``keys``), "float_or_table".
    lo/hi: bounds (inclusive unless lo_open/hi_open); choices: allowed strings.
    """

    kind: str
    doc: str
    default: Any = REQUIRED
    unit: str = ""
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    keys: dict[str, Key] = field(default_factory=dict)

    def allowed(self) -> str:
        """The allowed values, in words."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        parts = []
        if self.lo > -math.inf:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi < math.inf:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        text = " and ".join(parts) if parts else "any finite value"
        return text + (f" ({self.unit})" if self.unit else "")


_TYPE_WORDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "vec2": "a list of 2 numbers",
    "vec3": "a list of 3 numbers",
    "box": "two lists of 3 numbers, [[x0, y0, z0], [x1, y1, z1]]",
    "bools3": "a list of 3 booleans",
    "ints3": "a list of 3 integers",
    "names": "a list of strings",
    "floats": "a list of numbers",
    "float_or_vec3": "a number or a list of 3 numbers",
    "table": "a table",
    "float_or_table": "a number or a table",
    "vec2_or_table": "a list of 2 numbers or a table",
}


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class Checker:
    """Validates values against keys; ``where`` prefixes every message (the file)."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, path: str, message: str):
        raise CaseError(f"{self.where}: {path} {message}")

    def _number(self, path: str, key: Key, v) -> float:
        if not _is_number(v) or not math.isfinite(float(v)):
            self.fail(path, f"= {v!r} must be {_TYPE_WORDS['float']}, {key.allowed()}")
        v = float(v)
        ok = (v > key.lo if key.lo_open else v >= key.lo) and (v < key.hi if key.hi_open else v <= key.hi)
        if not ok:
            self.fail(path, f"= {v!r} is out of range: it must be {key.allowed()}")
        return v

    def value(self, path: str, key: Key, v):
        """The validated (and normalised) value of one key."""
        kind = key.kind
        wrong = f"= {v!r} must be {_TYPE_WORDS[kind]}"
        if kind == "float":
            return self._number(path, key, v)
        if kind == "int":
            if not isinstance(v, int) or isinstance(v, bool):
                self.fail(path, f"{wrong}, {key.allowed()}")
            self._number(path, key, v)
            return int(v)
        if kind == "bool":
            if not isinstance(v, bool):
                self.fail(path, wrong)
            return v
        if kind == "str":
            if not isinstance(v, str):
                self.fail(path, f"{wrong}: {key.allowed()}" if key.choices else wrong)
            if key.choices and v not in key.choices:
                self.fail(path, f"= {v!r} is not allowed: it must be {key.allowed()}")
            return v
        if kind in ("vec2", "vec3", "floats"):
            n = {"vec2": 2, "vec3": 3}.get(kind)
            if not isinstance(v, list) or (n is not None and len(v) != n) or not all(_is_number(x) for x in v):
                self.fail(path, wrong)
            return [self._number(f"{path}[{i}]", key, x) for i, x in enumerate(v)]
        if kind == "float_or_vec3":
            if _is_number(v):
                return self._number(path, key, v)
            return self.value(path, Key("vec3", key.doc, lo=key.lo, hi=key.hi, lo_open=key.lo_open,
                                        hi_open=key.hi_open, unit=key.unit), v)  # fmt: skip
        if kind == "bools3":
            if not isinstance(v, list) or len(v) != 3 or not all(isinstance(x, bool) for x in v):
                self.fail(path, wrong)
            return list(v)
        if kind == "ints3":
            if not isinstance(v, list) or len(v) != 3 or not all(isinstance(x, int) and not isinstance(x, bool)
                                                                 for x in v):  # fmt: skip
                self.fail(path, wrong)
            return [int(self._number(f"{path}[{i}]", key, x)) for i, x in enumerate(v)]
        if kind == "names":
            if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
                self.fail(path, f"= {v!r} must be a non-empty list of strings")
            return list(v)
        if kind == "box":
            ok = (
                isinstance(v, list)
                and len(v) == 2
                and all(
                    isinstance(r, list) and len(r) == 3 and all(_is_number(x) and math.isfinite(x) for x in r)
                    for r in v
                )
            )
            if not ok:
                self.fail(path, wrong)
            lo, hi = [float(x) for x in v[0]], [float(x) for x in v[1]]
            for d in range(3):
                if not hi[d] > lo[d]:
                    self.fail(path, f"= {v!r} is out of range: the upper corner must exceed the lower one along "
                                    f"{'xyz'[d]} ({key.unit or 'm'})")  # fmt: skip
            return [lo, hi]
        if kind == "table":
            if not isinstance(v, dict):
                self.fail(path, wrong)
            return self.table(path, key.keys, v)
        if kind in ("float_or_table", "vec2_or_table"):
            if kind == "float_or_table" and _is_number(v):
                return self._number(path, key, v)
            if kind == "vec2_or_table" and isinstance(v, list):
                return self.value(path, Key("vec2", key.doc, lo=key.lo, hi=key.hi, unit=key.unit), v)
            if not isinstance(v, dict):
                self.fail(path, wrong)
            return self.table(path, key.keys, v)
        raise AssertionError(kind)  # pragma: no cover

    def table(self, path: str, keys: dict[str, Key], data: dict) -> dict:
        """Validate a table: unknown keys, required keys, each value; defaults filled in."""
        if not isinstance(data, dict):
            self.fail(path, f"must be a table, got {data!r}")
        for name in data:
            if name not in keys:
                self.fail(f"{path}.{name}" if path else name, f"is not a known key (allowed: {', '.join(keys)})")
        out = {}
        for name, key in keys.items():
            sub = f"{path}.{name}" if path else name
            if name in data:
                out[name] = self.value(sub, key, data[name])
            elif key.default is REQUIRED:
                self.fail(sub, f"is required: {key.doc}")
            else:
                out[name] = key.default
        return out


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _default_text(key: Key) -> str:
    if key.default is REQUIRED:
        return "required"
    if key.default is None or key.default == {}:
        return "unset"
    return f"`{_toml(key.default)}`"


def markdown(heading: str, doc: str, keys: dict[str, Key], level: int = 3) -> str:
    """A Markdown section with a table of ``keys`` (and sections for their sub-tables)."""
    lines = [f"{'#' * level} {heading}", "", doc[0].upper() + doc[1:] + ".", "",
             "| key | type | default | allowed | meaning |", "| --- " * 5 + "|"]  # fmt: skip
    subs = []
    for name, key in keys.items():
        if key.kind == "box":
            allowed = f"lo < hi ({key.unit or 'm'})"
        elif key.kind in ("bool", "bools3", "names", "table") or (key.kind == "str" and not key.choices):
            allowed = ""
        else:
            allowed = key.allowed()
        row = (f"`{name}`", _TYPE_WORDS[key.kind], _default_text(key), allowed, key.doc)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
        if key.keys:
            inner = heading.rstrip("`").rstrip("]").lstrip("`").lstrip("[").lstrip("[")
            subs.append(markdown(f"`{name}` table of `{inner}`", f"the keys of `{name}` when it is a table",
                                 key.keys, level + 1))  # fmt: skip
    return "\n".join(lines + [""] + subs)
