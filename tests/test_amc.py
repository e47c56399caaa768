"""AMC reader and writer against the real CMU and NaturalMotion motions, and malformed inputs."""

import numpy as np
import pytest

from contour_mocap.core.amc import AmcMotion, format_amc, parse_amc, read_amc, write_amc
from contour_mocap.core.asf import read_asf, split_lines
from contour_mocap.core.errors import InputError, ParseError

from conftest import data_path

CMU_ABSENT = {"lhipjoint", "rhipjoint"}
ENDORPHIN_ABSENT = {"LowerSpineJoint_dum", "RightHipJoint_dum", "LeftHipJoint_dum",
                    "LowerNeckJoint_dum", "RightClavicleJoint_dum", "LeftClavicleJoint_dum"}
# (skeleton, motion, frames, bones absent from the motion, header comment start) from SOURCE.md.
REAL_PAIRS = [
    (("cmu_subject01", "01.asf"), ("cmu_subject01", "01_01.amc"), 2751, CMU_ABSENT,
     ["#!OML:ASF H:\\Terrain\\"]),
    (("cmu_subject12_with_02_01", "12.asf"), ("cmu_subject12_with_02_01", "02_01.amc"), 343,
     CMU_ABSENT, ["#!OML:ASF H:\\Terrain\\"]),
    (("cmu_renamed_gsimchoni", "charleston.asf"), ("cmu_renamed_gsimchoni", "charleston1.amc"),
     506, CMU_ABSENT, ["#!OML:ASF H:\\charlestonDancing\\"]),
    (("cmu_renamed_gsimchoni", "backflip.asf"), ("cmu_renamed_gsimchoni", "backflip.amc"), 247,
     CMU_ABSENT, ["#!OML:ASF G:\\acrobat\\"]),
    (("endorphin_naturalmotion", "skeleton.asf"), ("endorphin_naturalmotion", "walking.amc"),
     1741, ENDORPHIN_ABSENT, []),
]


def path(*parts):
    return data_path("acclaim_asf_amc", *parts)


@pytest.fixture(scope="module")
def backflip():
    skeleton = read_asf(path("cmu_renamed_gsimchoni", "backflip.asf"))
    text = path("cmu_renamed_gsimchoni", "backflip.amc").read_text()
    return skeleton, text


@pytest.mark.parametrize("asf_parts, amc_parts, frames, absent, comments", REAL_PAIRS)
def test_real_motion_parses_and_round_trips(asf_parts, amc_parts, frames, absent, comments,
                                            tmp_path):
    skeleton = read_asf(path(*asf_parts))
    motion = read_amc(path(*amc_parts), skeleton)
    assert len(motion.frame_numbers) == frames
    np.testing.assert_array_equal(motion.frame_numbers, np.arange(1, frames + 1))
    assert motion.angle_unit == "deg" and motion.fully_specified
    assert len(motion.comments) == len(comments)
    assert all(c.startswith(start) for c, start in zip(motion.comments, comments))
    assert set(motion.channels) == {"root"} | {b.name for b in skeleton.bones} - absent
    assert motion.channels["root"].shape == (frames, 6)
    for bone in skeleton.bones:
        if bone.name in motion.channels:
            assert motion.channels[bone.name].shape == (frames, len(bone.dof))
    # The files carry 6 significant digits, so writing with 6 gives back the very same floats.
    write_amc(motion, tmp_path / "out.amc")
    again = read_amc(tmp_path / "out.amc", skeleton)
    assert list(again.channels) == list(motion.channels)
    for name, values in motion.channels.items():
        np.testing.assert_array_equal(again.channels[name], values)
    np.testing.assert_array_equal(again.frame_numbers, motion.frame_numbers)
    assert (again.comments, again.angle_unit, again.fully_specified) == \
           (motion.comments, motion.angle_unit, motion.fully_specified)


def test_values_as_written():
    motion = read_amc(path("cmu_subject01", "01_01.amc"))
    np.testing.assert_array_equal(motion.channels["root"][0],
                                  [9.37216, 17.8693, -17.3198, -2.01677, -7.59696, -3.23164])
    np.testing.assert_array_equal(motion.channels["rclavicle"][0], [3.64024e-15, -6.75868e-15])
    np.testing.assert_array_equal(motion.channels["ltoes"][-1], [-4.49574])
    assert list(motion.channels)[:3] == ["root", "lowerback", "upperback"]


def test_endorphin_alphabetical_order_without_skeleton_matches_with_skeleton():
    amc = path("endorphin_naturalmotion", "walking.amc")
    alone = read_amc(amc)
    bound = read_amc(amc, read_asf(path("endorphin_naturalmotion", "skeleton.asf")))
    assert list(alone.channels)[:3] == ["root", "LeftAnkleJoint", "LeftClavicleJoint"]
    for name in bound.channels:
        np.testing.assert_array_equal(alone.channels[name], bound.channels[name])
    np.testing.assert_array_equal(alone.channels["LeftAnkleJoint"][0],
                                  [6.83801, 7.14943, 3.00819])


def test_bone_order_may_change_between_frames_and_radians():
    text = (":RADIANS\n1\nroot 0 0 0 0.1 0.2 0.3\nneck 1.5\n"
            "# a comment between frames\n2\nneck 2.5\n  root 1 2 3 4 5 6  \n")
    motion = parse_amc(text)
    assert motion.angle_unit == "rad" and not motion.fully_specified and motion.comments == []
    np.testing.assert_array_equal(motion.channels["neck"], [[1.5], [2.5]])
    np.testing.assert_array_equal(motion.channels["root"][1], [1, 2, 3, 4, 5, 6])
    assert "# a comment" not in format_amc(motion) and ":RADIANS" in format_amc(motion)


def test_round_trip_to_the_written_precision():
    rng = np.random.default_rng(3)
    motion = AmcMotion(frame_numbers=np.arange(5, 25), comments=["#!OML:ASF dog.asf", "plain"],
                       channels={"root": rng.normal(0, 100, (20, 6)),
                                 "tail": rng.normal(0, 1e-3, (20, 2)),
                                 "hip": np.zeros((20, 0))},
                       angle_unit="deg", fully_specified=True)
    text = format_amc(motion, precision=4)
    assert text.startswith("#!OML:ASF dog.asf\n# plain\n:FULLY-SPECIFIED\n:DEGREES\n5\n")
    again = parse_amc(text)
    np.testing.assert_array_equal(again.frame_numbers, motion.frame_numbers)
    for name, values in motion.channels.items():
        rounded = np.array([[float(f"{v:.4g}") for v in row] for row in values]).reshape(values.shape)
        np.testing.assert_array_equal(again.channels[name], rounded)
        np.testing.assert_allclose(again.channels[name], values, rtol=1e-3)
    exact = parse_amc(format_amc(motion, precision=17))
    np.testing.assert_array_equal(exact.channels["root"], motion.channels["root"])


def amc_error(text, skeleton=None):
    with pytest.raises(ParseError) as caught:
        parse_amc(text, "bad.amc", skeleton)
    return caught.value


def line_of(text, fragment):
    return next(i + 1 for i, line in enumerate(split_lines(text)) if fragment in line)


@pytest.mark.parametrize("old, new, fragment, column, expected_word, with_skeleton", [
    ("lfemur 2.521 -31.6599", "lfemurr 2.521 -31.6599", "lfemurr", 1, "bone of the skeleton",
     True),
    ("lfemur 2.521 -31.6599 -25.4895", "lfemur 2.521 -31.6599", "lfemur 2.521 -31.6599", 1,
     "3 values", True),
    ("lfemur 2.521 -31.6599", "lfemur 2.521 -3l.6599", "-3l.6599", 14, "number", False),
    ("lfemur 2.521 -31.6599", "lfemur 2.521 nan", "2.521 nan", 14, "number", False),
    ("ltibia 1.64153\n", "ltibia 1.64153\n  ltibia 1.64153\n", "  ltibia 1.64153", 3,
     "once per frame", False),
    (":DEGREES\n", ":DEGREES\n:INCHES\n", ":INCHES", 1, "AMC keyword", False),
    (":DEGREES\n1\n", ":DEGREES\nroot 1 2 3 4 5 6\n1\n", "root 1 2 3 4 5 6", 1, "frame number",
     False),
])
def test_malformed_line_names_line_and_column(backflip, old, new, fragment, column,
                                               expected_word, with_skeleton):
    skeleton, text = backflip
    assert old in text
    bad = text.replace(old, new, 1)
    error = amc_error(bad, skeleton if with_skeleton else None)
    assert error.line == line_of(bad, fragment), str(error)
    assert error.column == column, str(error)
    assert expected_word in error.expected, str(error)


def test_missing_bone_is_reported_where_its_frame_ends(backflip):
    skeleton, text = backflip
    # With a skeleton every bone with dof must be in every frame, the first one included.
    first_short = text.replace("ltibia 1.64153\n", "", 1)
    error = amc_error(first_short, skeleton)
    assert "'ltibia'" in error.expected
    assert error.line == split_lines(first_short).index("2") + 1
    # Without one, the first frame sets the bones the others must list.
    lines = text.split("\n")
    second = lines.index("2")
    del lines[next(i for i in range(second, len(lines)) if lines[i].startswith("ltibia "))]
    second_short = "\n".join(lines)
    error = amc_error(second_short)
    assert "'ltibia'" in error.expected and error.line == lines.index("3") + 1


def test_bone_new_after_first_frame_or_changed_count(backflip):
    _, text = backflip
    extra = text.replace("\n2\n", "\n2\nnewbone 1 2\n", 1)
    error = amc_error(extra)
    assert "first frame" in error.expected and error.line == line_of(extra, "newbone")
    counts = text.replace("\n2\nroot ", "\n2\nroot 1 ", 1)
    error = amc_error(counts)
    assert "6 values" in error.expected and error.line == split_lines(counts).index("2") + 2


def test_keyword_after_frames_is_an_error(backflip):
    _, text = backflip
    bad = text.replace("\n3\n", "\n:RADIANS\n3\n", 1)
    assert amc_error(bad).line == line_of(bad, ":RADIANS")


def test_truncated_at_every_line_of_the_first_frames(backflip):
    skeleton, text = backflip
    lines = text.split("\n")
    head = 4 + 3 * 30                      # comment, 2 keywords, then 3 frames of 30 lines
    for cut in range(head):
        truncated = "\n".join(lines[:cut]) + ("\n" if cut else "")
        frame_boundary = cut >= 3 and lines[cut].isdigit()
        if frame_boundary or cut <= 3:
            motion = parse_amc(truncated, skeleton=skeleton)
            assert len(motion.frame_numbers) == max(0, (cut - 3) // 30)
            continue
        with pytest.raises(ParseError) as caught:
            parse_amc(truncated, skeleton=skeleton)
        assert caught.value.line == len(split_lines(truncated)), (cut, str(caught.value))


def test_truncated_mid_line_never_escapes_another_error(backflip):
    skeleton, text = backflip
    for cut in range(0, 12000, 11):
        try:
            parse_amc(text[:cut], skeleton=skeleton)
        except ParseError as error:
            assert 1 <= error.line <= len(split_lines(text[:cut]))


@pytest.mark.parametrize("text", ["lfemur 1 2 3\n", "\x00\x01\xff", "1\n2\n3 4\n", ":DEGREES x"])
def test_degenerate_inputs(text):
    amc_error(text)


@pytest.mark.parametrize("name", ["Left Leg", "12", "#x", ":DEGREES"])
def test_writer_refuses_names_it_could_not_read_back(name):
    motion = AmcMotion(frame_numbers=np.arange(1, 3), channels={name: np.zeros((2, 1))})
    with pytest.raises(InputError):
        format_amc(motion)
