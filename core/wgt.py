"""WGT skin-weight files: our own text format (defined in docs/formats.md), reader and writer.

The paper names a weight file but no public definition exists, so the format is ours: a
versioned header, the joint list, then one line per vertex of `joint weight` pairs. In memory
the weights are the padded sparse matrix the skinning uses: `indices (V, K)` into `joints` and
`weights (V, K)`, unused slots holding weight 0. Malformed input raises ParseError naming the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from .asf import decode, split_lines
from .errors import InputError, ParseError

MAGIC = "WGT"
VERSION = 1
SUM_TOLERANCE = 1e-4      # |sum of a vertex's weights - 1| allowed without renormalizing
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_TOKEN = re.compile(r'"((?:[^"\\]|\\.)*)"(?=\s|\Z)|([^\s"]+)(?=\s|\Z)')
_BARE = re.compile(r'[^\s"#\\][^\s"\\]*\Z')


@dataclass
class SkinWeightsFile:
    joints: list[str]
    indices: np.ndarray       # (V, K) int, into joints
    weights: np.ndarray       # (V, K) float64, padded with 0
    comments: list[str] = field(default_factory=list)   # header comment lines, '#' included


def tokens(path, line_no, line):
    """(text, column) of each token; names with spaces, quotes or a leading '#' are quoted."""
    out, pos = [], 0
    while pos < len(line):
        if line[pos].isspace():
            pos += 1
            continue
        match = _TOKEN.match(line, pos)
        if match is None:
            raise ParseError(path, line_no, pos + 1, "a name or number (a quoted name ends "
                             "with '\"' followed by a space)", line[pos:pos + 20])
        text = match.group(2)
        if text is None:
            text = re.sub(r"\\(.)", r"\1", match.group(1))
        out.append((text, pos + 1))
        pos = match.end()
    return out


def quote(name: str) -> str:
    if _BARE.match(name):
        return name
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


class _Reader:
    def __init__(self, text, path, known, vertex_count, renormalize):
        self.path = path
        self.lines = split_lines(text)
        self.known = None if known is None else set(known)
        self.vertex_count = vertex_count
        self.renormalize = renormalize
        self.comments = []

    def error(self, line, col, expected, found=None):
        return ParseError(self.path, line, col, expected, found)

    def content(self):
        """(line number, tokens) of each line that is not blank or a comment; comments before
        the joint list are kept for the round trip."""
        started = False
        for index, raw in enumerate(self.lines[1:], 2):
            stripped = raw.strip()
            if not stripped:
                continue
            if stripped.startswith("#"):
                if not started:
                    self.comments.append(stripped)
                continue
            started = True
            yield index, tokens(self.path, index, raw)

    def header(self):
        first = self.lines[0].strip() if self.lines else ""
        parts = first.split()
        if not parts or parts[0] != MAGIC:
            raise self.error(1, 1, f"the header '{MAGIC} {VERSION}'", first[:40] or "end of file")
        if len(parts) != 2 or not parts[1].isdigit():
            raise self.error(1, len(MAGIC) + 2, "a format version number", " ".join(parts[1:])
                             or "end of line")
        if int(parts[1]) != VERSION:
            raise self.error(1, len(MAGIC) + 2, f"version {VERSION} (the version this reader "
                             "knows)", parts[1])

    def count(self, n, toks, keyword):
        if not toks or toks[0][0] != keyword:
            raise self.error(n, toks[0][1] if toks else 1, f"'{keyword} <count>'",
                             toks[0][0] if toks else "end of line")
        if len(toks) != 2 or not toks[1][0].isdigit():
            raise self.error(n, toks[1][1] if len(toks) > 1 else 0,
                             f"a count after '{keyword}'", toks[1][0] if len(toks) > 1
                             else "end of line")
        return int(toks[1][0])

    def parse(self) -> SkinWeightsFile:
        self.header()
        rows = self.content()
        eof = len(self.lines)
        # Joint list.
        n, toks = next(rows, (eof, []))
        joint_count = self.count(n, toks, "joints")
        joints, index_of = [], {}
        for _ in range(joint_count):
            n, toks = next(rows, (None, None))
            if n is None:
                raise self.error(eof, 0, f"{joint_count} joint names", f"{len(joints)} names")
            if len(toks) != 1:
                raise self.error(n, toks[1][1] if toks else 1, "one joint name per line",
                                 toks[1][0] if len(toks) > 1 else "end of line")
            name, col = toks[0]
            if name in index_of:
                raise self.error(n, col, f"a new joint name ('{name}' is listed at line "
                                 f"{index_of[name][1]})", name)
            if self.known is not None and name not in self.known:
                raise self.error(n, col, "a joint of the skeleton", name)
            index_of[name] = (len(joints), n)
            joints.append(name)
        # Vertices.
        n, toks = next(rows, (eof, []))
        vertex_count = self.count(n, toks, "vertices")
        if self.vertex_count is not None and vertex_count != self.vertex_count:
            raise self.error(n, toks[1][1], f"{self.vertex_count} vertices (the mesh's count)",
                             vertex_count)
        per_vertex = []
        for n, toks in rows:
            if len(per_vertex) == vertex_count:
                raise self.error(n, toks[0][1], f"the end of the file after {vertex_count} "
                                 "vertex lines", toks[0][0])
            per_vertex.append(self.vertex(n, toks, index_of))
        if len(per_vertex) < vertex_count:
            raise self.error(eof, 0, f"{vertex_count} vertex lines", f"{len(per_vertex)} lines")
        width = max((len(p) for p in per_vertex), default=0)
        indices = np.zeros((vertex_count, width), dtype=np.int64)
        weights = np.zeros((vertex_count, width), dtype=np.float64)
        for v, pairs in enumerate(per_vertex):
            indices[v, :len(pairs)] = [j for j, _ in pairs]
            weights[v, :len(pairs)] = [w for _, w in pairs]
        return SkinWeightsFile(joints=joints, indices=indices, weights=weights,
                               comments=self.comments)

    def vertex(self, n, toks, index_of):
        if len(toks) % 2:
            last, col = toks[-1]
            raise self.error(n, col + len(last), f"a weight after joint '{last}'", "end of line")
        pairs, seen = [], set()
        for (name, ncol), (value, vcol) in zip(toks[::2], toks[1::2]):
            if name not in index_of:
                raise self.error(n, ncol, "a joint from the 'joints' list", name)
            if name in seen:
                raise self.error(n, ncol, "each joint once per vertex", name)
            seen.add(name)
            if not _NUMBER.match(value):
                raise self.error(n, vcol, f"a weight (a number) for '{name}'", value)
            weight = float(value)
            if weight < 0:
                raise self.error(n, vcol, "a non-negative weight", value)
            pairs.append((index_of[name][0], weight))
        total = sum(w for _, w in pairs)
        if self.renormalize and total > 0:
            pairs = [(j, w / total) for j, w in pairs]
        elif abs(total - 1.0) > SUM_TOLERANCE:
            raise self.error(n, toks[0][1], f"weights summing to 1 (within {SUM_TOLERANCE:g}"
                             + ("; renormalize=True can fix this" if total > 0 else "") + ")",
                             f"sum {total:.6g}")
        return pairs


def parse_wgt(text: str, path: str = "<string>", *, joints: Iterable[str] | None = None,
              vertex_count: int | None = None, renormalize: bool = False) -> SkinWeightsFile:
    """`joints`: the names the file may use (e.g. the armature's bones); `vertex_count`: the
    mesh's; `renormalize`: scale each vertex's weights to sum to 1 instead of rejecting them."""
    return _Reader(text, str(path), joints, vertex_count, renormalize).parse()


def read_wgt(path, *, joints=None, vertex_count=None, renormalize=False) -> SkinWeightsFile:
    return parse_wgt(decode(Path(path).read_bytes()), str(path), joints=joints,
                     vertex_count=vertex_count, renormalize=renormalize)


def check(weights: SkinWeightsFile) -> None:
    """Refuse to write what the reader would refuse to read."""
    indices, values = np.asarray(weights.indices), np.asarray(weights.weights)
    if indices.ndim != 2 or indices.shape != values.shape:
        raise InputError(f"skin weights: indices {indices.shape} and weights {values.shape} "
                         "must be the same (V, K) shape")
    if len(set(weights.joints)) != len(weights.joints):
        raise InputError("skin weights: joint names must be unique")
    used = values > 0
    if indices.size and (indices[used].min(initial=0) < 0 or
                         indices[used].max(initial=0) >= len(weights.joints)):
        raise InputError("skin weights: a joint index is outside the joint list")
    if (values < 0).any() or not np.isfinite(values).all():
        raise InputError("skin weights: weights must be finite and non-negative")
    bad = np.flatnonzero(np.abs(values.sum(axis=1) - 1.0) > SUM_TOLERANCE)
    if bad.size:
        raise InputError(f"skin weights: vertex {bad[0]} has weights summing to "
                         f"{values[bad[0]].sum():.6g}, not 1")
    for v, (row, mask) in enumerate(zip(indices, used)):
        if len(set(row[mask].tolist())) != int(mask.sum()):
            raise InputError(f"skin weights: vertex {v} lists a joint twice")


def format_wgt(weights: SkinWeightsFile, precision: int = 6) -> str:
    """Weights with `precision` significant digits; the padding (weight 0) is not written."""
    check(weights)
    out = [f"{MAGIC} {VERSION}"]
    out += [c if c.startswith("#") else "# " + c for c in weights.comments]
    out.append(f"joints {len(weights.joints)}")
    out += [quote(name) for name in weights.joints]
    out.append(f"vertices {len(weights.indices)}")
    names = [quote(name) for name in weights.joints]
    for row, values in zip(np.asarray(weights.indices).tolist(), np.asarray(weights.weights).tolist()):
        out.append(" ".join(f"{names[j]} {w:.{precision}g}" for j, w in zip(row, values) if w > 0))
    out.append("")
    return "\n".join(out)


def write_wgt(weights: SkinWeightsFile, path, precision: int = 6) -> None:
    Path(path).write_text(format_wgt(weights, precision), encoding="utf-8")
