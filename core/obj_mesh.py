"""Wavefront OBJ meshes: vertices and triangles, read and written.

The reference model only needs positions and faces, so that is all this keeps: texture
coordinates, normals, groups and materials are read past. Faces with more than three corners
(Blender's exporter writes quads) are split into a triangle fan. Malformed input raises
core.errors.ParseError naming the line and column; nothing else escapes the reader.
The writer prints a fixed number of decimals so the same mesh always gives the same bytes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError, ParseError

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_INDEX = re.compile(r"[+-]?\d+\Z")
_TOKEN = re.compile(r"\S+")
# v x y z [w] or v x y z r g b [a]: the first three numbers are the position.
_VERTEX_WIDTHS = (3, 4, 6, 7)


@dataclass
class ObjMesh:
    vertices: np.ndarray    # (V, 3) float64
    triangles: np.ndarray   # (T, 3) int64, 0-based, counter-clockwise seen from outside

    def __post_init__(self):
        self.vertices = np.asarray(self.vertices, np.float64).reshape(-1, 3)
        self.triangles = np.asarray(self.triangles, np.int64).reshape(-1, 3)
        if len(self.triangles) and (self.triangles.min() < 0 or
                                    self.triangles.max() >= len(self.vertices)):
            raise InputError("mesh triangles refer to vertices the mesh does not have")


def parse_obj(text: str, path: str = "<string>") -> ObjMesh:
    vertices, triangles = [], []
    for number, line in enumerate(re.split(r"\r\n|\r|\n", text), start=1):
        tokens = [(m.group(), m.start() + 1) for m in _TOKEN.finditer(line.split("#", 1)[0])]
        if not tokens:
            continue
        keyword, column = tokens[0]
        values = tokens[1:]
        if keyword == "v":
            vertices.append(_vertex(path, number, column, values))
        elif keyword == "f":
            corners = [_corner(path, number, token, col, len(vertices)) for token, col in values]
            if len(corners) < 3:
                raise ParseError(path, number, column + 1, "a face with at least 3 vertices",
                                 f"{len(corners)} vertices")
            triangles.extend([corners[0], corners[i], corners[i + 1]]
                             for i in range(1, len(corners) - 1))
        # every other statement (vt, vn, o, g, s, usemtl, mtllib, l, ...) has no bearing here
    return ObjMesh(np.array(vertices, np.float64).reshape(-1, 3),
                   np.array(triangles, np.int64).reshape(-1, 3))


def _vertex(path, line, column, values):
    if len(values) not in _VERTEX_WIDTHS:
        found = f"{len(values)} numbers"
        where = values[-1][1] if values else column + 1
        raise ParseError(path, line, where, "3 coordinates (optionally w, or an r g b colour)",
                         found)
    numbers = []
    for token, col in values:
        if not _NUMBER.match(token):
            raise ParseError(path, line, col, "a number", token)
        numbers.append(float(token))
    return numbers[:3]


def _corner(path, line, token, column, vertex_count):
    """0-based vertex index of one face corner: `i`, `i/t`, `i//n` or `i/t/n`; negative counts back."""
    parts = token.split("/")
    if len(parts) > 3 or not _INDEX.match(parts[0]) or any(
            part and not _INDEX.match(part) for part in parts[1:]):
        raise ParseError(path, line, column, "a face corner (v, v/vt, v//vn or v/vt/vn)", token)
    index = int(parts[0])
    resolved = index - 1 if index > 0 else vertex_count + index
    if index == 0 or not 0 <= resolved < vertex_count:
        raise ParseError(path, line, column,
                         f"a vertex index defined above (1..{vertex_count} or -1..-{vertex_count})",
                         token)
    return resolved


def read_obj(path) -> ObjMesh:
    data = Path(path).read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return parse_obj(text, str(path))


def format_obj(mesh: ObjMesh, header: str = "", decimals: int = 6) -> str:
    """OBJ text: `header` as comment lines, then `v` lines, then 1-based triangle `f` lines."""
    out = [f"# {line}".rstrip() for line in header.splitlines()]
    # rounding first and adding 0.0 turns -0.0 into 0.0, so tiny negatives print as 0
    coordinates = np.round(mesh.vertices, decimals) + 0.0
    number = f"{{:.{decimals}f}}"
    out += ["v " + " ".join(number.format(c) for c in vertex) for vertex in coordinates.tolist()]
    out += [f"f {a} {b} {c}" for a, b, c in (mesh.triangles + 1).tolist()]
    return "\n".join(out) + "\n"


def write_obj(mesh: ObjMesh, path, header: str = "", decimals: int = 6) -> None:
    Path(path).write_text(format_obj(mesh, header, decimals), encoding="utf-8", newline="\n")
