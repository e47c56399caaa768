"""Acclaim motion files (AMC): reader and writer.

Values stay exactly as written (angles in the file's unit, lengths in the skeleton's file
units); turning a frame into a pose is the kinematics' job. Every frame must list the same
bones, in any order. Malformed input raises core.errors.ParseError naming the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .asf import ROOT, AsfSkeleton, decode, split_lines, writable_name
from .errors import InputError, ParseError

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_FRAME = re.compile(r"\s*(\d+)\s*\Z")


@dataclass
class AmcMotion:
    frame_numbers: np.ndarray
    channels: dict[str, np.ndarray]
    angle_unit: str = "deg"
    fully_specified: bool = True
    comments: list[str] = field(default_factory=list)


def _value_counts(skeleton: AsfSkeleton) -> dict[str, int]:
    counts = {ROOT: len(skeleton.root.order)}
    counts.update((bone.name, len(bone.dof)) for bone in skeleton.bones)
    return counts


class _Reader:
    def __init__(self, text, path, skeleton):
        self.path = path
        self.lines = split_lines(text)
        self.counts = _value_counts(skeleton) if skeleton is not None else None

    def error(self, line, col, expected, found=None):
        return ParseError(self.path, line, col, expected, found)

    def parse(self) -> AmcMotion:
        comments, fully_specified, angle_unit = [], False, None
        frames: list[int] = []
        rows: dict[str, list[list[float]]] = {}
        layout: dict[str, int] | None = None   # bone -> value count, fixed by the first frame
        current: dict[str, tuple[int, int]] = {}  # bone -> (line, value count), this frame
        frame_line = 0
        for index, raw in enumerate(self.lines):
            n = index + 1
            stripped = raw.strip()
            if not stripped:
                continue
            if stripped.startswith("#"):
                if not frames:
                    comments.append(raw.rstrip())
                continue
            if stripped.startswith(":"):
                keyword = stripped.split()[0].upper()
                col = raw.index(stripped[0]) + 1
                if frames:
                    raise self.error(n, col, "a bone line or a frame number (keywords come "
                                     "before the first frame)", stripped.split()[0])
                if len(stripped.split()) > 1:
                    raise self.error(n, col + len(keyword) + 1, "nothing after " + keyword,
                                     stripped.split()[1])
                if keyword == ":FULLY-SPECIFIED":
                    fully_specified = True
                elif keyword in (":DEGREES", ":RADIANS"):
                    unit = "deg" if keyword == ":DEGREES" else "rad"
                    if angle_unit not in (None, unit):
                        raise self.error(n, col, "one angle unit", keyword)
                    angle_unit = unit
                else:
                    raise self.error(n, col, "an AMC keyword (:FULLY-SPECIFIED, :DEGREES, "
                                     ":RADIANS)", stripped.split()[0])
                continue
            frame = _FRAME.match(raw)
            if frame:
                if frames:
                    layout = self.close_frame(layout, current, frame_line, n)
                frames.append(int(frame.group(1)))
                frame_line, current = n, {}
                continue
            parts = raw.split()
            name = parts[0]
            col = raw.index(name) + 1
            if not frames:
                raise self.error(n, col, "a frame number before the first bone line", name)
            if name in current:
                raise self.error(n, col, f"each bone once per frame ('{name}' is already at "
                                 f"line {current[name][0]})", name)
            if self.counts is not None:
                if name not in self.counts:
                    raise self.error(n, col, "a bone of the skeleton (or root)", name)
                if len(parts) - 1 != self.counts[name]:
                    raise self.error(n, col, f"{self.counts[name]} values for '{name}'",
                                     f"{len(parts) - 1} values")
            if layout is not None:
                if name not in layout:
                    raise self.error(n, col, "a bone listed in the first frame", name)
                if len(parts) - 1 != layout[name]:
                    raise self.error(n, col, f"{layout[name]} values for '{name}' (as in the "
                                     "first frame)", f"{len(parts) - 1} values")
            for i, token in enumerate(parts[1:], 1):
                if not _NUMBER.match(token):
                    col = list(re.finditer(r"\S+", raw))[i].start() + 1
                    raise self.error(n, col, f"a number for '{name}'", token)
            values = [float(token) for token in parts[1:]]
            current[name] = (n, len(values))
            rows.setdefault(name, []).append(values)
        if frames:
            layout = self.close_frame(layout, current, frame_line, len(self.lines))
        channels = {name: np.array(rows[name], dtype=np.float64).reshape(len(frames), -1)
                    for name in (layout or {})}
        return AmcMotion(frame_numbers=np.array(frames, dtype=np.int64), channels=channels,
                         angle_unit=angle_unit or "deg", fully_specified=fully_specified,
                         comments=comments)

    def close_frame(self, layout, current, frame_line, end_line):
        """The frame just read must list the bones the first frame did (with a skeleton: every
        bone with dof); the first frame fixes the layout (bone -> value count)."""
        if layout is None:
            layout = {name: count for name, (_, count) in current.items()}
            required = [b for b, c in self.counts.items() if c] if self.counts else []
        else:
            required = list(layout)
        for bone in required:
            if bone not in current:
                raise self.error(end_line, 0, f"bone '{bone}' in the frame begun at line "
                                 f"{frame_line}", "the end of the frame")
        return layout


def parse_amc(text: str, path: str = "<string>", skeleton: AsfSkeleton | None = None) -> AmcMotion:
    return _Reader(text, str(path), skeleton).parse()


def read_amc(path, skeleton: AsfSkeleton | None = None) -> AmcMotion:
    return parse_amc(decode(Path(path).read_bytes()), str(path), skeleton)


def format_amc(motion: AmcMotion, precision: int = 6) -> str:
    """Values with `precision` significant digits (CMU files use 6, so they come back unchanged)."""
    frames = len(motion.frame_numbers)
    for name, values in motion.channels.items():
        if not writable_name(name) or name.isdigit():
            raise InputError(f"bone name {name!r} cannot be written to an AMC file")
        if values.ndim != 2 or values.shape[0] != frames:
            raise InputError(f"AMC channel {name!r} has shape {values.shape}, expected "
                             f"({frames}, n)")
    out = [c if c.startswith("#") else "# " + c for c in motion.comments]
    if motion.fully_specified:
        out.append(":FULLY-SPECIFIED")
    out.append(":DEGREES" if motion.angle_unit == "deg" else ":RADIANS")
    fmt = f"{{:.{precision}g}}".format
    text_of = {name: [" ".join([name] + [fmt(v) for v in row]) for row in values.tolist()]
               for name, values in motion.channels.items()}
    for i, number in enumerate(motion.frame_numbers.tolist()):
        out.append(str(number))
        out.extend(rows[i] for rows in text_of.values())
    out.append("")
    return "\n".join(out)


def write_amc(motion: AmcMotion, path, precision: int = 6) -> None:
    Path(path).write_text(format_amc(motion, precision), encoding="utf-8")
