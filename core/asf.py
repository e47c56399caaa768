"""Acclaim skeleton files (ASF): reader and writer.

The dataclasses keep the file's own units for lengths (the conversion to metres belongs to
core/skeleton.py) but hold every angle in radians, whatever `:units angle` says, so the
kinematics never has to care. The writer turns angles back into the declared unit.
Every malformed input raises core.errors.ParseError naming the line; nothing else escapes.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError, ParseError

ROOT = "root"
ROTATIONS = ("rx", "ry", "rz")
CHANNELS = ("tx", "ty", "tz", "rx", "ry", "rz", "l")
ANGLE_UNITS = {"deg": "deg", "degree": "deg", "degrees": "deg",
               "rad": "rad", "radian": "rad", "radians": "rad"}
_LINE_BREAK = re.compile(r"\r\n|\r|\n")
# The spec treats commas and parentheses as whitespace.
_TOKEN = re.compile(r"[^\s,()]+")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INFINITY = re.compile(r"[+-]?inf(?:inity)?\Z", re.IGNORECASE)


@dataclass
class AsfRoot:
    order: tuple[str, ...]
    axis: str
    position: np.ndarray
    orientation: np.ndarray


@dataclass
class AsfBone:
    name: str
    id: int | None
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dof: tuple[str, ...]
    limits: list[tuple[float, float]]
    bodymass: float | None = None
    cofmass: float | None = None


@dataclass
class AsfSkeleton:
    name: str
    version: str
    units: dict
    documentation: str
    root: AsfRoot
    bones: list[AsfBone]
    hierarchy: dict[str, list[str]]
    skins: list[str] = field(default_factory=list)

    def bone(self, name) -> AsfBone:
        for bone in self.bones:
            if bone.name == name:
                return bone
        raise KeyError(name)

    def parent_of(self, name) -> str:
        for parent, children in self.hierarchy.items():
            if name in children:
                return parent
        raise KeyError(name)


# --------------------------------------------------------------------------- reading

def split_lines(text: str) -> list[str]:
    """Lines as an editor numbers them (CRLF, CR and LF all end a line)."""
    return _LINE_BREAK.split(text)


def decode(data: bytes) -> str:
    """Files are ASCII in practice; fall back to Latin-1 so no byte can stop a read."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def tokens_of(line: str) -> list[tuple[str, int]]:
    """(token, 1-based column) of a line, its comment removed."""
    code = line.split("#", 1)[0]
    return [(m.group(), m.start() + 1) for m in _TOKEN.finditer(code)]


def number(path, line, token, col, what="a number", allow_inf=False) -> float:
    if _NUMBER.match(token) or (allow_inf and _INFINITY.match(token)):
        return float(token)
    raise ParseError(path, line, col, what, token)


class _Reader:
    def __init__(self, text: str, path: str):
        self.path = path
        self.lines = split_lines(text)

    def error(self, line, col, expected, found=None):
        return ParseError(self.path, line, col, expected, found)

    def eof(self, expected):
        return self.error(len(self.lines), 0, expected, "end of file")

    # Sections: a line whose first token starts with ':' opens one; it runs to the next.
    def sections(self):
        sections = []
        for index, raw in enumerate(self.lines):
            toks = tokens_of(raw)
            if toks and toks[0][0].startswith(":"):
                sections.append((toks[0][0].lower(), index + 1, toks[1:], []))
            elif sections:
                sections[-1][3].append((index + 1, raw))
            elif toks:
                raise self.error(index + 1, toks[0][1], "a ':keyword' (comments only before it)",
                                 toks[0][0])
        return sections

    def parse(self) -> AsfSkeleton:
        readers = {":version": self.version, ":name": self.name, ":units": self.units,
                   ":documentation": self.documentation, ":root": self.root,
                   ":bonedata": self.bonedata, ":hierarchy": self.hierarchy}
        seen, skins = {}, []
        for keyword, line, rest, body in self.sections():
            if keyword == ":skin":
                skins.append(self.rest_of_line(line, rest, "a skin file name"))
                self.expect_empty(body)
            elif keyword not in readers:
                raise self.error(line, 1, "an ASF keyword (" + ", ".join(readers) + ", :skin)",
                                 keyword)
            elif keyword in seen:
                raise self.error(line, 1, f"one {keyword} section (the first is at line "
                                 f"{seen[keyword][0]})", keyword)
            else:
                seen[keyword] = (line, rest, body)
        for required in (":root", ":bonedata", ":hierarchy"):
            if required not in seen:
                raise self.eof(f"a {required} section")
        # Units first: the angle unit decides how the other sections read their angles.
        units = self.units(*seen[":units"]) if ":units" in seen else default_units()
        self.to_radians = math.pi / 180.0 if units["angle"] == "deg" else 1.0
        values = {key: readers[key](*args) for key, args in seen.items()
                  if key not in (":units", ":hierarchy")}
        bones = values[":bonedata"]
        return AsfSkeleton(name=values.get(":name", ""), version=values.get(":version", ""),
                           units=units, documentation=values.get(":documentation", ""),
                           root=values[":root"], bones=bones,
                           hierarchy=self.hierarchy(*seen[":hierarchy"], bones=bones),
                           skins=skins)

    def rest_of_line(self, line, rest, what):
        if not rest:
            raise self.error(line, 0, what, "end of line")
        raw = self.lines[line - 1].split("#", 1)[0]
        return raw[rest[0][1] - 1:].strip()

    def expect_empty(self, body):
        for line, raw in body:
            toks = tokens_of(raw)
            if toks:
                raise self.error(line, toks[0][1], "a ':keyword'", toks[0][0])

    def version(self, line, rest, body):
        self.expect_empty(body)
        return self.rest_of_line(line, rest, "a version number")

    def name(self, line, rest, body):
        self.expect_empty(body)
        return self.rest_of_line(line, rest, "a skeleton name")

    def units(self, line, rest, body):
        """Key/value pairs, on the keyword's line or below it, one pair or more per line."""
        units = default_units()
        pairs = [(line, t) for t in rest] + [(n, t) for n, raw in body for t in tokens_of(raw)]
        if len(pairs) % 2:
            n, (tok, col) = pairs[-1]
            raise self.error(n, col + len(tok), f"a value for unit '{tok}'", "end of line")
        given = set()
        for (n, (key, kcol)), (_, (value, vcol)) in zip(pairs[::2], pairs[1::2]):
            key = key.lower()
            if key in given:
                raise self.error(n, kcol, "each unit once", key)
            given.add(key)
            if key == "angle":
                if value.lower() not in ANGLE_UNITS:
                    raise self.error(n, vcol, "an angle unit (deg or rad)", value)
                units[key] = ANGLE_UNITS[value.lower()]
            elif key in ("mass", "length"):
                units[key] = number(self.path, n, value, vcol, f"a number for {key}")
                if not units[key] > 0:
                    raise self.error(n, vcol, f"a positive {key} unit", value)
            else:
                units[key] = float(value) if _NUMBER.match(value) else value
        return units

    def documentation(self, line, rest, body):
        text_lines = []
        if rest:
            text_lines.append(self.lines[line - 1][rest[0][1] - 1:].strip())
        text_lines += [raw.strip() for _, raw in body]
        while text_lines and not text_lines[-1]:
            text_lines.pop()
        while text_lines and not text_lines[0]:
            text_lines.pop(0)
        return "\n".join(text_lines)

    def fields(self, body):
        """(line, keyword, keyword column, value tokens) for each non-empty line."""
        for line, raw in body:
            toks = tokens_of(raw)
            if toks:
                yield line, toks[0][0].lower(), toks[0][1], toks[1:]

    def numbers(self, line, toks, count, what, after_col):
        if len(toks) < count:
            col = toks[-1][1] + len(toks[-1][0]) if toks else after_col
            raise self.error(line, col, f"{count} numbers for {what}", "end of line")
        if len(toks) > count:
            raise self.error(line, toks[count][1], f"{count} numbers for {what}", toks[count][0])
        return np.array([number(self.path, line, t, c, f"a number for {what}") for t, c in toks])

    def rotation_order(self, line, tok, col, what):
        order = tok.upper()
        if sorted(order) != ["X", "Y", "Z"]:
            raise self.error(line, col, f"a rotation order for {what} (a permutation of XYZ)", tok)
        return order

    def root(self, line, rest, body):
        if rest:
            raise self.error(line, rest[0][1], "the root fields on the lines below", rest[0][0])
        found = {}
        last = line
        for n, key, kcol, toks in self.fields(body):
            last = n
            if key in found:
                raise self.error(n, kcol, f"one root '{key}' (first at line {found[key][0]})", key)
            if key == "order":
                if not toks:
                    raise self.error(n, kcol + len(key), "root channels (tx ty tz rx ry rz)",
                                     "end of line")
                order = []
                for tok, col in toks:
                    if tok.lower() not in CHANNELS[:6] or tok.lower() in order:
                        raise self.error(n, col, "a root channel (tx ty tz rx ry rz, each once)",
                                         tok)
                    order.append(tok.lower())
                value = tuple(order)
            elif key == "axis":
                if len(toks) != 1:
                    raise self.error(n, toks[1][1] if toks else kcol + 4,
                                     "one rotation order for the root axis",
                                     toks[1][0] if toks else "end of line")
                value = self.rotation_order(n, *toks[0], "the root axis")
            elif key == "position":
                value = self.numbers(n, toks, 3, "the root position", kcol + len(key))
            elif key == "orientation":
                value = self.numbers(n, toks, 3, "the root orientation", kcol + len(key))
                value = value * self.to_radians
            else:
                raise self.error(n, kcol, "a root field (order, axis, position, orientation)", key)
            found[key] = (n, value)
        for key in ("order", "axis", "position", "orientation"):
            if key not in found:
                raise self.error(last, 0, f"the root '{key}'", "end of :root")
        return AsfRoot(order=found["order"][1], axis=found["axis"][1],
                       position=found["position"][1], orientation=found["orientation"][1])

    def bonedata(self, line, rest, body):
        if rest:
            raise self.error(line, rest[0][1], "'begin' on the next line", rest[0][0])
        bones, names = [], {}
        block = None
        for n, key, kcol, toks in self.fields(body):
            if block is None:
                if key != "begin" or toks:
                    raise self.error(n, kcol, "'begin'", key if key != "begin" else toks[0][0])
                block = (n, [])
            elif key == "end":
                if toks:
                    raise self.error(n, toks[0][1], "nothing after 'end'", toks[0][0])
                bone = self.bone(block[0], block[1], n)
                name_line, _, _, name_tokens = next(r for r in block[1] if r[1] == "name")
                name_col = name_tokens[0][1]
                if bone.name in names:
                    raise self.error(name_line, name_col, f"a new bone name ('{bone.name}' is "
                                     f"already named at line {names[bone.name]})", bone.name)
                names[bone.name] = name_line
                bones.append(bone)
                block = None
            else:
                block[1].append((n, key, kcol, toks))
        if block is not None:
            raise self.eof(f"'end' of the bone opened at line {block[0]}")
        return bones

    def bone(self, begin, rows, end) -> AsfBone:
        found = {}
        limit_rows = None
        for n, key, kcol, toks in rows:
            if limit_rows is not None and _is_value(key):
                limit_rows.append((n, [(key, kcol)] + toks))  # a limits continuation line
                continue
            if key in found:
                raise self.error(n, kcol, f"one '{key}' per bone (first at line {found[key][0]})",
                                 key)
            after = kcol + len(key)
            if key == "id":
                if len(toks) != 1 or not re.fullmatch(r"[+-]?\d+", toks[0][0]):
                    raise self.error(n, toks[0][1] if toks else after, "an integer bone id",
                                     toks[0][0] if toks else "end of line")
                value = int(toks[0][0])
            elif key == "name":
                if len(toks) != 1:
                    raise self.error(n, toks[1][1] if toks else after, "one bone name",
                                     toks[1][0] if toks else "end of line")
                value = toks[0][0]
                if value.lower() == ROOT:
                    raise self.error(n, toks[0][1], "a bone name other than 'root'", value)
            elif key == "direction":
                value = self.numbers(n, toks, 3, "the direction", after)
                norm = float(np.linalg.norm(value))
                if not norm > 0 or not math.isfinite(norm):
                    raise self.error(n, toks[0][1], "a non-zero direction", " ".join(t for t, _ in toks))
                value = value / norm
            elif key in ("length", "bodymass", "cofmass"):
                value = float(self.numbers(n, toks, 1, f"the {key}", after)[0])
                if value < 0:
                    raise self.error(n, toks[0][1], f"a non-negative {key}", toks[0][0])
            elif key == "axis":
                angles = self.numbers(n, toks[:3], 3, "the axis angles", after)
                if len(toks) < 4:
                    raise self.error(n, toks[-1][1] + len(toks[-1][0]),
                                     "a rotation order after the axis angles", "end of line")
                value = (angles * self.to_radians, self.rotation_order(n, *toks[3], "the axis"))
                if len(toks) > 4:
                    raise self.error(n, toks[4][1], "end of line after the axis", toks[4][0])
            elif key == "dof":
                dof = []
                for tok, col in toks:
                    if tok.lower() not in CHANNELS or tok.lower() in dof:
                        raise self.error(n, col, "a dof (rx ry rz tx ty tz l, each once)", tok)
                    dof.append(tok.lower())
                value = tuple(dof)
            elif key == "limits":
                limit_rows = [(n, toks)]
                value = limit_rows
            else:
                raise self.error(n, kcol, "a bone field (id, name, direction, length, axis, dof, "
                                 "limits, bodymass, cofmass)", key)
            if key != "limits":
                limit_rows = None
            found[key] = (n, value)
        for key in ("name", "direction", "length", "axis"):
            if key not in found:
                raise self.error(end, 0, f"the bone '{key}' (bone opened at line {begin})", "end")
        dof = found["dof"][1] if "dof" in found else ()
        if "limits" in found:
            limits = self.limits(found["limits"][1], dof)
        else:
            limits = [(-math.inf, math.inf)] * len(dof)
        axis, axis_order = found["axis"][1]
        return AsfBone(name=found["name"][1], id=found["id"][1] if "id" in found else None,
                       direction=found["direction"][1], length=found["length"][1], axis=axis,
                       axis_order=axis_order, dof=dof, limits=limits,
                       bodymass=found["bodymass"][1] if "bodymass" in found else None,
                       cofmass=found["cofmass"][1] if "cofmass" in found else None)

    def limits(self, rows, dof):
        """Two values per dof, in dof order; the pairs may run over several lines."""
        values = [(n, tok, col) for n, toks in rows for tok, col in toks]
        want = 2 * len(dof)
        expected = f"{len(dof)} limit pairs, one per dof ({' '.join(dof) or 'no dof'})"
        if len(values) > want:
            n, tok, col = values[want]
            raise self.error(n, col, expected, tok)
        if len(values) < want:
            raise self.error(rows[-1][0], 0, expected, f"{len(values)} values")
        limits = []
        for i, channel in enumerate(dof):
            (n0, t0, c0), (n1, t1, c1) = values[2 * i], values[2 * i + 1]
            lo = number(self.path, n0, t0, c0, "a limit (a number or inf)", allow_inf=True)
            hi = number(self.path, n1, t1, c1, "a limit (a number or inf)", allow_inf=True)
            if lo > hi:
                raise self.error(n0, c0, f"a lower limit not above the upper one for {channel}",
                                 f"{t0} {t1}")
            if channel in ROTATIONS:
                lo, hi = lo * self.to_radians, hi * self.to_radians
            limits.append((lo, hi))
        return limits

    def hierarchy(self, line, rest, body, bones=()):
        if rest:
            raise self.error(line, rest[0][1], "'begin' on the next line", rest[0][0])
        known = {bone.name for bone in bones}
        hierarchy: dict[str, list[str]] = {}
        parent_of: dict[str, tuple[str, int, int]] = {}
        state = "before"
        for n, key, kcol, toks in self.fields(body):
            raw_key = tokens_of(self.lines[n - 1])[0][0]
            if state == "before":
                if key != "begin" or toks:
                    raise self.error(n, kcol, "'begin'", raw_key if key != "begin" else toks[0][0])
                state = "inside"
            elif state == "after":
                raise self.error(n, kcol, "a ':keyword' after the hierarchy's 'end'", raw_key)
            elif key == "end":
                if toks:
                    raise self.error(n, toks[0][1], "nothing after 'end'", toks[0][0])
                state, end_line = "after", n
            else:
                parent = ROOT if key == ROOT else raw_key
                if parent != ROOT and parent not in known:
                    raise self.error(n, kcol, "a bone defined in :bonedata (or root)", raw_key)
                if not toks:
                    raise self.error(n, kcol + len(raw_key), f"children of '{parent}'",
                                     "end of line")
                for child, col in toks:
                    if child not in known:
                        raise self.error(n, col, "a bone defined in :bonedata", child)
                    if child in parent_of:
                        raise self.error(n, col, f"one parent per bone ('{child}' is already a "
                                         f"child of '{parent_of[child][0]}' at line "
                                         f"{parent_of[child][1]})", child)
                    parent_of[child] = (parent, n, col)
                    hierarchy.setdefault(parent, []).append(child)
        if state == "before":
            raise self.eof("'begin' of the hierarchy")
        if state == "inside":
            raise self.eof("'end' of the hierarchy")
        self.check_tree(parent_of, bones, end_line)
        return hierarchy

    def check_tree(self, parent_of, bones, last_line):
        for bone in bones:
            if bone.name not in parent_of:
                raise self.error(last_line, 0, f"a parent for bone '{bone.name}' in :hierarchy",
                                 "end")
        reaches_root: set[str] = {ROOT}
        for bone in bones:
            chain, name = [], bone.name
            while name not in reaches_root:
                if name in chain:
                    # The cycle: report the link declared last, the one that closed it.
                    cycle = chain[chain.index(name):]
                    n, col = max(parent_of[c][1:] for c in cycle)
                    where = next(c for c in cycle if parent_of[c][1:] == (n, col))
                    raise self.error(n, col, "a hierarchy without cycles (" + " -> ".join(
                        cycle + [name]) + ")", where)
                chain.append(name)
                name = parent_of[name][0]
            reaches_root.update(chain)


def _is_value(token: str) -> bool:
    return bool(_NUMBER.match(token) or _INFINITY.match(token))


def default_units() -> dict:
    return {"mass": 1.0, "length": 1.0, "angle": "deg"}


def parse_asf(text: str, path: str = "<string>") -> AsfSkeleton:
    return _Reader(text, str(path)).parse()


def read_asf(path) -> AsfSkeleton:
    return parse_asf(decode(Path(path).read_bytes()), str(path))


# --------------------------------------------------------------------------- writing

def format_number(value: float) -> str:
    """Shortest text that reads back to the same float ('inf'/'-inf' for the open limits)."""
    value = float(value)
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def writable_name(name: str) -> bool:
    """A name the readers will read back as itself: one token, no comment, not a keyword."""
    return bool(_TOKEN.fullmatch(name)) and not name.startswith(":") and "#" not in name


def format_asf(skeleton: AsfSkeleton) -> str:
    for bone in skeleton.bones:
        if not writable_name(bone.name) or bone.name.lower() == ROOT:
            raise InputError(f"bone name {bone.name!r} cannot be written to an ASF file "
                             "(no spaces, commas, parentheses or '#', and not 'root')")
    angle = skeleton.units.get("angle", "deg")
    if angle not in ("deg", "rad"):
        raise InputError(f"ASF angle unit must be 'deg' or 'rad', not {angle!r}")
    to_file = 180.0 / math.pi if angle == "deg" else 1.0

    def nums(values, scale=1.0):
        return " ".join(format_number(v * scale) for v in values)

    out = [f":version {skeleton.version}"] if skeleton.version else []
    out += [f":name {skeleton.name}"] if skeleton.name else []
    out.append(":units")
    for key, value in skeleton.units.items():
        out.append(f"  {key} {format_number(value) if isinstance(value, (int, float)) else value}")
    if skeleton.documentation:
        out.append(":documentation")
    for line in skeleton.documentation.split("\n") if skeleton.documentation else []:
        if line.strip().startswith(":"):
            raise InputError(f"ASF documentation lines cannot start with ':' ({line.strip()!r})")
        out.append(f"  {line}" if line.strip() else "")
    for skin in skeleton.skins:
        out.append(f":skin {skin}")
    root = skeleton.root
    out += [":root", "  order " + " ".join(c.upper() for c in root.order),
            f"  axis {root.axis}", f"  position {nums(root.position)}",
            f"  orientation {nums(root.orientation, to_file)}", ":bonedata"]
    for bone in skeleton.bones:
        out.append("  begin")
        if bone.id is not None:
            out.append(f"    id {bone.id}")
        out += [f"    name {bone.name}", f"    direction {nums(bone.direction)}",
                f"    length {format_number(bone.length)}",
                f"    axis {nums(bone.axis, to_file)} {bone.axis_order}"]
        for key in ("bodymass", "cofmass"):
            if getattr(bone, key) is not None:
                out.append(f"    {key} {format_number(getattr(bone, key))}")
        if bone.dof:
            out.append("    dof " + " ".join(bone.dof))
            for i, (channel, (lo, hi)) in enumerate(zip(bone.dof, bone.limits)):
                scale = to_file if channel in ROTATIONS else 1.0
                out.append(("    limits " if i == 0 else "           ") +
                           f"({format_number(lo * scale)} {format_number(hi * scale)})")
        out.append("  end")
    out += [":hierarchy", "  begin"]
    out += [f"    {parent} {' '.join(children)}" for parent, children in skeleton.hierarchy.items()]
    out += ["  end", ""]
    return "\n".join(out)


def write_asf(skeleton: AsfSkeleton, path) -> None:
    Path(path).write_text(format_asf(skeleton), encoding="utf-8")
