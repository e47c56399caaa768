"""2D point tracks from other trackers, in a CSV or JSON file (format in docs/camera.md).

Positions are pixels with the origin at the top-left corner of the image, x right, y down
(the top-left pixel's centre is (0.5, 0.5)); frames are the Movie Clip's frame numbers.
Parsers raise ParseError naming the file and line of the first problem.
"""

import bisect
import csv
import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ParseError

CSV_HEADER = ("track", "frame", "x", "y")
JSON_FORMAT = "contour_mocap.tracks"


@dataclass(frozen=True)
class Track:
    """One named point track: frames (M,) int, pixels (M, 2) float, sorted by frame."""

    name: str
    frames: np.ndarray
    pixels: np.ndarray


def read_tracks(path):
    """Tracks from a .csv or .json file, in the order their names first appear."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ParseError(path, 0, 0, "a readable UTF-8 text file", str(error)) from None
    if path.suffix.lower() == ".json":
        return parse_tracks_json(text, path)
    return parse_tracks_csv(text, path)


def parse_tracks_csv(text, path="<csv>"):
    rows = []
    header_seen = False
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = next(csv.reader(io.StringIO(line)))
        fields = [f.strip() for f in fields]
        if not header_seen:
            if tuple(f.lower() for f in fields) != CSV_HEADER:
                raise ParseError(path, line_no, 1, "the header 'track,frame,x,y'", line)
            header_seen = True
            continue
        if len(fields) != 4:
            raise ParseError(path, line_no, 1, "4 fields: track,frame,x,y", line)
        name, frame, x, y = fields
        if not name:
            raise ParseError(path, line_no, 1, "a track name", "")
        rows.append((name, _int(frame, path, line_no, 2), _float(x, path, line_no, 3),
                     _float(y, path, line_no, 4), line_no))
    if not header_seen:
        raise ParseError(path, 1, 1, "the header 'track,frame,x,y'", "an empty file")
    return _collect(rows, path)


def parse_tracks_json(text, path="<json>"):
    root = _parse_located(text, path)
    if not isinstance(root.value, dict):
        raise ParseError(path, root.line, root.column, "a JSON object", type(root.value).__name__)
    fmt = root.value.get("format")
    if fmt is None or fmt.value != JSON_FORMAT:
        where = fmt or root
        raise ParseError(path, where.line, where.column, f'"format": "{JSON_FORMAT}"',
                         None if fmt is None else fmt.value)
    tracks = root.value.get("tracks")
    if tracks is None or not isinstance(tracks.value, list):
        where = tracks or root
        raise ParseError(path, where.line, where.column, '"tracks": a list of tracks')
    rows = []
    for entry in tracks.value:
        if not isinstance(entry.value, dict):
            raise ParseError(path, entry.line, entry.column, "a track object", entry.plain())
        name = entry.value.get("name")
        if name is None or not isinstance(name.value, str) or not name.value.strip():
            where = name or entry
            raise ParseError(path, where.line, where.column, '"name": a non-empty string')
        markers = entry.value.get("markers")
        if markers is None or not isinstance(markers.value, list):
            where = markers or entry
            raise ParseError(path, where.line, where.column, '"markers": a list of [frame, x, y]')
        for marker in markers.value:
            items = marker.value if isinstance(marker.value, list) else None
            if items is None or len(items) != 3:
                raise ParseError(path, marker.line, marker.column, "[frame, x, y]", marker.plain())
            frame, x, y = items
            if not _is_int(frame.value):
                raise ParseError(path, frame.line, frame.column, "an integer frame", frame.value)
            for coord in (x, y):
                if not _is_number(coord.value):
                    raise ParseError(path, coord.line, coord.column, "a finite number", coord.value)
            rows.append((name.value.strip(), int(frame.value), float(x.value), float(y.value), marker.line))
    return _collect(rows, path)


def write_tracks_csv(path, tracks):
    """Write tracks in the CSV format `read_tracks` reads (full float precision)."""
    lines = [",".join(CSV_HEADER)]
    for track in tracks:
        name = _csv_field(track.name)
        for frame, (x, y) in zip(track.frames, track.pixels):
            lines.append(f"{name},{int(frame)},{float(x)!r},{float(y)!r}")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_tracks_json(path, tracks):
    """Write tracks in the JSON format `read_tracks` reads (one marker per line)."""
    out = ['{', f'  "format": "{JSON_FORMAT}",', '  "tracks": [']
    for i, track in enumerate(tracks):
        markers = ",\n".join(f"      [{int(f)}, {float(x)!r}, {float(y)!r}]"
                             for f, (x, y) in zip(track.frames, track.pixels))
        end = "," if i + 1 < len(tracks) else ""
        out.append(f'    {{"name": {json.dumps(track.name)}, "markers": [\n{markers}\n    ]}}{end}')
    out += ["  ]", "}"]
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")


def _collect(rows, path):
    """Group rows (name, frame, x, y, line) into Tracks; a frame given twice is an error."""
    by_name = {}
    for name, frame, x, y, line_no in rows:
        markers = by_name.setdefault(name, {})
        if frame in markers:
            raise ParseError(path, line_no, 0, f"one marker per frame for track {name!r}",
                             f"frame {frame} again")
        markers[frame] = (x, y)
    tracks = []
    for name, markers in by_name.items():
        frames = np.array(sorted(markers), dtype=int)
        pixels = np.array([markers[f] for f in frames], dtype=float).reshape(-1, 2)
        tracks.append(Track(name, frames, pixels))
    return tracks


def _int(text, path, line_no, column):
    try:
        return int(text)
    except ValueError:
        raise ParseError(path, line_no, column, "an integer frame", text) from None


def _float(text, path, line_no, column):
    try:
        value = float(text)
    except ValueError:
        raise ParseError(path, line_no, column, "a number (pixels)", text) from None
    if not math.isfinite(value):
        raise ParseError(path, line_no, column, "a finite number (pixels)", text)
    return value


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _csv_field(name):
    if any(c in name for c in ',"\n') or name != name.strip():
        return '"' + name.replace('"', '""') + '"'
    return name


class _Located:
    """A JSON value with the line and column where it starts, so schema errors can point at it."""

    def __init__(self, value, line, column):
        self.value, self.line, self.column = value, line, column

    def plain(self):
        if isinstance(self.value, dict):
            return {k: v.plain() for k, v in self.value.items()}
        if isinstance(self.value, list):
            return [v.plain() for v in self.value]
        return self.value


def _parse_located(text, path):
    """Parse a whole JSON document into _Located values."""
    walker = _Walker(text, path)
    value = walker.value(walker.skip(0))
    end = walker.skip(walker.pos)
    if end != len(text):
        walker.fail(end, "the end of the file")
    return value


_DECODER = json.JSONDecoder()


class _Walker:
    """Walks containers by hand (to know where each value starts); scalars go through json's
    own raw_decode."""

    def __init__(self, text, path):
        self.text, self.path, self.pos = text, path, 0
        self.line_starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def where(self, index):
        line = bisect.bisect_right(self.line_starts, index)
        return line, index - self.line_starts[line - 1] + 1

    def fail(self, index, expected):
        line, column = self.where(index)
        found = self.text[index:index + 20] or "the end of the file"
        raise ParseError(self.path, line, column, expected, found)

    def skip(self, index):
        while index < len(self.text) and self.text[index] in " \t\r\n":
            index += 1
        return index

    def expect(self, index, char):
        index = self.skip(index)
        if self.text[index:index + 1] != char:
            self.fail(index, repr(char))
        return index + 1

    def value(self, index):
        line, column = self.where(index)
        char = self.text[index:index + 1]
        if char == "{":
            members, index = {}, self.skip(index + 1)
            if self.text[index:index + 1] == "}":
                self.pos = index + 1
                return _Located(members, line, column)
            while True:
                index = self.skip(index)
                if self.text[index:index + 1] != '"':
                    self.fail(index, "a quoted member name")
                key = self.scalar(index).value
                index = self.skip(self.expect(self.pos, ":"))
                members[key] = self.value(index)
                index = self.skip(self.pos)
                if self.text[index:index + 1] == ",":
                    index += 1
                    continue
                self.pos = self.expect(index, "}")
                return _Located(members, line, column)
        if char == "[":
            items, index = [], self.skip(index + 1)
            if self.text[index:index + 1] == "]":
                self.pos = index + 1
                return _Located(items, line, column)
            while True:
                items.append(self.value(self.skip(index)))
                index = self.skip(self.pos)
                if self.text[index:index + 1] == ",":
                    index += 1
                    continue
                self.pos = self.expect(index, "]")
                return _Located(items, line, column)
        return self.scalar(index)

    def scalar(self, index):
        line, column = self.where(index)
        try:
            value, self.pos = _DECODER.raw_decode(self.text, index)
        except json.JSONDecodeError:
            self.fail(index, "a JSON value")
        return _Located(value, line, column)
