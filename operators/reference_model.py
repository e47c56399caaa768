"""Make Reference Model: turns any armature with a skinned mesh into the tracker's reference model,
filling in components, locked bones and symmetric pairs from bone names and the hierarchy."""

import bpy
import numpy as np

from ..core.components import NO_COMPONENT
from ..core.errors import ContourMocapError
from ..core.reference_model import ReferenceModel, default_components
from ..core.skeleton import locked_by_name, symmetric_pairs
from ..properties import COMPONENT_ITEMS
from . import rig_bridge


def _component_identifier(component):
    return "NONE" if component == NO_COMPONENT else COMPONENT_ITEMS[component][0]


def _choose_mesh(context, armature):
    meshes = rig_bridge.skinned_meshes(armature)
    selected = [m for m in meshes if m.select_get()]
    pool = selected or meshes
    return max(pool, key=lambda m: len(m.data.vertices)) if pool else None


class CONTOUR_MOCAP_OT_make_reference_model(bpy.types.Operator):
    bl_description = ("Set up the active armature and its skinned mesh as the tracker's reference model: components, "
                      "locked bones and symmetric pairs are filled in from bone names and the hierarchy")
    bl_idname = "contour_mocap.make_reference_model"
    bl_label = "Make Reference Model"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            cls.poll_message_set("Make an armature with a skinned mesh active")
            return False
        return True

    def execute(self, context):
        armature = context.active_object
        mesh = _choose_mesh(context, armature)
        if mesh is None:
            self.report({"ERROR"}, f"No mesh is skinned to {armature.name!r}: add an Armature modifier targeting it "
                                  "and weight the mesh to its bones (vertex groups named after them)")
            return {"CANCELLED"}
        try:
            skeleton, vertices, triangles, skin = rig_bridge.rig_arrays(armature, mesh)
            model = ReferenceModel(skeleton, vertices, triangles, skin, default_components(skeleton, skin))
        except ContourMocapError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        locked = locked_by_name(skeleton.names) | ~skeleton.free_axes.any(axis=1)
        for index, name in enumerate(skeleton.names):
            settings = armature.data.bones[name].contour_mocap
            settings.component = _component_identifier(model.components[index])
            settings.locked = bool(locked[index])
            partner = skeleton.mirror[index]
            settings.mirror = skeleton.names[partner] if partner >= 0 else ""
        rig = armature.contour_mocap_rig
        rig.mesh = mesh
        rig.is_reference = True
        in_components = model.components >= 0
        per_component = np.bincount(model.components[in_components], minlength=7)
        self.report({"INFO"}, f"Reference model: {len(skeleton)} bones, {int(in_components.sum())} in components "
                              f"{per_component.tolist()}, {int(locked.sum())} locked, "
                              f"{len(symmetric_pairs(skeleton))} symmetric pairs; skin {mesh.name!r}")
        return {"FINISHED"}


classes = (CONTOUR_MOCAP_OT_make_reference_model,)
register, unregister = bpy.utils.register_classes_factory(classes)
