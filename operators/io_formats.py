"""File > Import/Export of Acclaim ASF skeletons, AMC motions and WGT skin weights.

The operators only gather options and report; the work is in asf_armature / skin_weights_io,
callable without an operator (the way io_anim_bvh is built).
"""

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.amc import read_amc, write_amc
from ..core.asf import read_asf, write_asf
from ..core.asf_rig import amc_basis, basis_to_amc
from ..core.errors import ContourMocapError, InputError
from ..core.skinning import SkinWeights
from ..core.wgt import SkinWeightsFile, read_wgt, write_wgt
from . import asf_armature, keys, rig_bridge


def _active_asf_armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" and asf_armature.ASF_PROPERTY in obj.data else None


class _OnAsfArmature:
    """For operators that work on an armature imported from an ASF skeleton."""

    @classmethod
    def poll(cls, context):
        if _active_asf_armature(context) is None:
            cls.poll_message_set("Select an armature imported from an ASF skeleton")
            return False
        return True


class CONTOUR_MOCAP_OT_import_asf(bpy.types.Operator, ImportHelper):
    """Import an Acclaim skeleton (ASF) as an armature"""
    bl_idname = "contour_mocap.import_asf"
    bl_label = "Import Acclaim Skeleton (.asf)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filename_ext = ".asf"
    filter_glob: StringProperty(default="*.asf", options={"HIDDEN"})
    metres_per_unit: FloatProperty(
        name="Metres per Unit", default=0.0, min=0.0, soft_max=10.0, precision=6,
        description="Length of one ASF length unit in metres; 0 uses CMU's rule (0.0254 / units length)",
    )

    def execute(self, context):
        try:
            asf = read_asf(self.filepath)
            obj, rig = asf_armature.create_armature(context, asf, self.metres_per_unit or None)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for other in context.selected_objects:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        inexact = [name for name, c in zip(rig.skeleton.names, rig.channels) if c.permutation is None and c.rotation_dof]
        message = f"Imported {len(asf.bones)} bones from {asf.name or self.filepath}"
        if inexact:
            message += f"; {len(inexact)} bones have axes not along the bone and use quaternions without limits"
        self.report({"INFO"}, message)
        return {"FINISHED"}


class CONTOUR_MOCAP_OT_import_amc(_OnAsfArmature, bpy.types.Operator, ImportHelper):
    """Import an Acclaim motion (AMC) onto the active armature imported from its ASF"""
    bl_idname = "contour_mocap.import_amc"
    bl_label = "Import Acclaim Motion (.amc)"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".amc"
    filter_glob: StringProperty(default="*.amc", options={"HIDDEN"})
    start_frame: IntProperty(name="Start Frame", default=-1, description="Frame of the first AMC frame; -1 uses the scene start")
    set_scene_range: BoolProperty(name="Set Scene Range", default=True, description="Fit the scene's frame range to the motion")


    def execute(self, context):
        armature = _active_asf_armature(context)
        try:
            rig = asf_armature.rig_of_armature(armature)
            motion = read_amc(self.filepath, rig.asf)
            basis = amc_basis(rig, motion)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        start = context.scene.frame_start if self.start_frame < 0 else self.start_frame
        frames = [start + k for k in range(len(basis))]
        name = bpy.path.display_name_from_filepath(self.filepath)
        keys.write_pose_keys(armature, rig.skeleton, frames, basis, name)
        if self.set_scene_range and frames:
            context.scene.frame_start, context.scene.frame_end = frames[0], frames[-1]
        self.report({"INFO"}, f"Keyed {len(frames)} frames from {name}")
        return {"FINISHED"}


class CONTOUR_MOCAP_OT_export_asf(_OnAsfArmature, bpy.types.Operator, ExportHelper):
    """Export the active armature as an Acclaim skeleton (ASF)"""
    bl_idname = "contour_mocap.export_asf"
    bl_label = "Export Acclaim Skeleton (.asf)"

    filename_ext = ".asf"
    filter_glob: StringProperty(default="*.asf", options={"HIDDEN"})


    def execute(self, context):
        try:
            write_asf(asf_armature.asf_of_armature(_active_asf_armature(context)), self.filepath)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {self.filepath}")
        return {"FINISHED"}


class CONTOUR_MOCAP_OT_export_amc(_OnAsfArmature, bpy.types.Operator, ExportHelper):
    """Export the active armature's animation as an Acclaim motion (AMC) against its ASF"""
    bl_idname = "contour_mocap.export_amc"
    bl_label = "Export Acclaim Motion (.amc)"

    filename_ext = ".amc"
    filter_glob: StringProperty(default="*.amc", options={"HIDDEN"})
    use_scene_range: BoolProperty(name="Scene Range", default=True, description="Export the scene's frame range (otherwise the action's)")


    def execute(self, context):
        armature = _active_asf_armature(context)
        action = armature.animation_data.action if armature.animation_data else None
        if self.use_scene_range or action is None:
            first, last = context.scene.frame_start, context.scene.frame_end
        else:
            first, last = (int(round(v)) for v in action.frame_range)
        frames = list(range(first, last + 1))
        try:
            rig = asf_armature.rig_of_armature(armature)
            basis = asf_armature.sampled_basis(context, armature, rig.skeleton, frames)
            write_amc(basis_to_amc(rig, basis, frame_numbers=range(1, len(frames) + 1)), self.filepath)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {len(frames)} frames to {self.filepath}")
        return {"FINISHED"}


def _armature_for_mesh(context, mesh_object):
    """The armature a mesh's weights belong to: a selected armature, else the mesh's parent or
    Armature modifier target."""
    for obj in context.selected_objects:
        if obj.type == "ARMATURE":
            return obj
    if mesh_object.parent is not None and mesh_object.parent.type == "ARMATURE":
        return mesh_object.parent
    for modifier in mesh_object.modifiers:
        if modifier.type == "ARMATURE" and modifier.object is not None:
            return modifier.object
    return None


def _active_mesh(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "MESH" else None


class CONTOUR_MOCAP_OT_import_wgt(bpy.types.Operator, ImportHelper):
    """Import WGT skin weights onto the active mesh as vertex groups of the selected (or parent) armature"""
    bl_idname = "contour_mocap.import_wgt"
    bl_label = "Import Skin Weights (.wgt)"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".wgt"
    filter_glob: StringProperty(default="*.wgt", options={"HIDDEN"})
    renormalize: BoolProperty(
        name="Renormalize", default=False,
        description="Divide each vertex's weights by their sum instead of rejecting sums other than 1",
    )

    @classmethod
    def poll(cls, context):
        mesh_object = _active_mesh(context)
        if mesh_object is None or _armature_for_mesh(context, mesh_object) is None:
            cls.poll_message_set("Make a mesh active and select the armature its weights belong to")
            return False
        return True

    def execute(self, context):
        mesh_object = _active_mesh(context)
        armature = _armature_for_mesh(context, mesh_object)
        bones = [bone.name for bone in armature.data.bones]
        try:
            weights = read_wgt(self.filepath, joints=bones, vertex_count=len(mesh_object.data.vertices),
                               renormalize=self.renormalize)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        rig_bridge.set_vertex_groups(mesh_object, weights.joints, SkinWeights(weights.indices, weights.weights))
        if mesh_object.parent is not armature:
            world = mesh_object.matrix_world.copy()
            mesh_object.parent = armature
            mesh_object.matrix_world = world
        if not any(m.type == "ARMATURE" and m.object is armature for m in mesh_object.modifiers):
            mesh_object.modifiers.new("Armature", "ARMATURE").object = armature
        self.report({"INFO"}, f"Weighted {len(mesh_object.data.vertices)} vertices to {len(weights.joints)} bones")
        return {"FINISHED"}


class CONTOUR_MOCAP_OT_export_wgt(bpy.types.Operator, ExportHelper):
    """Export the active mesh's vertex groups named after its armature's bones as WGT skin weights"""
    bl_idname = "contour_mocap.export_wgt"
    bl_label = "Export Skin Weights (.wgt)"

    filename_ext = ".wgt"
    filter_glob: StringProperty(default="*.wgt", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        mesh_object = _active_mesh(context)
        if mesh_object is None or _armature_for_mesh(context, mesh_object) is None:
            cls.poll_message_set("Make a skinned mesh active")
            return False
        return True

    def execute(self, context):
        mesh_object = _active_mesh(context)
        armature = _armature_for_mesh(context, mesh_object)
        bones = [bone.name for bone in armature.data.bones if bone.use_deform]
        try:
            skin = rig_bridge.skin_weights(mesh_object, bones)
            unweighted = int((skin.weights.sum(axis=1) <= 0).sum())
            if unweighted:
                raise InputError(f"{unweighted} vertices of {mesh_object.name!r} have no weight on any bone")
            normalized, _ = skin.normalized()
            write_wgt(SkinWeightsFile(bones, skin.joints, normalized), self.filepath)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {self.filepath}")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(CONTOUR_MOCAP_OT_import_asf.bl_idname, text="Acclaim Skeleton (.asf)")
    self.layout.operator(CONTOUR_MOCAP_OT_import_amc.bl_idname, text="Acclaim Motion (.amc)")
    self.layout.operator(CONTOUR_MOCAP_OT_import_wgt.bl_idname, text="Skin Weights (.wgt)")


def menu_export(self, context):
    self.layout.operator(CONTOUR_MOCAP_OT_export_asf.bl_idname, text="Acclaim Skeleton (.asf)")
    self.layout.operator(CONTOUR_MOCAP_OT_export_amc.bl_idname, text="Acclaim Motion (.amc)")
    self.layout.operator(CONTOUR_MOCAP_OT_export_wgt.bl_idname, text="Skin Weights (.wgt)")


classes = (
    CONTOUR_MOCAP_OT_import_asf,
    CONTOUR_MOCAP_OT_import_amc,
    CONTOUR_MOCAP_OT_export_asf,
    CONTOUR_MOCAP_OT_export_amc,
    CONTOUR_MOCAP_OT_import_wgt,
    CONTOUR_MOCAP_OT_export_wgt,
)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister_classes()
