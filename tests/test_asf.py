"""ASF reader and writer against the real CMU and NaturalMotion files, and malformed inputs."""

import dataclasses
import math

import numpy as np
import pytest

from contour_mocap.core.asf import format_asf, parse_asf, read_asf, split_lines, write_asf
from contour_mocap.core.errors import InputError, ParseError

from conftest import data_path

# (file, bone count, first bone, bones without dof) from the files' SOURCE.md and their text.
REAL_FILES = [
    (("cmu_subject01", "01.asf"), 30, "lhipjoint", {"lhipjoint", "rhipjoint"}),
    (("cmu_subject12_with_02_01", "12.asf"), 30, "lhipjoint", {"lhipjoint", "rhipjoint"}),
    (("cmu_renamed_gsimchoni", "charleston.asf"), 30, "lhipjoint", {"lhipjoint", "rhipjoint"}),
    (("cmu_renamed_gsimchoni", "backflip.asf"), 30, "lhipjoint", {"lhipjoint", "rhipjoint"}),
    (("endorphin_naturalmotion", "skeleton.asf"), 33, "LowerSpineJoint_dum",
     {"LowerSpineJoint_dum", "RightHipJoint_dum", "LeftHipJoint_dum", "LowerNeckJoint_dum",
      "RightClavicleJoint_dum", "LeftClavicleJoint_dum"}),
]


def asf_path(*parts):
    return data_path("acclaim_asf_amc", *parts)


def cmu_text():
    return asf_path("cmu_subject01", "01.asf").read_text()


def assert_same_skeleton(a, b):
    """Equal up to the last bits lost turning radians into degrees and back."""
    assert (a.name, a.version, a.units, a.documentation, a.skins) == \
           (b.name, b.version, b.units, b.documentation, b.skins)
    assert (a.root.order, a.root.axis) == (b.root.order, b.root.axis)
    np.testing.assert_array_equal(a.root.position, b.root.position)
    np.testing.assert_allclose(a.root.orientation, b.root.orientation, rtol=1e-14, atol=1e-15)
    assert [x.name for x in a.bones] == [x.name for x in b.bones]
    for x, y in zip(a.bones, b.bones):
        assert (x.id, x.length, x.axis_order, x.dof, x.bodymass, x.cofmass) == \
               (y.id, y.length, y.axis_order, y.dof, y.bodymass, y.cofmass)
        np.testing.assert_allclose(x.direction, y.direction, rtol=1e-15, atol=1e-16)
        np.testing.assert_allclose(x.axis, y.axis, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(np.array(x.limits).reshape(-1, 2),
                                   np.array(y.limits).reshape(-1, 2), rtol=1e-14, atol=1e-15)
    assert a.hierarchy == b.hierarchy


@pytest.mark.parametrize("parts, count, first, no_dof", REAL_FILES)
def test_real_file_parses(parts, count, first, no_dof):
    skeleton = read_asf(asf_path(*parts))
    assert len(skeleton.bones) == count
    assert skeleton.bones[0].name == first
    assert {b.name for b in skeleton.bones if not b.dof} == no_dof
    assert skeleton.root.order == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert skeleton.root.axis == "XYZ"
    children = [c for cs in skeleton.hierarchy.values() for c in cs]
    assert sorted(children) == sorted(b.name for b in skeleton.bones)
    for bone in skeleton.bones:
        assert np.linalg.norm(bone.direction) == pytest.approx(1.0, abs=1e-12)
        assert len(bone.limits) == len(bone.dof)


@pytest.mark.parametrize("parts, count, first, no_dof", REAL_FILES)
def test_real_file_round_trip(parts, count, first, no_dof, tmp_path):
    skeleton = read_asf(asf_path(*parts))
    write_asf(skeleton, tmp_path / "out.asf")
    again = read_asf(tmp_path / "out.asf")
    assert_same_skeleton(skeleton, again)
    assert format_asf(again) == format_asf(read_asf(tmp_path / "out.asf"))


def test_cmu_values_in_radians_and_file_lengths():
    skeleton = read_asf(asf_path("cmu_subject01", "01.asf"))
    assert skeleton.units == {"mass": 1.0, "length": 0.45, "angle": "deg"}
    assert skeleton.version == "1.10" and skeleton.name == "VICON"
    assert skeleton.documentation.splitlines() == [
        ".ast/.asf automatically generated from VICON data using",
        "VICON BodyBuilder and BodyLanguage model FoxedUp or BRILLIANT.MOD"]
    femur = skeleton.bone("lfemur")
    assert femur.id == 2 and femur.length == 7.1578
    np.testing.assert_allclose(femur.axis, np.radians([0, 0, 20]))
    np.testing.assert_allclose(femur.direction, np.array([0.34202, -0.939693, 0]) /
                               np.linalg.norm([0.34202, -0.939693, 0]))
    assert femur.dof == ("rx", "ry", "rz")
    np.testing.assert_allclose(femur.limits, np.radians([(-160, 20), (-70, 70), (-60, 70)]))
    assert skeleton.bone("ltibia").dof == ("rx",)
    assert skeleton.bone("lfoot").dof == ("rx", "rz")
    assert skeleton.parent_of("ltibia") == "lfemur"
    assert skeleton.parent_of("lhipjoint") == "root"
    assert skeleton.hierarchy["root"] == ["lhipjoint", "rhipjoint", "lowerback"]
    assert skeleton.hierarchy["thorax"] == ["lowerneck", "lclavicle", "rclavicle"]


def test_endorphin_dialect():
    skeleton = read_asf(asf_path("endorphin_naturalmotion", "skeleton.asf"))
    assert skeleton.name == "character01ASF"
    assert skeleton.units["length"] == 0.01
    assert skeleton.documentation == "NaturalMotion Export"
    spine = skeleton.bone("LowerSpineJoint")
    assert spine.limits == [(-math.inf, math.inf)] * 3
    np.testing.assert_allclose(spine.axis, np.radians([-90, 0, 90]))
    assert skeleton.parent_of("LowerSpineJoint") == "LowerSpineJoint_dum"
    assert skeleton.parent_of("LowerSpineJoint_dum") == "root"


FEATURES = """# a hand-written file using the corners of the format
:version 1.10
:name  test  skeleton
:units length 2.54 mass 3 angle rad
  time 120
:documentation first line
   second line, indented

   fourth after a blank
:skin dog.obj
:root
   axis ZXY
   order RZ RX TY TX TZ RY     # interleaved channels
   position 1 2 3
   orientation 0.1 0.2 0.3
:bonedata
  begin
    name neck
    direction 0,0,2
    length 4
    axis 0.5 0 0 zyx
    bodymass 1.5
    cofmass 0.25
    dof l rz tx
    limits (0 2) (-inf inf)
           (-1.0 +inf)
  end
  begin
    id 7
    name head
    direction 0 1 0
    length 1e-1
    axis 0 0 0 YXZ
    dof ry
    limits
      (-0.5 0.5)
  end
  begin
    name jaw
    length 0.5
    direction 0 -1 0
    axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root neck
    neck head
    head jaw
  end
"""


def test_format_corners():
    skeleton = parse_asf(FEATURES)
    assert skeleton.name == "test  skeleton"
    assert skeleton.units == {"mass": 3.0, "length": 2.54, "angle": "rad", "time": 120.0}
    assert skeleton.documentation == "first line\nsecond line, indented\n\nfourth after a blank"
    assert skeleton.skins == ["dog.obj"]
    assert skeleton.root.order == ("rz", "rx", "ty", "tx", "tz", "ry")
    assert skeleton.root.axis == "ZXY"
    np.testing.assert_array_equal(skeleton.root.orientation, [0.1, 0.2, 0.3])  # already radians
    neck = skeleton.bone("neck")
    assert neck.id is None and neck.axis_order == "ZYX" and neck.dof == ("l", "rz", "tx")
    np.testing.assert_array_equal(neck.direction, [0, 0, 1])
    assert neck.limits == [(0.0, 2.0), (-math.inf, math.inf), (-1.0, math.inf)]
    assert (neck.bodymass, neck.cofmass) == (1.5, 0.25)
    head = skeleton.bone("head")
    assert head.id == 7 and head.length == 0.1 and head.limits == [(-0.5, 0.5)]
    assert skeleton.bone("jaw").dof == () and skeleton.bone("jaw").limits == []
    assert skeleton.parent_of("jaw") == "head"
    assert_same_skeleton(skeleton, parse_asf(format_asf(skeleton)))


def test_angles_written_in_the_declared_unit():
    skeleton = parse_asf(cmu_text())
    text = format_asf(skeleton)
    assert "    axis 0 0 20 XYZ" in text
    assert "    limits (-160 20)" in text
    in_radians = dataclasses.replace(skeleton, units={**skeleton.units, "angle": "rad"})
    text = format_asf(in_radians)
    assert "  angle rad" in text and "(-160 20)" not in text
    assert f"    axis 0 0 {math.radians(20)!r} XYZ" in text
    assert_same_skeleton(in_radians, parse_asf(text))


def edit(text, old, new, count=1):
    assert text.count(old) >= count, old
    return text.replace(old, new, count)


def line_of(text, fragment, nth=0):
    lines = [i + 1 for i, line in enumerate(split_lines(text)) if fragment in line]
    return lines[nth]


def parse_error(text):
    with pytest.raises(ParseError) as caught:
        parse_asf(text, "bad.asf")
    return caught.value


@pytest.mark.parametrize("old, new, fragment, expected_word", [
    ("    lfemur ltibia", "    lfemur lshin", "lfemur lshin", "bonedata"),    # unknown child
    ("    lradius lwrist", "    lradios lwrist", "lradios lwrist", "bonedata"),  # unknown parent
    ("length 7.1578", "length 7.15x8", "length 7.15x8", "number"),            # bad number
    ("direction 0.34202 -0.939693 0  ", "direction 0.34202 -0.939693", "direction 0.34202 -0.939693",
     "3 numbers"),
    ("axis 0 0 20  XYZ", "axis 0 0 20  XYY", "XYY", "rotation order"),
    ("    dof rx ry rz\n    limits (-160.0 20.0)\n", "    dof rx rw rz\n    limits (-160.0 20.0)\n",
     "dof rx rw rz", "dof"),
    ("  angle deg", "  angle grad", "angle grad", "angle unit"),
    ("    limits (-10.0 170.0)", "    limits (-10.0 1e)", "(-10.0 1e)", "limit"),
    ("    limits (-10.0 170.0)", "    limits (170.0 -10.0)", "(170.0 -10.0)", "lower limit"),
    ("     name ltibia", "     name lfemur", "name lfemur", "new bone name"),  # duplicate name
    ("    rfemur rtibia", "    rfemur rtibia ltibia", "rfemur rtibia ltibia", "one parent"),
    ("     id 3 ", "     id 3.5 ", "id 3.5", "integer"),
    ("     name ltibia", "     nome ltibia", "nome ltibia", "bone field"),
    (":hierarchy", ":hierarchy\n  begin\n  end\n:hierarchy", ":hierarchy", "one :hierarchy"),
    (":root", ":roots", ":roots", "ASF keyword"),
    ("   order TX TY TZ RX RY RZ", "   order TX TY TZ RX RY RX", "RY RX", "root channel"),
])
def test_malformed_edit_names_line(old, new, fragment, expected_word):
    text = edit(cmu_text(), old, new)
    error = parse_error(text)
    nth = 1 if fragment in ("name lfemur", ":hierarchy") else 0
    assert error.line == line_of(text, fragment, nth), str(error)
    assert expected_word in error.expected, str(error)
    assert error.path == "bad.asf" and "bad.asf:" in str(error)


def test_cycle_in_hierarchy_is_an_error_on_the_closing_link():
    # ltibia's parent becomes lfoot, whose parent is ltibia: a loop cut off from the root.
    text = edit(cmu_text(), "    lfemur ltibia\n", "    lfoot ltibia\n")
    error = parse_error(text)
    assert "cycle" in error.expected and "ltibia" in error.expected and "lfoot" in error.expected
    assert error.line == line_of(text, "    ltibia lfoot")


def test_self_parent_is_a_cycle():
    text = edit(cmu_text(), "    lfemur ltibia\n", "    ltibia ltibia\n")
    error = parse_error(text)
    assert "cycle" in error.expected and error.line == line_of(text, "ltibia ltibia")


def test_dof_limit_count_mismatch():
    missing = edit(cmu_text(), "           (-70.0 70.0)\n           (-60.0 70.0)\n",
                   "           (-70.0 70.0)\n")
    error = parse_error(missing)
    assert "3 limit pairs" in error.expected
    assert error.line == line_of(missing, "(-70.0 70.0)")
    extra = edit(cmu_text(), "    limits (-10.0 170.0)\n", "    limits (-10.0 170.0)\n (0 1)\n")
    error = parse_error(extra)
    assert "1 limit pairs" in error.expected and error.line == line_of(extra, " (0 1)")


def test_bone_without_required_field_or_parent():
    text = edit(cmu_text(), "     length 7.49137   \n", "")
    error = parse_error(text)
    assert "'length'" in error.expected
    assert error.line == line_of(text, "limits (-10.0 170.0)") + 1     # that bone's 'end'
    orphan = edit(cmu_text(), "    rfoot rtoes\n", "")
    error = parse_error(orphan)
    assert "rtoes" in error.expected and error.line == line_of(orphan, "  end", -1)


def test_truncated_everywhere_is_a_parse_error_at_the_end():
    text = cmu_text()
    final_end = text.rstrip().rfind("end")
    cuts = sorted(set(range(0, final_end, 13)) | {i + 1 for i, c in enumerate(text[:final_end])
                                                   if c == "\n"})
    for cut in cuts:
        truncated = text[:cut]
        with pytest.raises(ParseError) as caught:
            parse_asf(truncated)
        assert caught.value.line == len(split_lines(truncated)), (cut, str(caught.value))


@pytest.mark.parametrize("text", ["", "\n\n", "garbage\n", ":version", "\x00\xff\x01 (((",
                                  ":bonedata\n begin\n end\n", ":units mass"])
def test_degenerate_inputs(text):
    parse_error(text)


def test_undecodable_bytes_still_give_parse_errors(tmp_path):
    path = tmp_path / "binary.asf"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ParseError) as caught:
        read_asf(path)
    assert caught.value.path == str(path)


def test_missing_root_field_reported_at_the_end_of_root():
    text = edit(cmu_text(), "   orientation 0 0 0 \n", "")
    error = parse_error(text)
    assert "'orientation'" in error.expected and error.line == line_of(text, "   position 0 0 0")


@pytest.mark.parametrize("name", ["Left Leg", "root", "a#b", "(x)", ":name", "a,b"])
def test_writer_refuses_names_it_could_not_read_back(name):
    skeleton = parse_asf(FEATURES)
    skeleton.bones[0].name = name
    with pytest.raises(InputError):
        format_asf(skeleton)
