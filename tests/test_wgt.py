"""WGT skin weights: the documented example, the Fox's real glTF weights, malformed inputs."""

import json
import re
import struct

import numpy as np
import pytest

from contour_mocap.core.asf import read_asf, split_lines
from contour_mocap.core.errors import InputError, ParseError
from contour_mocap.core.wgt import SUM_TOLERANCE, SkinWeightsFile, format_wgt, parse_wgt, read_wgt, write_wgt

from conftest import REPO, data_path

_COMPONENTS = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}


def glb_skin_weights(path):
    """The first skinned primitive's JOINTS_0/WEIGHTS_0 and its skin's joint names."""
    data = path.read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20:20 + json_length])
    binary = data[20 + json_length + 8:]

    def accessor(index):
        acc = gltf["accessors"][index]
        view = gltf["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_COMPONENTS[acc["componentType"]])
        width = {"SCALAR": 1, "VEC4": 4}[acc["type"]]
        stride = view.get("byteStride", dtype.itemsize * width)
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        raw = np.frombuffer(binary, np.uint8, acc["count"] * stride, start).reshape(acc["count"], stride)
        return raw[:, :dtype.itemsize * width].copy().view(dtype).reshape(acc["count"], width)

    mesh_node = next(n for n in gltf["nodes"] if "skin" in n and "mesh" in n)
    primitive = gltf["meshes"][mesh_node["mesh"]]["primitives"][0]
    names = [gltf["nodes"][j]["name"] for j in gltf["skins"][mesh_node["skin"]]["joints"]]
    joints = accessor(primitive["attributes"]["JOINTS_0"]).astype(np.int64)
    weights = accessor(primitive["attributes"]["WEIGHTS_0"]).astype(np.float64)
    return names, joints, weights


def dense(weights_file):
    matrix = np.zeros((len(weights_file.indices), len(weights_file.joints)))
    rows = np.repeat(np.arange(len(weights_file.indices)), weights_file.indices.shape[1])
    np.add.at(matrix, (rows, weights_file.indices.ravel()), weights_file.weights.ravel())
    return matrix


def documented_example():
    text = (REPO / "docs" / "formats.md").read_text()
    block = re.search(r"```wgt\n(.*?)```", text, re.S)
    assert block, "docs/formats.md has a ```wgt example block"
    return block.group(1)


EXAMPLE = """WGT 1
# three vertices of a leg
joints 3
lfemur
ltibia
"left paw"
vertices 3
lfemur 1
lfemur 0.5 ltibia 0.5
ltibia 0.25 "left paw" 0.75
"""


def test_documented_example_parses():
    weights = parse_wgt(documented_example())
    assert len(weights.joints) >= 2 and len(weights.indices) >= 2
    np.testing.assert_allclose(weights.weights.sum(axis=1), 1.0, atol=SUM_TOLERANCE)


def test_example_arrays():
    weights = parse_wgt(EXAMPLE)
    assert weights.joints == ["lfemur", "ltibia", "left paw"]
    assert weights.comments == ["# three vertices of a leg"]
    np.testing.assert_array_equal(weights.indices, [[0, 0], [0, 1], [1, 2]])
    np.testing.assert_array_equal(weights.weights, [[1, 0], [0.5, 0.5], [0.25, 0.75]])
    assert format_wgt(weights) == EXAMPLE


def test_fox_weights_round_trip(tmp_path):
    names, joints, weights = glb_skin_weights(data_path("gltf_fox_khronos", "Fox.glb"))
    assert len(names) == 24 and joints.shape == (1728, 4)
    fox = SkinWeightsFile(joints=names, indices=joints, weights=weights)
    write_wgt(fox, tmp_path / "fox.wgt")
    again = read_wgt(tmp_path / "fox.wgt", joints=names, vertex_count=1728)
    assert again.joints == names
    assert again.indices.shape[0] == 1728 and again.indices.shape[1] <= 4
    # Six significant digits: each weight comes back within half a unit of its 6th digit.
    np.testing.assert_allclose(dense(again), dense(fox), rtol=5e-6, atol=0)
    assert format_wgt(again) == (tmp_path / "fox.wgt").read_text()


def test_names_that_need_quoting_round_trip():
    names = ["Left Leg", 'say "hi"', "back\\slash", "#hash", "plain.L", "1"]
    weights = SkinWeightsFile(joints=names, indices=np.arange(6).reshape(6, 1),
                              weights=np.ones((6, 1)))
    again = parse_wgt(format_wgt(weights))
    assert again.joints == names
    np.testing.assert_array_equal(again.indices, weights.indices)


def test_renormalize_is_opt_in():
    skewed = EXAMPLE.replace("lfemur 0.5 ltibia 0.5", "lfemur 1 ltibia 3")
    with pytest.raises(ParseError) as caught:
        parse_wgt(skewed)
    assert caught.value.line == line_of(skewed, "lfemur 1 ltibia 3")
    assert "sum" in caught.value.found and "renormalize" in caught.value.expected
    fixed = parse_wgt(skewed, renormalize=True)
    np.testing.assert_allclose(fixed.weights[1], [0.25, 0.75])
    just_within = EXAMPLE.replace("lfemur 1\n", f"lfemur {1 + SUM_TOLERANCE / 2}\n")
    assert parse_wgt(just_within).weights[0, 0] == 1 + SUM_TOLERANCE / 2


def test_known_joints_and_mesh_vertex_count():
    skeleton = read_asf(data_path("acclaim_asf_amc", "cmu_subject01", "01.asf"))
    bones = [bone.name for bone in skeleton.bones]
    text = EXAMPLE.replace('"left paw"', "lfoot")
    assert parse_wgt(text, joints=bones, vertex_count=3).joints == ["lfemur", "ltibia", "lfoot"]
    error = wgt_error(EXAMPLE, joints=bones)
    assert error.line == line_of(EXAMPLE, '"left paw"') and "skeleton" in error.expected
    error = wgt_error(EXAMPLE, vertex_count=4)
    assert error.line == line_of(EXAMPLE, "vertices 3") and "4 vertices" in error.expected


def line_of(text, fragment, nth=0):
    return [i + 1 for i, line in enumerate(split_lines(text)) if fragment in line][nth]


def wgt_error(text, **options):
    with pytest.raises(ParseError) as caught:
        parse_wgt(text, "bad.wgt", **options)
    assert caught.value.path == "bad.wgt"
    return caught.value


@pytest.mark.parametrize("old, new, fragment, expected_word", [
    ("WGT 1", "WGT 2", "WGT 2", "version 1"),
    ("WGT 1", "WTG 1", "WTG 1", "header"),
    ("WGT 1", "WGT one", "WGT one", "version"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0.5 lshin 0.5", "lshin", "'joints' list"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0.5 ltibia 0.5x", "0.5x", "weight"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 1.5 ltibia -0.5", "-0.5", "non-negative"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0.5 ltibia", "lfemur 0.5 ltibia", "a weight after"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0.5 lfemur 0.5", "lfemur 0.5 lfemur", "once per vertex"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0.5 ltibia 0.4", "ltibia 0.4", "summing to 1"),
    ("lfemur 0.5 ltibia 0.5", "lfemur 0 ltibia 0", "ltibia 0", "summing to 1"),
    ('"left paw"\n', '"left paw\n', '"left paw', "quoted name"),
    ("ltibia\n", "lfemur\n", "lfemur", "new joint name"),
    ("ltibia\n", "ltibia tibia\n", "ltibia tibia", "one joint name"),
    ("joints 3", "joints three", "joints three", "count"),
    ("vertices 3", "vertex 3", "vertex 3", "'vertices"),
    ("vertices 3", "vertices 2", "ltibia 0.25", "end of the file"),
])
def test_malformed_names_line(old, new, fragment, expected_word):
    text = EXAMPLE.replace(old, new, 1)
    error = wgt_error(text)
    nth = 1 if fragment == "lfemur" else 0
    assert error.line == line_of(text, fragment, nth), str(error)
    assert expected_word in error.expected, str(error)


def test_zero_sum_stays_an_error_with_renormalize():
    text = EXAMPLE.replace("lfemur 1\n", "lfemur 0\n")
    assert wgt_error(text, renormalize=True).line == line_of(text, "lfemur 0")


def test_truncated_files():
    lines = EXAMPLE.split("\n")
    for cut in range(len(lines) - 2):           # the last two pieces are the final line and ""
        truncated = "\n".join(lines[:cut + 1]) + "\n"
        error = wgt_error(truncated)
        assert error.line == len(split_lines(truncated)), str(error)
    for cut in range(len(EXAMPLE)):             # any byte: a ParseError or a parse, nothing else
        try:
            parse_wgt(EXAMPLE[:cut])
        except ParseError:
            pass


@pytest.mark.parametrize("text", ["", "\x00\xff", "WGT 1", "WGT 1\njoints 1\n", "WGT 1\n\"\n"])
def test_degenerate_inputs(text):
    wgt_error(text)


@pytest.mark.parametrize("indices, weights", [
    ([[0, 1]], [[0.5, 0.4]]),          # bad sum
    ([[0, 5]], [[0.5, 0.5]]),          # joint index out of range
    ([[0, 0]], [[0.5, 0.5]]),          # a joint twice
    ([[0, 1]], [[1.5, -0.5]]),         # negative
    ([[0, 1]], [[1.0]]),               # shapes differ
])
def test_writer_refuses_what_the_reader_would(indices, weights):
    bad = SkinWeightsFile(joints=["a", "b"], indices=np.array(indices), weights=np.array(weights))
    with pytest.raises(InputError):
        format_wgt(bad)
