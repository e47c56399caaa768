"""OBJ reader/writer: round trips, the corner forms of real exporters, Blender as the oracle,
and malformed files reported with their line and column."""

import numpy as np
import pytest

from contour_mocap.core.errors import ParseError
from contour_mocap.core.obj_mesh import ObjMesh, format_obj, parse_obj, read_obj, write_obj


def _tetrahedron():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return ObjMesh(vertices, triangles)


def test_round_trip_keeps_vertices_to_the_written_decimals_and_faces_exactly(tmp_path):
    rng = np.random.default_rng(7)
    mesh = ObjMesh(rng.normal(size=(50, 3)), rng.integers(0, 50, size=(80, 3)))
    path = tmp_path / "m.obj"
    write_obj(mesh, path, header="made by a test\nsecond line")
    back = read_obj(path)
    assert np.abs(back.vertices - mesh.vertices).max() <= 0.5e-6 + 1e-12
    assert np.array_equal(back.triangles, mesh.triangles)
    text = path.read_text()
    assert text.startswith("# made by a test\n# second line\nv ")
    assert format_obj(back) == text.split("\n", 2)[2]   # writing what was read gives the same bytes


def test_negative_zero_is_written_as_zero():
    mesh = ObjMesh([[-0.0, -1e-9, 2.0]], np.zeros((0, 3)))
    assert format_obj(mesh) == "v 0.000000 0.000000 2.000000\n"


def test_corner_forms_negative_indices_and_polygons_become_fans():
    text = """# exporter comment
mtllib x.mtl
o thing
v 0 0 0
v 1 0 0 1.0
v 1 1 0 0.5 0.5 0.5
v 0 1 0
vt 0 0
vn 0 0 1
s off
usemtl m
f 1/1/1 2/1/1 3/1/1 4/1/1
f -4//1 -2//1 -1//1
l 1 2
"""
    mesh = parse_obj(text)
    assert mesh.vertices.shape == (4, 3)
    assert np.array_equal(mesh.vertices[2], [1, 1, 0])
    assert mesh.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]


def test_crlf_and_cr_line_ends_count_lines_like_an_editor():
    with pytest.raises(ParseError) as error:
        parse_obj("v 0 0 0\r\nv 1 0 0\rv 0 1 x\n", "m.obj")
    assert (error.value.line, error.value.column, error.value.found) == (3, 7, "x")


@pytest.mark.parametrize("text, line, column, expected", [
    ("v 0 0\n", 1, 5, "3 coordinates"),
    ("v 0 0 0\nv 1 0 zero\n", 2, 7, "a number"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", 4, 7, "a vertex index defined above"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", 4, 7, "a vertex index defined above"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n", 4, 7, "a vertex index defined above"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", 4, 2, "a face with at least 3 vertices"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3a\n", 4, 7, "a face corner"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3/1/1/1\n", 4, 7, "a face corner"),
    ("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n", 1, 3, "a vertex index defined above"),
])
def test_malformed_files_name_the_line_and_column(text, line, column, expected):
    with pytest.raises(ParseError) as error:
        parse_obj(text, "bad.obj")
    assert (error.value.line, error.value.column) == (line, column)
    assert expected in error.value.expected
    assert str(error.value).startswith(f"bad.obj:{line}:{column}:")


def test_truncated_file_is_a_parse_error(tmp_path):
    path = tmp_path / "t.obj"
    write_obj(_tetrahedron(), path)
    data = path.read_bytes()
    path.write_bytes(data[: data.index(b"\nf ") + 5])   # cut inside the first face
    with pytest.raises(ParseError) as error:
        read_obj(path)
    assert error.value.line == 5


def _blender_vertices_and_polygons(obj):
    mesh = obj.data
    vertices = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", vertices)
    polygons = [tuple(p.vertices) for p in mesh.polygons]
    return vertices.reshape(-1, 3), polygons


def test_blender_reads_what_we_write_and_we_read_what_blender_writes(blender, tmp_path):
    bpy = blender
    # Blender's exporter writes quads and triangles with v/vt/vn corners; keep its raw axes.
    bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=7, radius=0.7)
    sphere = bpy.context.active_object
    exported = tmp_path / "blender.obj"
    bpy.ops.wm.obj_export(filepath=str(exported), export_selected_objects=True,
                          forward_axis="Y", up_axis="Z", export_materials=False)
    ours = read_obj(exported)
    vertices, polygons = _blender_vertices_and_polygons(sphere)
    assert np.abs(ours.vertices - vertices).max() < 1e-6
    assert len(ours.triangles) == sum(len(p) - 2 for p in polygons)
    fans = [[p[0], p[i], p[i + 1]] for p in polygons for i in range(1, len(p) - 1)]
    assert ours.triangles.tolist() == fans

    # and Blender's importer reads our file as the same mesh, in the same face order
    written = tmp_path / "ours.obj"
    write_obj(ours, written)
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.wm.obj_import(filepath=str(written), forward_axis="Y", up_axis="Z")
    imported = bpy.context.selected_objects[0]
    vertices, polygons = _blender_vertices_and_polygons(imported)
    assert np.abs(vertices - ours.vertices).max() < 1e-6
    assert [list(p) for p in polygons] == ours.triangles.tolist()
