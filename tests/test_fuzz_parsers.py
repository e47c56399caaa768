"""Property-based fuzzing of every file parser: mutated real files and random text.

The only exception allowed out of a parser is core.errors.ParseError, carrying a line number, and
no input may hang it. CI runs a fixed seed; `make bench` runs longer (FUZZ_EXAMPLES raises the
count).
"""

import os
import signal
from contextlib import contextmanager

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from conftest import data_path
from test_wgt import documented_example, glb_skin_weights
from contour_mocap.core import amc, asf, obj_mesh, tracks, wgt
from contour_mocap.core.errors import ParseError

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "1000"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@contextmanager
def time_limit(seconds):
    """Fail, rather than hang, when a parser loops on some input."""
    def expire(signum, frame):
        raise AssertionError(f"parser did not finish within {seconds} s")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _lines(*parts, limit=None):
    lines = data_path(*parts).read_text().splitlines(keepends=True)
    return lines[:limit] if limit else lines


CMU_ASF = _lines("acclaim_asf_amc", "cmu_subject01", "01.asf")
ENDORPHIN_ASF = _lines("acclaim_asf_amc", "endorphin_naturalmotion", "skeleton.asf")
CMU_AMC = _lines("acclaim_asf_amc", "cmu_subject01", "01_01.amc", limit=200)
ENDORPHIN_AMC = _lines("acclaim_asf_amc", "endorphin_naturalmotion", "walking.amc", limit=120)
TOKENS = ["", " ", "\n", ":", "(", ")", "begin", "end", "inf", "-inf", "nan", "1e999", "-0", "0.5.5",
          "root", "dof", "limits", "axis", "XYZ", "ZZZ", "rx", "l", "#", ":bonedata", ":hierarchy",
          ":root", ":units", "deg", "rad", ":DEGREES", ":FULLY-SPECIFIED", "\t", "\x00", "é", ","]


@st.composite
def mutated(draw, lines):
    """A real file with lines dropped, duplicated, swapped, truncated or salted with tokens."""
    text = list(lines)
    for _ in range(draw(st.integers(1, 6))):
        if not text:
            break
        where = draw(st.integers(0, len(text) - 1))
        action = draw(st.sampled_from(["drop", "dup", "swap", "cut", "salt", "stop"]))
        if action == "drop":
            del text[where]
        elif action == "dup":
            text.insert(where, text[where])
        elif action == "swap":
            other = draw(st.integers(0, len(text) - 1))
            text[where], text[other] = text[other], text[where]
        elif action == "cut":
            line = text[where]
            text[where] = line[: draw(st.integers(0, len(line)))]
        elif action == "salt":
            words = text[where].split(" ")
            words.insert(draw(st.integers(0, len(words))), draw(st.sampled_from(TOKENS)))
            text[where] = " ".join(words)
        else:
            text = text[:where]
    return "".join(text)


def _check(parse, text):
    with time_limit(10):
        try:
            parse(text)
        except ParseError as error:
            assert error.line is not None and error.line >= 1
            assert str(error).startswith("<fuzz>:")


ASF_SKELETON = asf.parse_asf("".join(CMU_ASF), "01.asf")


@FUZZ
@seed(1)
@given(st.one_of(mutated(CMU_ASF), mutated(ENDORPHIN_ASF), st.text(max_size=400)))
def test_asf_parser_raises_only_parse_errors(text):
    _check(lambda t: asf.parse_asf(t, "<fuzz>"), text)


@FUZZ
@seed(2)
@given(st.one_of(mutated(CMU_AMC), st.text(max_size=400)))
def test_amc_parser_with_skeleton_raises_only_parse_errors(text):
    _check(lambda t: amc.parse_amc(t, "<fuzz>", ASF_SKELETON), text)


@FUZZ
@seed(3)
@given(st.one_of(mutated(ENDORPHIN_AMC), st.text(max_size=400)))
def test_amc_parser_raises_only_parse_errors(text):
    _check(lambda t: amc.parse_amc(t, "<fuzz>"), text)


TRACKS_CSV = ["track,frame,x,y\n"] + [f"t{i % 7},{i // 7 + 1},{10.5 + i},{20.25 + 2 * i}\n" for i in range(60)]


@FUZZ
@seed(4)
@given(st.one_of(mutated(TRACKS_CSV), st.text(max_size=300)))
def test_track_csv_parser_raises_only_parse_errors(text):
    _check(lambda t: tracks.parse_tracks_csv(t, "<fuzz>"), text)


@FUZZ
@seed(5)
@given(st.text(max_size=300))
def test_track_json_parser_raises_only_parse_errors(text):
    _check(lambda t: tracks.parse_tracks_json(t, "<fuzz>"), text)


OBJ = ["# cube\n"] + [f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1)] + [
    "f 1 2 4 3\n", "f 5 7 8 6\n", "f 1 5 6 2\n", "f 3 4 8 7\n", "f 1 3 7 5\n", "f 2 6 8 4\n"]


@FUZZ
@seed(6)
@given(st.one_of(mutated(OBJ), st.text(max_size=300)))
def test_obj_parser_raises_only_parse_errors(text):
    _check(lambda t: obj_mesh.parse_obj(t, "<fuzz>"), text)


def _fox_wgt(vertices=80):
    """The Fox's real glTF skin weights (first vertices) as WGT text."""
    names, joints, weights = glb_skin_weights(data_path("gltf_fox_khronos", "Fox.glb"))
    fox = wgt.SkinWeightsFile(joints=names, indices=joints[:vertices], weights=weights[:vertices])
    return wgt.format_wgt(fox).splitlines(keepends=True)


FOX_WGT = _fox_wgt()
DOC_WGT = documented_example().splitlines(keepends=True)
FOX_JOINTS = [line.strip().strip('"') for line in FOX_WGT[2:2 + 24]]


@FUZZ
@seed(7)
@given(st.one_of(mutated(FOX_WGT), mutated(DOC_WGT), st.text(max_size=300)))
def test_wgt_parser_raises_only_parse_errors(text):
    _check(lambda t: wgt.parse_wgt(t, "<fuzz>"), text)


@FUZZ
@seed(8)
@given(mutated(FOX_WGT))
def test_wgt_parser_against_a_mesh_raises_only_parse_errors(text):
    _check(lambda t: wgt.parse_wgt(t, "<fuzz>", joints=FOX_JOINTS, vertex_count=80), text)
