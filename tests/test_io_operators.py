"""ASF and AMC through Blender: what the export operators write reads back as what went in, and a
bad file gives a clear report and creates nothing."""

import numpy as np
import pytest

from conftest import data_path
from contour_mocap.core.amc import read_amc
from contour_mocap.core.asf import read_asf
from contour_mocap.core.asf_rig import acclaim_positions, cmu_metres_per_unit

CMU = ("acclaim_asf_amc", "cmu_subject01")


def _import(bpy, asf_path, amc_path=None):
    assert bpy.ops.contour_mocap.import_asf(filepath=str(asf_path)) == {"FINISHED"}
    armature = bpy.context.active_object
    if amc_path is not None:
        assert bpy.ops.contour_mocap.import_amc(filepath=str(amc_path), start_frame=1) == {"FINISHED"}
    return armature


@pytest.mark.parametrize("folder,name", [(CMU[1], "01.asf"), ("endorphin_naturalmotion", "skeleton.asf")])
def test_asf_export_round_trip(blender, tmp_path, folder, name):
    source = data_path("acclaim_asf_amc", folder, name)
    _import(blender, source)
    out = tmp_path / "out.asf"
    assert blender.ops.contour_mocap.export_asf(filepath=str(out)) == {"FINISHED"}
    original, written = read_asf(source), read_asf(out)
    assert [b.name for b in written.bones] == [b.name for b in original.bones]
    assert written.hierarchy == {k: v for k, v in original.hierarchy.items() if v}
    assert written.units == original.units and written.root.order == original.root.order
    for a, b in zip(original.bones, written.bones):
        assert b.dof == a.dof and b.axis_order == a.axis_order
        assert np.allclose(b.axis, a.axis, atol=1e-6)
        assert np.allclose(b.direction, a.direction / np.linalg.norm(a.direction), atol=1e-5)
        assert b.length == pytest.approx(a.length, rel=1e-5, abs=1e-6)
        assert np.allclose(np.array(b.limits, float), np.array(a.limits, float), atol=1e-6)


def test_amc_export_round_trip(blender, tmp_path):
    asf_path = data_path(*CMU, "01.asf")
    amc_path = data_path(*CMU, "01_01.amc")
    _import(blender, asf_path, amc_path)
    blender.context.scene.frame_end = 80
    out = tmp_path / "out.amc"
    assert blender.ops.contour_mocap.export_amc(filepath=str(out)) == {"FINISHED"}
    asf = read_asf(asf_path)
    original, written = read_amc(amc_path, asf), read_amc(out, asf)
    assert len(written.frame_numbers) == 80
    first = type(original)(original.frame_numbers[:80], {k: v[:80] for k, v in original.channels.items()},
                           original.angle_unit, True, [])
    scale = cmu_metres_per_unit(asf)
    expected = acclaim_positions(asf, first, scale)
    got = acclaim_positions(asf, written, scale)
    assert np.abs(got - expected).max() < 1e-4 * np.ptp(expected.reshape(-1, 3), axis=0).max()
    for bone, values in first.channels.items():
        difference = np.abs(written.channels[bone] - values)
        assert np.minimum(difference, np.abs(difference - 360)).max() < 1e-2, bone


def _counts(bpy):
    return len(bpy.data.objects), len(bpy.data.armatures), len(bpy.data.actions)


def _truncated_cmu(lines):
    return "".join(data_path(*CMU, "01.asf").read_text().splitlines(keepends=True)[:lines])


@pytest.mark.parametrize("text,message", [
    (":version 1.10\n:name x\n:root\n  order tx ty tz rx ry rz\n  axis XYZ\n  position 0 0 zero\n:bonedata\n:hierarchy\n",
     "bad.asf:6:16: expected a number"),
    (lambda: _truncated_cmu(40), "bad.asf:41: expected"),
])
def test_bad_asf_reports_and_creates_nothing(blender, tmp_path, text, message):
    bad = tmp_path / "bad.asf"
    bad.write_text(text() if callable(text) else text)
    before = _counts(blender)
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.import_asf(filepath=str(bad))
    assert message in str(failure.value)
    assert _counts(blender) == before


def test_amc_with_unknown_bone_reports_and_keys_nothing(blender, tmp_path):
    armature = _import(blender, data_path(*CMU, "01.asf"))
    bad = tmp_path / "bad.amc"
    bad.write_text(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\ntail 1 2 3\n")
    before = _counts(blender)
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.import_amc(filepath=str(bad))
    assert "bad.amc:5" in str(failure.value)
    assert _counts(blender) == before and armature.animation_data is None


def test_import_amc_needs_an_asf_armature(blender):
    assert not blender.ops.contour_mocap.import_amc.poll()


def _fox(bpy):
    bpy.ops.import_scene.gltf(filepath=str(data_path("gltf_fox_khronos", "Fox.glb")))
    armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    mesh = next(o for o in bpy.context.scene.objects if o.type == "MESH")
    for obj in bpy.context.selected_objects:
        obj.select_set(False)
    mesh.select_set(True)
    bpy.context.view_layer.objects.active = mesh
    return armature, mesh


def test_wgt_export_and_import_round_trip(blender, tmp_path):
    from contour_mocap.operators import rig_bridge

    armature, mesh = _fox(blender)
    bones = [bone.name for bone in armature.data.bones if bone.use_deform]
    before = rig_bridge.skin_weights(mesh, bones).dense(len(bones))
    out = tmp_path / "fox.wgt"
    assert blender.ops.contour_mocap.export_wgt(filepath=str(out)) == {"FINISHED"}
    mesh.vertex_groups.clear()
    assert blender.ops.contour_mocap.import_wgt(filepath=str(out)) == {"FINISHED"}
    after = rig_bridge.skin_weights(mesh, bones).dense(len(bones))
    normalized = before / before.sum(axis=1, keepdims=True)
    assert after.shape == (1728, len(bones)) and abs(after - normalized).max() < 2e-6


def test_wgt_for_another_mesh_reports_and_changes_nothing(blender, tmp_path):
    from contour_mocap.core.wgt import SkinWeightsFile, write_wgt

    armature, mesh = _fox(blender)
    first_bone = armature.data.bones[1].name
    wrong = tmp_path / "wrong.wgt"
    write_wgt(SkinWeightsFile([first_bone], np.zeros((10, 1), int), np.ones((10, 1))), wrong)
    groups = [(g.name, g.index) for g in mesh.vertex_groups]
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.import_wgt(filepath=str(wrong))
    assert "wrong.wgt" in str(failure.value) and "1728" in str(failure.value)
    assert [(g.name, g.index) for g in mesh.vertex_groups] == groups


def test_missing_file_reports_and_creates_nothing(blender, tmp_path):
    missing = tmp_path / "nowhere.asf"
    before = _counts(blender)
    with pytest.raises(RuntimeError) as failure:
        blender.ops.contour_mocap.import_asf(filepath=str(missing))
    assert "nowhere.asf" in str(failure.value)
    assert _counts(blender) == before
