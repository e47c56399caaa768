"""Add Default Dog: the project's own quadruped reference model (ASF skeleton, OBJ skin, WGT
weights under assets/default_dog), imported through the same loaders as the artist's files and
set up as a reference model."""

from pathlib import Path

import bpy

from ..core.errors import ContourMocapError
from ..core.asf import read_asf
from ..core.obj_mesh import read_obj
from ..core.skinning import SkinWeights
from ..core.wgt import read_wgt
from . import asf_armature, rig_bridge

ASSETS = Path(__file__).resolve().parent.parent / "assets" / "default_dog"


def add_default_dog(context, name="Default Dog"):
    """Create the default dog armature and its skinned mesh; returns the armature object."""
    asf = read_asf(ASSETS / "default_dog.asf")
    mesh_data = read_obj(ASSETS / "default_dog.obj")
    bone_names = [bone.name for bone in asf.bones]
    weights = read_wgt(ASSETS / "default_dog.wgt", joints=bone_names + ["root"], vertex_count=len(mesh_data.vertices))
    armature, _ = asf_armature.create_armature(context, asf, name=name)
    plane = getattr(context.scene, "contour_mocap_camera", None)
    plane = plane.subject_plane if plane is not None else None
    if plane is not None:
        # the dog is built in the subject frame (nose +x, up +y): stand it on the Subject Plane
        matrix = plane.matrix_world.normalized()
        armature.matrix_world = matrix
    mesh = rig_bridge.create_skinned_mesh(context, f"{name} Skin", mesh_data.vertices, mesh_data.triangles, armature)
    rig_bridge.set_vertex_groups(mesh, weights.joints, SkinWeights(weights.indices, weights.weights))
    return armature


class CONTOUR_MOCAP_OT_add_default_dog(bpy.types.Operator):
    """Add the project's default dog: an Acclaim skeleton with a skinned mesh, ready as a reference model"""
    bl_idname = "contour_mocap.add_default_dog"
    bl_label = "Add Default Dog"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode")
            return False
        return True

    def execute(self, context):
        try:
            armature = add_default_dog(context)
        except (ContourMocapError, OSError) as error:
            self.report({"ERROR"}, f"The default dog's files are damaged: {error}")
            return {"CANCELLED"}
        for obj in context.selected_objects:
            obj.select_set(False)
        armature.select_set(True)
        context.view_layer.objects.active = armature
        return bpy.ops.contour_mocap.make_reference_model()


def menu_add(self, context):
    self.layout.operator(CONTOUR_MOCAP_OT_add_default_dog.bl_idname, icon="OUTLINER_OB_ARMATURE")


classes = (CONTOUR_MOCAP_OT_add_default_dog,)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    bpy.types.VIEW3D_MT_armature_add.append(menu_add)


def unregister():
    bpy.types.VIEW3D_MT_armature_add.remove(menu_add)
    _unregister_classes()
